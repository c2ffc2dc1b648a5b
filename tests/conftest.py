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

import json  # noqa: E402
import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
from types import SimpleNamespace  # noqa: E402

from el_bringup.ctl import ctl_command  # noqa: E402
from el_bringup.processes import DomainLease  # noqa: E402
from sysutil import el, el_popen, lockstep_topics, probe_env, python, wait_for_simulated_time  # noqa: E402


def pytest_collection_modifyitems(config, items):
    # A test on the shared lockstep run starts processes, whatever its module says.
    for item in items:
        if "lockstep_run" in getattr(item, "fixturenames", ()) and item.get_closest_marker("system") is None:
            item.add_marker(pytest.mark.system)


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
        graph = subprocess.run([python(), str(ROOT / "tests" / "probe_graph.py"), ",".join(sorted(expected))],
                               capture_output=True, text=True, timeout=60, env=probe_env(domain))
        # Paused after the graph is seen: a node stopped for longer than its lease (3 s) is
        # dropped from the others' graph until it runs again (and may be started again by the
        # launcher, el_bringup.pauses: the run is the same).
        leader = json.loads((out / "run.json").read_text())["pids"]["leader"]
        os.kill(leader, signal.SIGSTOP)
        ok = el("ctl", out, "param", "set", "agent_3", "mu", "4", timeout=60)
        _, env = ctl_command(json.loads((out / "run.json").read_text()))
        env["PYTHONPATH"] = os.pathsep.join(sys.path)
        # Then as a stranger on the domain would (without the run's key): all refused.
        probe = subprocess.run([python(), str(ROOT / "tests" / "ctl_probe.py"), "agent_3", "mu=-1", "eta=1e9",
                                "arm.m1=0.7", "mu", "replay", "anonymous", "mu=2", "topology:hold,on"],
                               capture_output=True, text=True, timeout=120, env=env)
    finally:
        if leader is not None:
            os.kill(leader, signal.SIGCONT)
        text, _ = run.communicate(timeout=300)
    return SimpleNamespace(out=out, returncode=run.returncode, text=text, expected=expected, graph=graph, ok=ok,
                           probe=probe)
