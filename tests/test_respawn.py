"""Faults: a node SIGKILLed in the middle of a run is started again by the launcher
(--respawn) and resumes where it was; the lockstep result equals the reference bit for bit and
the bag holds every message once, or, for the recorder, states the interval it missed."""
import json
import os
import re
import signal
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml

from conftest import SCENARIOS
from el_analysis.recording import read_recording
from el_bringup.launcher import RunOptions, collect_trajectories
from el_bringup.project import locate
from el_bringup.supervision.preparation import SHARED_MEMORY_MAX_NODES, fastdds_profile_for
from el_bringup.supervision.processes import FASTDDS_NS, profile_without_shared_memory
from el_core.follower import AgentSample
from el_core.journal import SampleJournal, journal_arrays
from el_experiment.deployment import fault_storm
from el_experiment.reference import run_reference
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario
from el_msgs_shim.conventions import CLOCK_EVERY_STEPS
from sysutil import cpu_hog, el, el_popen, kill_node, simulated_time, wait_for_simulated_time

PAPER = load_scenario(SCENARIOS / "paper.yaml")
DURATION = 3.0


def _bag_counts(out):
    meta = yaml.safe_load((RunDir(out).bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return meta, {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}


@pytest.mark.parametrize("name", ["fastdds.xml", "fastdds_network.xml", "fastdds_hosts.xml"])
def test_a_restarted_node_gets_the_runs_profile_without_shared_memory(tmp_path, name):
    """Its shared-memory port would be the dead process's (Fast DDS clears it as a zombie while
    the peers still write into it): the restarted node talks UDP only, on the same interfaces."""
    q = lambda tag: f"{{{FASTDDS_NS}}}{tag}"  # noqa: E731
    src = locate().config / name
    got = profile_without_shared_memory(src, tmp_path / "restarted.xml")
    before, after = ET.parse(src), ET.parse(got)   # both well-formed XML for any reader
    kinds = {d.findtext(q("transport_id")): d.findtext(q("type")) for d in after.iter(q("transport_descriptor"))}
    used = [t.text for ts in after.iter(q("userTransports")) for t in ts]
    assert used and all(kinds[t] == "UDPv4" for t in used), used
    assert [t.text for ts in before.iter(q("userTransports")) for t in ts if kinds.get(t.text) == "UDPv4"] == used
    # The loopback allowlist (or its absence) is the run's own.
    allow = lambda tree: sorted(a.text for a in tree.iter(q("address")))  # noqa: E731
    assert allow(after) == allow(before)
    assert after.findtext(f".//{q('useBuiltinTransports')}") == "false"


def test_a_run_of_more_than_32_nodes_talks_udp_loopback_only_unless_given_a_profile(tmp_path):
    """Over shared memory 53 nodes lost samples for good (docs/benchmarks.md); 23 keep it."""
    q = lambda tag: f"{{{FASTDDS_NS}}}{tag}"  # noqa: E731
    own = locate().fastdds_profile()
    assert fastdds_profile_for(RunOptions(), SHARED_MEMORY_MAX_NODES, tmp_path) == (own, False)
    assert fastdds_profile_for(RunOptions(fastdds_profile=own), 53, tmp_path) == (own, False)
    big, udp = fastdds_profile_for(RunOptions(), 53, tmp_path)
    assert udp and big == tmp_path / "fastdds_udp.xml"
    tree = ET.parse(big)
    kinds = {d.findtext(q("transport_id")): d.findtext(q("type")) for d in tree.iter(q("transport_descriptor"))}
    assert {kinds[t.text] for ts in tree.iter(q("userTransports")) for t in ts} == {"UDPv4"}
    assert sorted(a.text for a in tree.iter(q("address"))) == ["127.0.0.1"]   # still loopback only


@pytest.mark.system
def test_every_node_killed_in_turn_and_started_again_resumes_bit_for_bit(tmp_path):
    """One 3 s lockstep run, in which agent_3, the leader, the topology manager and the recorder
    are each SIGKILLed (as by a user, from their pids in DIR/run.json) and started again."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    victims = {"agent_3": 0.6, "leader": 1.2, "topology_manager": 1.8, "recorder": 2.4}
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", DURATION, "--out", out, "--respawn")
    try:
        for name, at_s in victims.items():
            wait_for_simulated_time(out, at_s, timeout=120)
            os.kill(RunDir(out).read_run_info()["pids"][name], signal.SIGKILL)
    finally:
        text, _ = run.communicate(timeout=400)
    assert run.returncode == 0, text
    for name in victims:
        assert f"restart: {name} died (killed by SIGKILL)" in text and f"restart: {name} started again" in text, text

    # The result: the reference run's, bit for bit.
    sc = PAPER.with_duration(DURATION)
    got, ref = collect_trajectories(sc, out), run_reference(sc)
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(got, name), getattr(ref, name)), name
    agent = json.loads((RunDir(out).report("agent_3")).read_text())
    assert 500 <= agent["resumed_from_step"] <= 1300, agent["resumed_from_step"]
    log = (RunDir(out).log("agent_3")).read_text()
    assert "started again by the launcher" in log and f"resuming from its sample {agent['resumed_from_step']}" in log
    leader = json.loads((RunDir(out).report("leader")).read_text())
    assert 1000 <= leader["resumed_from_step"] <= 1900, leader["resumed_from_step"]
    # The repeats of the restarted nodes (the topology manager announced the schedule again) were
    # taken as what they are: nothing refused, nothing counted as forged.
    for i in PAPER.agent_ids:
        rep = json.loads((RunDir(out).report(f"agent_{i}")).read_text())
        assert rep["forged_topologies"] == 0 and rep["dropped"] == 0 and rep["conflicting_samples"] == 0, rep

    # The bag: split where the recorder restarted, the gap stated, every sample once (in lockstep
    # the run waited for the new recorder and what the first had not written was still in the
    # writers' histories), as many messages per topic as the nodes say they sent.
    meta, counts = _bag_counts(out)
    assert meta["relative_file_paths"] == ["bag_0.mcap", "bag_1.mcap"]
    assert [f["path"] for f in meta["files"]] == meta["relative_file_paths"]
    assert sum(f["message_count"] for f in meta["files"]) == meta["message_count"]
    gaps = json.loads(meta["custom_data"]["el.gaps"])
    assert len(gaps) == 1 and gaps[0]["after"] == "bag_0.mcap" and gaps[0]["seconds"] > 0
    steps = round(DURATION / sc.period_s) + 1
    for i in sc.agent_ids:
        assert counts[f"/el/agent_{i}/state"] == counts[f"/el/agent_{i}/estimate"] == steps
    # /clock at every CLOCK_EVERY_STEPS-th step and at the last one.
    assert counts["/el/leader/state"] == steps and counts["/clock"] == len(set(range(0, steps, CLOCK_EVERY_STEPS)) | {steps - 1})
    # Both files complete (the second recorder completed the first); each reader reads both.
    n_mcap, stamps = 0, {}
    for name in meta["relative_file_paths"]:
        with open(RunDir(out).bag / name, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            assert reader.get_summary() is not None
            for _, ch, _m, msg in reader.iter_decoded_messages():
                n_mcap += 1
                if ch.topic == "/el/agent_3/state":
                    k = round((msg.header.stamp.sec * 1e9 + msg.header.stamp.nanosec) / 1e6)
                    stamps[k] = stamps.get(k, 0) + 1
    assert n_mcap == meta["message_count"] and sorted(stamps) == list(range(steps)) and max(stamps.values()) == 1
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(RunDir(out).bag) as reader:
        n_rosbags = sum(1 for conn, _, raw in reader.messages() if store.deserialize_cdr(raw, conn.msgtype) is not None)
    assert n_rosbags == n_mcap
    res = el("analyze", out, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    report = (out / "report" / "report.md").read_text()
    assert "the recorder restarted: nothing was recorded for" in report, report
    assert "samples missing" not in report and "duplicate sample" not in report, report


@pytest.mark.system
def test_realtime_an_agent_killed_without_respawn_the_others_finish_and_report_its_edges_missing(tmp_path):
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper_200hz.yaml", "--duration", 2.0, "--out", out, "--mode", "realtime")
    try:
        wait_for_simulated_time(out, 0.5, timeout=120)
        os.kill(RunDir(out).read_run_info()["pids"]["agent_3"], signal.SIGKILL)
    finally:
        text, _ = run.communicate(timeout=300)
    assert run.returncode == 3, text
    assert "agent_3 died (killed by SIGKILL)" in text and "the run goes on without it" in text, text
    assert "error: agent_3 died during the run and was not started again" in text, text
    # Its out-neighbours finished every step and saw its edges go missing.
    sc = load_scenario(SCENARIOS / "paper_200hz.yaml")
    # The agents with an edge from agent_3 in force after it died (the kill came at t >= 0.5 s).
    topo = sc.topology
    listeners = {e.target for k in range(round(0.8 / sc.period_s), round(2.0 / sc.period_s))
                 for e in topo.sensing_edges(k * sc.period_ns) + topo.estimate_edges(k * sc.period_ns)
                 if e.source == 3}
    assert listeners
    for i in sc.agent_ids:
        if i == 3:
            continue
        rep = json.loads((RunDir(out).report(f"agent_{i}")).read_text())
        assert rep["steps"] == round(2.0 / sc.period_s), rep
        if i in listeners:
            missing = rep["realtime"]["missing_data_by_edge"]
            assert any(k.endswith(f" 3->{i}") for k in missing), missing


@pytest.mark.system
def test_an_agent_whose_journal_is_not_its_own_is_not_started_again_and_run_json_names_no_dead_pid(tmp_path):
    """The journal is overwritten with a record of another run while the agent is down: started
    again, the agent says so in one line and exits EXIT_WILL_NOT_RECOVER, and the launcher does
    not try twice more (it would find the same file). While it is down, run.json has no pid for it."""
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", DURATION, "--out", out, "--respawn")
    try:
        wait_for_simulated_time(out, 0.5, timeout=120)
        pid = RunDir(out).read_run_info()["pids"]["agent_3"]
        os.kill(pid, signal.SIGKILL)
        journal = SampleJournal(tmp_path / "other.journal", 3)   # another run's journal, from step 7
        journal.append(AgentSample(3, 7, *([(0.0, 0.0)] * 5)))
        journal.close()
        (RunDir(out).journal("agent_3")).write_bytes((tmp_path / "other.journal").read_bytes())
        deadline = time.monotonic() + 30
        while RunDir(out).read_run_info()["pids"].get("agent_3") == pid and time.monotonic() < deadline:
            time.sleep(0.02)
        assert "agent_3" not in RunDir(out).read_run_info()["pids"]
    finally:
        text, _ = run.communicate(timeout=400)
    assert run.returncode == 1, text
    assert text.count("restart: agent_3 died") == 1, text
    assert "cannot use its journal" in text and "record 0 is step 7" in text, text


@pytest.mark.system
def test_a_fault_storm_kills_random_nodes_and_the_run_is_still_the_reference_bit_for_bit(tmp_path):
    """--fault-storm: the launcher SIGKILLs a node drawn at random every 0.6 s of simulated time
    and starts it again, as often as it comes (its own kills count against no node's tries)."""
    out = tmp_path / "run"
    duration = 2.4
    res = el("run", SCENARIOS / "paper.yaml", "--duration", duration, "--out", out, "--fault-storm", 0.6,
             "--fault-seed", 3, timeout=400)
    assert res.returncode == 0, res.stdout + res.stderr
    kills = re.findall(r"event: (\w+) killed \(SIGKILL\)", res.stdout)
    assert len(kills) == 3 and res.stdout.count("started again (pid") == 3, res.stdout
    sc = PAPER.with_duration(duration)
    got, ref = collect_trajectories(sc, out), run_reference(sc)
    bag = read_recording(out)
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(got, name), getattr(ref, name)), name
        assert np.array_equal(getattr(bag.traj, name), getattr(ref, name)), name
    _, counts = _bag_counts(out)
    steps = round(duration / sc.period_s) + 1
    assert all(counts[f"/el/agent_{i}/{kind}"] == steps for i in sc.agent_ids for kind in ("state", "estimate"))


def _assert_the_reference_and_every_sample_in_the_bag(out, duration):
    """Each agent's record and the bag's both equal the reference run; every sample is recorded once."""
    sc = PAPER.with_duration(duration)
    ref, got, bag = run_reference(sc), collect_trajectories(sc, out), read_recording(out)
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(got, name), getattr(ref, name)), name
        assert np.array_equal(getattr(bag.traj, name), getattr(ref, name)), name
    _, counts = _bag_counts(out)
    steps = round(duration / sc.period_s) + 1
    assert counts["/el/leader/state"] == steps
    assert all(counts[f"/el/agent_{i}/{kind}"] == steps for i in sc.agent_ids for kind in ("state", "estimate"))


@pytest.mark.system
def test_nodes_killed_before_t0_and_one_killed_three_times_in_a_row_lose_nothing(tmp_path):
    """--respawn: agent_2 and the recorder SIGKILLed as soon as DIR/run.json names them (before
    sample 0), then the leader three times, each 0.3 s after it was started again."""
    out, duration = tmp_path / "run", 2.0
    # The run at a lower priority than this test (nice 5, its nodes inherit it): on a busy
    # machine the test still sees DIR/run.json, and kills, before sample 0.
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", duration, "--out", out, "--respawn",
                   preexec_fn=lambda: os.nice(5))
    try:
        deadline = time.monotonic() + 60
        while not RunDir(out).run_info.exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        pids = RunDir(out).read_run_info()["pids"]
        # An agent writes its progress from its start: 0 until its first step is done.
        progress = {p.name: float(p.read_text()) for p in (RunDir(out).samples).glob("agent_*.progress")}
        begun = {name: t for name, t in progress.items() if t > 0}
        assert not begun, f"the run had begun: {begun}"
        for name in ("agent_2", "recorder"):
            os.kill(pids[name], signal.SIGKILL)
        wait_for_simulated_time(out, 0.8, timeout=120)
        for _ in range(3):
            pid = _live_pid(out, "leader", not_in=set(), timeout=60)
            os.kill(pid, signal.SIGKILL)
            _live_pid(out, "leader", not_in={pid}, timeout=60)
            time.sleep(0.3)
    finally:
        text, _ = run.communicate(timeout=400)
    assert run.returncode == 0, text
    assert text.count("restart: leader started again") == 3, text
    _assert_the_reference_and_every_sample_in_the_bag(out, duration)


def _live_pid(out, name, not_in, timeout):
    """The pid DIR/run.json names for ``name`` once it is a live process not in ``not_in``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pid = RunDir(out).read_run_info().get("pids", {}).get(name)
        if isinstance(pid, int) and pid not in not_in:
            try:
                os.kill(pid, 0)
                return pid
            except ProcessLookupError:
                pass
        time.sleep(0.02)
    raise AssertionError(f"run.json named no live {name} other than {sorted(not_in)} within {timeout} s")


@pytest.mark.system
@pytest.mark.slow
def test_every_node_paused_past_its_lease_is_repaired_and_the_run_is_the_reference_bit_for_bit(tmp_path):
    """SIGSTOP and, LEASE_S + 1 s later, SIGCONT: every node, four at a time, the recorder among
    them. A node stopped that long can come back cut off from a peer (el_bringup.supervision.pauses); the
    launcher names each pause and, when the run then stands still, starts the paused nodes again
    from their journals. The run ends as the clean one, with every sample in the bag once."""
    from el_bringup.supervision.pauses import LEASE_S
    rounds = {0.5: ("recorder", "agent_2", "leader", "agent_4"),
              1.2: ("topology_manager", "agent_1", "agent_3", "agent_5")}
    out, duration = tmp_path / "run", 2.0
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", duration, "--out", out)
    paused: list[int] = []
    first: dict[str, int] = {}
    try:
        for at_s, names in rounds.items():
            wait_for_simulated_time(out, at_s, timeout=120)
            pids = RunDir(out).read_run_info()["pids"]
            paused = [pids[n] for n in names]
            first.update({n: pids[n] for n in names})
            for pid in paused:
                os.kill(pid, signal.SIGSTOP)
            time.sleep(LEASE_S + 1.0)
            for pid in paused:
                os.kill(pid, signal.SIGCONT)
            paused = []
    finally:
        for pid in paused:
            os.kill(pid, signal.SIGCONT)
        text, _ = run.communicate(timeout=400)
    assert run.returncode == 0, text
    for names in rounds.values():
        for name in names:
            assert f"pause: {name} was stopped for " in text, (name, text)
    _assert_the_reference_and_every_sample_in_the_bag(out, duration)
    # Only paused nodes were started again, and run.json names the new processes, not the old.
    repaired = set(re.findall(r"repair: (\w+) was stopped", text))
    assert repaired <= set(first)
    pids = RunDir(out).read_run_info()["pids"]
    assert all(pids[n] != first[n] for n in repaired) and all(pids[n] == first[n] for n in set(first) - repaired)


def _kill_when(run, out, at_s: float, *names: str, apart_s: float = 0.0) -> None:
    """Once simulated time reaches ``at_s``, SIGKILL ``names`` in turn, ``apart_s`` of wall time apart."""
    deadline = time.monotonic() + 240
    while run.poll() is None and time.monotonic() < deadline:
        t = simulated_time(out)
        if t is not None and t >= at_s:
            break
        time.sleep(0.005)
    assert run.poll() is None, "the run ended before its faults:\n" + run.communicate()[0]
    for i, name in enumerate(names):
        if i and apart_s:
            time.sleep(apart_s)
        kill_node(out, name)


@pytest.mark.system
@pytest.mark.slow
def test_a_publisher_killed_while_the_killed_recorder_is_down_loses_nothing_beside_a_cpu_hog(tmp_path):
    """--respawn, beside a process that keeps a core busy: the recorder SIGKILLed, and 0.1 s later,
    while it waits its 0.5 s before it is started again, agent_4; later the recorder again and,
    while it is down, the leader. Both publishers' samples of those moments lived only in the
    writers' histories that died with them: each restarted node gives its new writers that history
    again from its journal, and the restarted recorder moves on only over what it holds. The bag is
    the reference bit for bit, every sample once."""
    out, duration = tmp_path / "run", 3.0
    with cpu_hog():
        run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", duration, "--out", out, "--respawn")
        try:
            _kill_when(run, out, 0.8, "recorder", "agent_4", apart_s=0.1)
            _kill_when(run, out, 1.9, "recorder", "leader", apart_s=0.1)
            text, _ = run.communicate(timeout=400)
        finally:
            if run.poll() is None:
                run.kill()
    assert run.returncode == 0, text
    assert text.count("restart: recorder started again") == 2, text
    _assert_the_reference_and_every_sample_in_the_bag(out, duration)


@pytest.mark.system
@pytest.mark.slow
def test_a_storm_of_pairs_killed_at_once_loses_nothing_beside_a_cpu_hog(tmp_path):
    """--fault-storm 0.4 --fault-group 2, beside a process that keeps a core busy: five pairs
    killed at the same instant, the recorder with a publisher and the leader with the topology
    manager among them (the seed's draw, checked here). The bag is the reference bit for bit,
    every sample once."""
    out, duration, seed = tmp_path / "run", 2.4, 3
    victims = ["recorder", "leader", "topology_manager", *(f"agent_{i}" for i in PAPER.agent_ids)]
    storm = fault_storm(victims, duration, 0.4, seed, group=2)
    pairs = {tuple(e.target for e in storm if e.at_s == t) for t in {e.at_s for e in storm}}
    assert ("leader", "topology_manager") in pairs and ("agent_1", "recorder") in pairs, pairs
    with cpu_hog():
        res = el("run", SCENARIOS / "paper.yaml", "--duration", duration, "--out", out, "--fault-storm", 0.4,
                 "--fault-group", 2, "--fault-seed", seed, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "fault storm: 10 kills, 2 at once every 0.4 s" in res.stdout, res.stdout
    assert len(re.findall(r"event: (\w+) killed \(SIGKILL\)", res.stdout)) == 10, res.stdout
    _assert_the_reference_and_every_sample_in_the_bag(out, duration)


def _bag_steps(out, epoch_ns: int, period_ns: int) -> dict:
    """Per sample topic, the step of each message the bag holds, read with rosbags."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    steps: dict[str, list[int]] = {}
    with Reader(RunDir(out).bag) as reader:
        conns = [c for c in reader.connections if c.topic.endswith(("/state", "/estimate"))]
        for conn, _, raw in reader.messages(connections=conns):
            st = store.deserialize_cdr(raw, conn.msgtype).header.stamp
            stamp = st.sec * 10 ** 9 + st.nanosec
            steps.setdefault(conn.topic, []).append((stamp - epoch_ns) // period_ns if stamp else 0)
    return steps


@pytest.mark.system
@pytest.mark.slow
@pytest.mark.alone   # the wall clock runs on: beside another test's load its restarts outlast the run
def test_realtime_the_recorder_leader_and_an_agent_down_together_lose_nothing(tmp_path):
    """Realtime, --respawn: the recorder SIGKILLed and, while it waits to be started again, the
    leader and agent_2. Real time does not wait for them: each restarted node sends its dead
    writers' history again from its journal (the leader keeps the run's epoch and the steps it
    sent, and ticks on at the wall clock), and the restarted recorder gets it from there. Every
    sample a node's journal says it sent is in the bag once; the steps nobody was up for were
    never sent."""
    sc = load_scenario(SCENARIOS / "paper_200hz.yaml")
    out, duration = tmp_path / "run", 6.0
    run = el_popen("run", SCENARIOS / "paper_200hz.yaml", "--duration", duration, "--out", out, "--mode",
                   "realtime", "--respawn")
    try:
        _kill_when(run, out, 1.5, "recorder", "leader", "agent_2", apart_s=0.15)
        text, _ = run.communicate(timeout=300)
    finally:
        if run.poll() is None:
            run.kill()
    errors = [ln for ln in text.splitlines() if ln.startswith("error")]
    assert run.returncode == 0 and not errors, text
    for name in ("recorder", "leader", "agent_2"):
        assert f"restart: {name} started again" in text, text
    epoch = RunDir(out).read_run_info()["start_wall_ns"]
    got = _bag_steps(out, epoch, round(sc.period_s * 1e9))
    sent = {"/el/leader/state": np.fromfile(RunDir(out).journal("leader"), "<i8").tolist()}
    for i in sc.agent_ids:
        ks = journal_arrays(RunDir(out).journal(f"agent_{i}"), sc.agents[0].model.dof)["k"].tolist()
        sent[f"/el/agent_{i}/state"] = sent[f"/el/agent_{i}/estimate"] = ks
    assert len(sent["/el/agent_2/state"]) < round(duration / sc.period_s) + 1   # it missed steps while down
    for topic, steps in sent.items():
        assert sorted(got.get(topic, [])) == steps, topic
