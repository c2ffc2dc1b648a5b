"""A run split over machines, each emulated as faithfully as one host allows: its own network
namespace on a bridge and its own mount namespace (a private /tmp and /dev/shm, so the link is
all the machines share), each with its own launcher started from the same run file, nothing in
common but this test. Every namespace goes at the end."""
import json
import os
import shutil
import signal
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from conftest import SCENARIOS
from el_analysis.recording import read_recording
from el_bringup.deployment.hosts import unavailable_reason
from el_bringup.deployment.machines import emulated_machines
from el_bringup.project import locate
from el_bringup.supervision.pauses import process_state
from el_bringup.supervision.processes import DomainLease, lease_of
from el_bringup.supervision.supervisor import lost_named_within_s
from el_core.controller import ControllerGains
from el_core.observer import ObserverGains
from el_experiment.reference import GainChange, run_reference
from el_experiment.scenario import load_scenario
from sysutil import ROOT, el, namespaces_left, own_links, project_namespaces

WHY_NOT = unavailable_reason(impaired=False)
pytestmark = [pytest.mark.system, pytest.mark.slow,
              pytest.mark.skipif(WHY_NOT is not None, reason=f"no network namespaces here: {WHY_NOT}")]
PAPER = load_scenario(SCENARIOS / "paper.yaml")
THREE = {"m1": "recorder,leader,topology_manager", "m2": "agent_1,agent_2", "m3": "agent_3,agent_4,agent_5"}


@pytest.fixture(autouse=True)
def nothing_left_behind():
    before, namespaces_before = set(own_links()), set(project_namespaces())
    yield
    assert namespaces_left(namespaces_before) == set()
    assert set(own_links()) - before == set()


@pytest.fixture
def base():
    """The machines' directories: outside /tmp, which each machine has of its own."""
    path = Path(tempfile.mkdtemp(prefix="el-machines-", dir="/var/tmp"))
    yield path
    shutil.rmtree(path, ignore_errors=True)


def _run_file(path: Path, domain: int, duration: float, mode: str = "lockstep", scenario: str = "paper") -> Path:
    res = el("run-file", scenario, path, "--duration", duration, "--mode", mode, "--domain-id", domain)
    assert res.returncode == 0, res.stderr
    return path


def _wait(ms, timeout=300):
    for m in ms:
        m.proc.wait(timeout=timeout)
    return [m.proc.returncode for m in ms]


DURATION = 5.0


def _console_ctl(console) -> tuple:
    """From the console (the run file only, no node of the run), as the machines start: agent_3's
    mu set with the run's file, and with another run's file; both at once (each call waits for
    agent_3's services, and a new participant's discovery takes seconds on a busy machine)."""
    el_cmd = ROOT / "scripts" / "el"
    with ThreadPoolExecutor(2) as pool:
        calls = [pool.submit(console.shell, f"exec {el_cmd} ctl --run-file {console.home / name} param set agent_3 "
                             f"mu {mu}") for name, mu in (("lab.run", 4), ("theirs.run", 2))]
        return tuple(c.result() for c in calls)


def test_a_lockstep_run_over_three_machines_is_the_reference_and_a_machine_without_its_key_cannot_join(base):
    """m1 records and leads, m2 and m3 run the agents; m4, on the same domain, is a second run
    (its own run file, so another key) with a leader and an agent_2 of its own. A console, with
    the run file and no node of the run, sets agent_3's mu with `scripts/el ctl --run-file`; the
    same request with the other run's file is refused. m1-m3 end as a one-machine run does, the
    recorder's bag equal to the reference with that change, bit for bit; m4's nodes are refused
    by the run and refuse it, and its launcher says so in one line."""
    lease = DomainLease()
    try:
        ours = _run_file(base / "ours.run", lease.domain_id, DURATION)
        theirs = _run_file(base / "theirs.run", lease.domain_id, DURATION)
        nodes = {**THREE, "m4": "leader,agent_2", "console": ""}
        files = {"m1": ours, "m2": ours, "m3": ours, "m4": theirs, "console": ours}
        with emulated_machines(lease.domain_id, base, nodes, files, extra=("--stall-timeout", "20")) as ms:
            shutil.copy(theirs, ms[4].home / "theirs.run")
            os.chmod(ms[4].home / "theirs.run", 0o600)
            ok, stranger = _console_ctl(ms[4])
            codes = _wait(ms[:4])
    finally:
        lease.release()
    out = {m.name: m.output() for m in ms[:4]}
    assert codes[:3] == [0, 0, 0], out
    assert codes[3] == 1, out["m4"]
    why = [line for line in out["m4"].splitlines() if line.startswith("error:")]
    assert len(why) == 1 and "this machine's run file is not the run's" in why[0], out["m4"]
    assert ok.returncode == 0 and "agent_3 mu = 4.0: set" in ok.stdout, ok.stdout + ok.stderr
    assert stranger.returncode == 1 and "its seal does not hold" in stranger.stderr, stranger.stdout + stranger.stderr
    changes = json.loads((ms[2].run / "reports" / "agent_3.json").read_text())["gain_changes"]
    assert [c["mu"] for c in changes] == [4.0], changes
    sc = PAPER.with_duration(DURATION)
    ref = run_reference(sc, gain_changes=[GainChange(3, changes[0]["k"], ControllerGains(4.0, 16.0, 25.0, None),
                                                     ObserverGains(1.0, 5.0))])
    bag = read_recording(ms[0].run)
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(bag.traj, name), getattr(ref, name)), name
    # Each machine's directory holds its own nodes' reports and logs, and only those.
    for m in ms[:3]:
        assert {p.stem for p in (m.run / "reports").glob("*.json")} == set(THREE[m.name].split(",")), m.name
        assert json.loads((m.run / "run.json").read_text())["run_id"] == json.loads(ours.read_text())["run_id"]
    recorder = json.loads((ms[0].run / "reports" / "recorder.json").read_text())
    assert recorder["unauthenticated"].get("/el/leader/state", 0) > 0, recorder   # m4's leader, refused
    for m, ids in (("m2", (1, 2)), ("m3", (3, 4, 5))):
        for i in ids:
            rep = json.loads((base / m / "run" / "reports" / f"agent_{i}.json").read_text())
            assert rep["conflicting_samples"] == 0 and rep["forged_topologies"] >= 0, rep


def test_a_machine_whose_launcher_is_killed_is_named_by_the_others(base):
    """m3's launcher is SIGKILLed at t = 1 s; m1 and m2 name its three agents as lost, and their
    lockstep run then ends at its stall timeout with them in the error. That timeout is longer
    than the longest the naming may take (its nodes finishing, then DDS forgetting them), so that
    the error comes after it whatever the machine's load."""
    stall_s = lost_named_within_s(lease_of(locate().fastdds_profile(network=True))) + 2.0
    lease = DomainLease()
    try:
        ours = _run_file(base / "ours.run", lease.domain_id, 4.0)
        with emulated_machines(lease.domain_id, base, THREE, dict.fromkeys(THREE, ours),
                               extra=("--stall-timeout", f"{stall_s:g}")) as ms:
            deadline = time.monotonic() + 120
            progress = ms[2].run / "samples" / "agent_3.progress"
            while time.monotonic() < deadline and not (progress.exists() and float(progress.read_text() or 0) > 1.0):
                time.sleep(0.1)
            os.kill(json.loads((ms[2].run / "run.json").read_text())["launcher_pid"], signal.SIGKILL)
            codes = _wait(ms[:2])
    finally:
        lease.release()
    for m, code in zip(ms[:2], codes):
        text = m.output()
        assert code == 1, text
        lost = " ".join(line for line in text.splitlines() if "left the run's graph before its end" in line)
        assert all(f"agent_{i}" in lost for i in (3, 4, 5)), text
        assert "gone from the graph (another machine's launcher or link): agent_3, agent_4, agent_5" in text, text


def _gone(pids, timeout: float) -> bool:
    """Whether every one of ``pids`` has ended within ``timeout`` [s]. A zombie has ended: the
    killed launcher's nodes are reparented to the nearest subreaper, which may be this test's
    worker (a test that made a NodeProcesses here) and never reaps them."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(process_state(pid) in (None, "Z", "X") for pid in pids):
            return True
        time.sleep(0.1)
    return False


def test_a_machine_restarted_mid_run_rejoins_its_start_and_the_bag_is_the_reference(base):
    """m3's launcher is SIGKILLed at t = 1 s (its nodes then leave, as on a machine that goes
    down), and started again once they are gone, with the same run file and directory, as a lab
    would after a reboot: it asks the leader which start the run is in, finds that start in its
    directory, and resumes its nodes from their journals. Every machine ends with exit 0 and the
    recorder's bag equals the reference bit for bit."""
    lease = DomainLease()
    try:
        ours = _run_file(base / "ours.run", lease.domain_id, 3.0)
        with emulated_machines(lease.domain_id, base, THREE, dict.fromkeys(THREE, ours),
                               extra=("--stall-timeout", "120")) as ms:
            progress = ms[2].run / "samples" / "agent_3.progress"
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not (progress.exists() and float(progress.read_text() or 0) > 1.0):
                time.sleep(0.1)
            before = json.loads((ms[2].run / "run.json").read_text())
            os.kill(before["launcher_pid"], signal.SIGKILL)
            ms[2].proc.wait(timeout=30)
            assert _gone(before["pids"].values(), timeout=60), before["pids"]
            ms[2].launch(append=True)
            codes = _wait(ms[:3])
    finally:
        lease.release()
    out = {m.name: m.output() for m in ms[:3]}
    assert codes == [0, 0, 0], out
    leader_side, again = (json.loads((m.run / "run.json").read_text()) for m in (ms[0], ms[2]))
    assert again["start_id"] == before["start_id"] == leader_side["start_id"] and again["rejoined"], again
    assert f"rejoining start {before['start_id'][:8]}" in out["m3"], out["m3"]
    ref = run_reference(PAPER.with_duration(3.0))
    bag = read_recording(ms[0].run)
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(bag.traj, name), getattr(ref, name)), name
    resumed = [json.loads((ms[2].run / "reports" / f"agent_{i}.json").read_text())["resumed_from_step"]
               for i in (3, 4, 5)]
    assert all(k is not None and k >= 1000 for k in resumed), resumed
    recorded = json.loads((ms[0].run / "reports" / "recorder.json").read_text())["recorded"]
    steps = round(3.0 / PAPER.period_s) + 1
    assert all(recorded[f"/el/agent_{i}/{kind}"] == steps for i in PAPER.agent_ids for kind in ("state", "estimate")), \
        recorded


OFFSET_MS = 40.0   # the agents' machine's clock ahead of the leader's: 8 periods of paper_200hz


def test_a_realtime_run_over_two_machines_records_every_sample_and_each_launcher_reports_its_clock_offset(base):
    """The agents' machine's clock is set 40 ms ahead (el_core.clock's injection): its launcher
    reports that offset, the leader's machine none; its agents step 8 periods early, so the
    leader's samples come older than the 5-period staleness bound and every edge from the leader
    counts as missing; nothing published is lost."""
    lease = DomainLease()
    try:
        ours = _run_file(base / "ours.run", lease.domain_id, 2.0, mode="realtime", scenario="paper_200hz")
        nodes = {"m1": "recorder,leader,topology_manager", "m2": "agent_1,agent_2,agent_3,agent_4,agent_5"}
        env = {"m2": {"EL_CLOCK_OFFSET_NS": str(round(OFFSET_MS * 1e6))}}
        with emulated_machines(lease.domain_id, base, nodes, dict.fromkeys(nodes, ours), env=env) as ms:
            codes = _wait(ms)
    finally:
        lease.release()
    assert codes == [0, 0], [m.output() for m in ms]
    leaders, agents = (json.loads((m.run / "run.json").read_text())["clock_offset_ms"] for m in ms)
    assert -0.5 < leaders < 3.0 and OFFSET_MS - 0.5 < agents < OFFSET_MS + 3.0, (leaders, agents)
    line = [x for x in ms[1].output().splitlines() if x.startswith("clock: ")]
    assert len(line) == 1 and f"{agents:+.3f} ms against the leader's" in line[0], ms[1].output()
    # Every step of an edge from the leader in force lacks the leader's sample (it is 8 periods old).
    from_leader = {}
    for i in PAPER.agent_ids:
        rt = json.loads((ms[1].run / "reports" / f"agent_{i}.json").read_text())["realtime"]
        from_leader.update({e: n for e, n in rt["missing_data_by_edge"].items() if e.split()[1].startswith("0->")})
    assert sum(from_leader.values()) >= 100, from_leader   # 400 steps a run; none without the offset
    recorded = json.loads((ms[0].run / "reports" / "recorder.json").read_text())["recorded"]
    steps = round(2.0 / 0.005) + 1
    for i in PAPER.agent_ids:
        sent = json.loads((ms[1].run / "reports" / f"agent_{i}.json").read_text())["published"]
        for kind in ("state", "estimate"):
            topic = f"/el/agent_{i}/{kind}"
            assert recorded[topic] == sent[topic] == steps, (topic, recorded[topic], sent[topic])

