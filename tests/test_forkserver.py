"""The fork server (el_bringup.supervision.forkserver): a node forked from it is a process as ``python -m``
would make it: the launcher's child, its own session, its own environment, its log, its exit code,
and it dies with the launcher. And the removal of dead participants' shared memory."""
import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import SCENARIOS
from el_bringup.nodes import NodeSpec
from el_bringup.project import locate
from el_bringup.supervision.processes import (
    DomainLease,
    ForkServer,
    LaunchError,
    NodeProcesses,
    remove_stale_shared_memory,
    ros_env,
)
from el_experiment.run_dir import RunDir
from el_msgs_shim.conventions import TEARDOWN_SIGNAL
from sysutil import ROOT, el, el_popen, node_processes, wait_for_simulated_time

TESTS = Path(__file__).resolve().parent


def _server(tmp_path: Path, modules=("forked_probe",)) -> ForkServer:
    (RunDir(tmp_path).logs).mkdir(exist_ok=True)
    (RunDir(tmp_path).params).mkdir(exist_ok=True)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), *sys.path]))
    return ForkServer(tmp_path, env, list(modules))


def _spawn(server: ForkServer, tmp_path: Path, name: str, argv: list[str], env: dict):
    log = RunDir(tmp_path).log(f"{name}")
    log.write_text("")
    return server.spawn(NodeSpec(name, "forked_probe", {}), argv, env, log), log


def test_a_forked_node_is_our_child_with_its_own_session_environment_log_and_exit_code(tmp_path):
    server = _server(tmp_path)
    try:
        node, log = _spawn(server, tmp_path, "agent_with_a_long_name", ["exit", "3"], {"EL_PROBE": "yes"})
        assert node.wait(timeout=20) == 3
        seen = json.loads(log.read_text().splitlines()[0])
        assert seen["ppid"] == os.getpid() and seen["pid"] == node.pid
        assert seen["sid"] == node.pid                      # its own session: a Ctrl-C reaches the launcher only
        assert seen["comm"] == "agent_with_a_lo"            # what ps shows (15 characters)
        assert seen["env"] == {"EL_PROBE": "yes"}           # exactly the environment it was given
        assert seen["argv"] == ["forked_probe", "exit", "3"]
        # An uncaught error: its traceback in its log and exit code 1, like a fresh interpreter's.
        node, log = _spawn(server, tmp_path, "failing", ["raise"], {})
        assert node.wait(timeout=20) == 1
        assert "RuntimeError: the probe's own error" in log.read_text()
        # An error it cannot even print (its log on a full disk) still leaves with code 1.
        node, log = _spawn(server, tmp_path, "mute", ["unwritable"], {})
        assert node.wait(timeout=20) == 1
    finally:
        server.close()
    assert server.proc.returncode == 0


def test_a_module_the_server_cannot_import_is_one_clear_error(tmp_path):
    server = _server(tmp_path, modules=("no_such_module_here",))
    try:
        with pytest.raises(LaunchError, match=r"fork server exited .*No module named 'no_such_module_here'"):
            _spawn(server, tmp_path, "n", [], {})
    finally:
        server.close()


def test_forked_nodes_and_the_server_die_with_a_sigkilled_launcher(tmp_path):
    """The launcher here is a small process of its own that starts the server and one sleeping
    node, then is SIGKILLed: the node (its child by re-parenting) and the server both go."""
    code = f"""
import os, sys, time
sys.path[:0] = {[str(TESTS), *sys.path]!r}
from pathlib import Path
from test_forkserver import _server, _spawn
tmp = Path({str(tmp_path)!r})
server = _server(tmp)
node, log = _spawn(server, tmp, "sleeper", ["sleep", "60"], {{}})
print(node.pid, server.proc.pid, flush=True)
time.sleep(60)
"""
    launcher = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    node_pid, server_pid = map(int, launcher.stdout.readline().split())
    assert len(node_processes(tmp_path)) == 2   # the server and the node name the run's params folder
    launcher.send_signal(signal.SIGKILL)
    launcher.wait()
    deadline = time.monotonic() + 10
    while node_processes(tmp_path) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert node_processes(tmp_path) == []
    for pid in (node_pid, server_pid):
        assert not _alive(pid)


def _alive(pid: int) -> bool:
    """Running, not a zombie (an orphan may be re-parented to this test process, a subreaper
    once a fork server ran in it, and wait here to be reaped)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "zombie" not in status.split("State:")[1].splitlines()[0]


def test_only_what_dead_fast_dds_processes_left_in_shared_memory_is_removed(tmp_path):
    """Ports of the run's own domain and old segments whose lock nobody holds and which no live
    process has open go; another domain's ports, a held lock, a file open in a process, a new
    segment and anything else stay."""
    old = time.time() - 3600
    domain = 7   # ports 9150..9399
    files = {"fastrtps_port9160": 100, "sem.fastrtps_port9160_mutex": 32, "fastrtps_port9160_el": 0,
             "fastrtps_port9400": 100,                                      # domain 8
             "fastrtps_port9162": 100,                                      # open below: in use
             "fastrtps_00000000000000aa": 4096, "fastrtps_00000000000000aa_el": 0,   # dead
             "fastrtps_00000000000000bb": 10, "fastrtps_00000000000000bb_el": 0,     # lock held
             "fastrtps_00000000000000cc": 10, "fastrtps_00000000000000cc_el": 0,     # new
             "unrelated_el": 0}
    for name, size in files.items():
        (tmp_path / name).write_bytes(b"\0" * size)
        if "cc" not in name:
            os.utime(tmp_path / name, (old, old))
    with open(tmp_path / "fastrtps_00000000000000bb_el", "rb") as held, open(tmp_path / "fastrtps_port9162", "rb"):
        fcntl.flock(held, fcntl.LOCK_EX)
        assert remove_stale_shared_memory(domain, tmp_path, min_age_s=60) == (5, 100 + 32 + 4096)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        set(files) - {"fastrtps_port9160", "sem.fastrtps_port9160_mutex", "fastrtps_port9160_el",
                      "fastrtps_00000000000000aa", "fastrtps_00000000000000aa_el"})


@pytest.mark.system
def test_forked_nodes_are_the_launchers_named_children_and_run_as_exec_started_ones_do(tmp_path):
    """A lockstep run with forked nodes: each node's pid in DIR/run.json is a child of the
    launcher, named in /proc/PID/comm; the same run with --exec-nodes gives every agent's
    samples bit for bit."""
    forked, execd = tmp_path / "forked", tmp_path / "exec"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 1.0, "--no-record", "--out", forked)
    try:
        wait_for_simulated_time(forked, 0.1)
        info = RunDir(forked).read_run_info()
        for name, pid in info["pids"].items():
            stat = Path(f"/proc/{pid}/stat").read_text()
            assert int(stat.rsplit(")", 1)[1].split()[1]) == info["launcher_pid"], name
            assert Path(f"/proc/{pid}/comm").read_text().strip() == name[:15]
    finally:
        text, _ = run.communicate(timeout=120)
    assert run.returncode == 0, text
    res = el("run", SCENARIOS / "paper.yaml", "--duration", 1.0, "--no-record", "--exec-nodes", "--out", execd)
    assert res.returncode == 0, res.stdout + res.stderr
    for i in range(1, 6):
        with np.load(RunDir(forked).agent_samples(i)) as a, np.load(RunDir(execd).agent_samples(i)) as b:
            assert sorted(a.files) == sorted(b.files)
            for key in a.files:
                assert np.array_equal(a[key], b[key]), (i, key)


def _probe_processes(tmp_path):
    """A run directory's folders, a leased domain, and the launcher's processes of a probe node there."""
    for sub in ("logs", "params", "reports"):
        (tmp_path / sub).mkdir()
    lease = DomainLease()
    env = dict(ros_env(lease.domain_id, locate().fastdds_profile()),
               PYTHONPATH=os.pathsep.join([str(TESTS), *sys.path]))
    return lease, NodeProcesses(tmp_path, env)


@pytest.mark.system
@pytest.mark.parametrize("report", [True, False], ids=["report_written", "no_report"])
def test_a_node_hung_in_its_teardown_holding_the_gil_leaves_by_its_alarm(tmp_path, report):
    """A node whose DDS teardown hangs in C with the GIL held (its Python timer can never run)
    ends by the kernel's TEARDOWN_SIGNAL within seconds, not at the launcher's 15 s grace; with
    its report written the launcher takes that as a clean end, without it as a failure."""
    lease, procs = _probe_processes(tmp_path)
    name = "teardown_probe"
    params = {"report_path": str(RunDir(tmp_path).report(f"{name}"))} if report else {}
    t0 = time.monotonic()
    procs.start(NodeSpec(name, "teardown_probe", params))
    try:
        rc = procs.children[name].wait(timeout=30)
    finally:
        procs.stop()
        lease.release()
    assert rc == -TEARDOWN_SIGNAL, procs.tail(name)
    assert time.monotonic() - t0 < 15
    assert procs.left_by_teardown_signal() == ({name} if report else set())
    assert procs.failed(but=procs.left_by_teardown_signal()) == (None if report else name)


@pytest.mark.system
def test_a_node_tearing_down_after_its_report_is_let_leave_before_any_signal(tmp_path):
    """The launcher stops its nodes (the end of a run, Ctrl-C) while one that wrote its report is
    still tearing down, with SIGINT at its default action as after Python's finalization: it is
    given its teardown's bound to leave by itself, and ends with its own exit code, not by SIGINT."""
    lease, procs = _probe_processes(tmp_path)
    name = "teardown_probe"
    report = RunDir(tmp_path).report(f"{name}")
    procs.start(NodeSpec(name, "teardown_probe", {"report_path": str(report), "teardown_s": 2.0}))
    try:
        deadline = time.monotonic() + 60
        while not report.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert report.exists(), procs.tail(name)
        procs.stop()
    finally:
        lease.release()
    assert procs.children[name].returncode == 0, procs.tail(name)
    assert procs.failed() is None
