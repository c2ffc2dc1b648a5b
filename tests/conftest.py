import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
for pkg in sorted((ROOT / "ros_ws" / "src").iterdir()):
    if str(pkg) not in sys.path:
        sys.path.insert(0, str(pkg))
SCENARIOS = ROOT / "scenarios"
# The specification, beside a clone in the developers' workspace only: tests may read it where it
# exists, none may need it.
SHARED = ROOT.parent / "shared"
# The live run: long enough to attach to, since its leader is paused while the tests drive it [s].
LIVE_DURATION_S = 3.0

import fcntl  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from types import SimpleNamespace  # noqa: E402

from el_bringup.ctl import ctl_command  # noqa: E402
from el_bringup.supervision.pauses import STOPPED_STATES, process_state  # noqa: E402
from el_bringup.supervision.processes import DomainLease  # noqa: E402
from el_experiment.run_dir import RunDir  # noqa: E402
from sysutil import (  # noqa: E402
    el,
    el_popen,
    lockstep_topics,
    pause_leader,
    probe_env,
    python,
    resume,
    wait_for_simulated_time,
)


def pytest_collection_modifyitems(config, items):
    for item in items:
        fixtures = getattr(item, "fixturenames", ())
        # A test on the shared lockstep run starts processes, whatever its module says.
        if "lockstep_run" in fixtures and item.get_closest_marker("system") is None:
            item.add_marker(pytest.mark.system)
        # Under scripts/el test's two workers (pytest-xdist, --dist loadgroup: a module's tests
        # stay together), the tests driving the live run share one worker, so it runs once.
        if "live_run" in fixtures:
            item.add_marker(pytest.mark.xdist_group("live_run"))


@contextmanager
def _turn(config, alone: bool):
    """Under pytest-xdist, a test marked ``alone`` runs with no other test beside it, the rest
    two at a time: a readers-writer lock in the run's shared temporary folder, with a gate that
    a waiting ``alone`` test holds, so the other worker cannot keep starting tests past it."""
    if not os.environ.get("PYTEST_XDIST_WORKER") or not config.option.basetemp:
        yield
        return
    shared = Path(config.option.basetemp).parent
    with open(shared / "el-tests.gate", "a") as gate, open(shared / "el-tests.lock", "a") as lock:
        fcntl.flock(gate, fcntl.LOCK_EX)
        fcntl.flock(lock, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        if not alone:
            fcntl.flock(gate, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
            fcntl.flock(gate, fcntl.LOCK_UN)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    # Around setup, call and teardown, module fixtures included (their set-up is a test's).
    with _turn(item.config, item.get_closest_marker("alone") is not None):
        return (yield)


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def paper_path() -> Path:
    return SCENARIOS / "paper.yaml"


@pytest.fixture(scope="session")
def lockstep_run(tmp_path_factory):
    """One recorded 3 s lockstep run of paper.yaml through the launcher, shared by the system tests."""
    out = tmp_path_factory.mktemp("lockstep") / "run"
    res = el("run", SCENARIOS / "paper.yaml", "--duration", 3.0, "--out", out)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "lost messages" not in res.stderr, res.stderr
    return out


def stopped_leader(out: Path) -> int:
    """SIGSTOP the run's leader (its pid read afresh: a leader started again has a new one) and
    return its pid; fails the test if the run is already over."""
    pid = pause_leader(out)
    assert pid is not None, "the leader is gone: the run ended before the test"
    deadline = time.monotonic() + 5.0   # a signal reaches a process on the other core a moment later
    while process_state(pid) not in STOPPED_STATES and time.monotonic() < deadline:
        time.sleep(0.01)
    state = process_state(pid)
    assert state in STOPPED_STATES, f"the leader (pid {pid}) is not stopped but {state!r}: the run ended before the test"
    return pid


@pytest.fixture(scope="session")
def live_run(tmp_path_factory):
    """One recorded lockstep run of paper.yaml (LIVE_DURATION_S), looked at and driven while it goes, as a user
    would from another terminal: what ros2cli would show of its graph (tests/probe_graph.py), a
    gain change through `scripts/el ctl`, then refused and accepted requests straight from rclpy's
    parameter services (tests/ctl_probe.py). Shared by the topic table test and the live-gains test.
    The leader is paused (SIGSTOP) while the gains are set, so that the run is still going however
    slow the machine: in lockstep the whole run then waits, and the agents' services still answer."""
    lease = DomainLease()
    domain = lease.domain_id
    lease.release()
    out = tmp_path_factory.mktemp("live") / "run"
    expected = lockstep_topics()
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", LIVE_DURATION_S, "--out", out, "--domain-id", domain,
                   "--stall-timeout", 600)
    leader = None
    try:
        wait_for_simulated_time(out, 0.2, timeout=120)
        # The probe's start can take longer than the whole run on a busy machine: the run waits
        # for it, its leader stopped until the probe's node is up (tests/probe_graph.py).
        leader = stopped_leader(out)
        graph = subprocess.run([python(), str(ROOT / "tests" / "probe_graph.py"), "--paused", str(leader),
                                ",".join(sorted(expected))],
                               capture_output=True, text=True, timeout=60, env=probe_env(domain))
        # Paused again once the graph is seen: a node stopped for longer than its lease (3 s) is
        # dropped from the others' graph until it runs again (and may be started again by the
        # launcher, el_bringup.supervision.pauses: the run is the same, the leader's pid a new one).
        leader = stopped_leader(out)
        ok = el("ctl", out, "param", "set", "agent_3", "mu", "4", timeout=60)
        _, env = ctl_command(RunDir(out).read_run_info())
        env["PYTHONPATH"] = os.pathsep.join(sys.path)
        # Then as a stranger on the domain would (without the run's key): all refused.
        probe = subprocess.run([python(), str(ROOT / "tests" / "ctl_probe.py"), "agent_3", "mu=-1", "eta=1e9",
                                "arm.m1=0.7", "mu", "replay", "anonymous", "mu=2", "topology:hold,on"],
                               capture_output=True, text=True, timeout=120, env=env)
    finally:
        resume(leader)
        text, _ = run.communicate(timeout=300)
    return SimpleNamespace(out=out, returncode=run.returncode, text=text, expected=expected, graph=graph, ok=ok,
                           probe=probe)


@pytest.fixture
def plugin_site(tmp_path):
    """tests/plugin_package, copied out and installed with pip into a folder of its own (the
    project's .venv is left as it is): (that folder, the environment whose PYTHONPATH has it)."""
    source, site = tmp_path / "pkg", tmp_path / "site"
    shutil.copytree(ROOT / "tests" / "plugin_package", source)
    done = subprocess.run([python(), "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                           "--no-index", "--target", str(site), str(source)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    return site, {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
