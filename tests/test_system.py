"""Tier 3: the distributed system as real processes on real DDS, each test on its own domain."""
import json
import re
import select
import signal
import subprocess

import numpy as np
import pytest
import yaml

from conftest import SCENARIOS
from el_bringup.launcher import collect_trajectories
from el_bringup.supervision.processes import DomainLease
from el_experiment.reference import run_reference
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario
from sysutil import (
    ROOT,
    documented_topic_table,
    el,
    el_popen,
    node_pid,
    node_processes,
    probe_env,
    python,
    wait_for_simulated_time,
)

pytestmark = [pytest.mark.system]

CUT = 3.0


@pytest.fixture(scope="module")
def reference_cut():
    sc = load_scenario(SCENARIOS / "paper.yaml").with_duration(CUT)
    return sc, run_reference(sc)


def _compare(a, b):
    return {n: float(np.max(np.abs(getattr(a, n) - getattr(b, n)))) for n in ("q", "dq", "effort", "r_hat", "v_hat")}


def test_lockstep_equals_reference(lockstep_run, reference_cut):
    sc, ref = reference_cut
    got = collect_trajectories(sc, lockstep_run)
    for name in ("q", "dq", "r_hat", "v_hat", "effort"):
        assert not np.isnan(getattr(got, name)).any(), f"{name}: a step is missing"
    diffs = _compare(got, ref)
    assert max(diffs.values()) <= 1e-9, diffs
    doc = json.loads(RunDir(lockstep_run).metrics.read_text())
    assert doc["mode"] == "lockstep" and len(doc["per_second"]["err_q_max"]) == 3


def test_two_lockstep_runs_are_identical_bit_for_bit(lockstep_run, tmp_path, reference_cut):
    res = el("run", SCENARIOS / "paper.yaml", "--duration", CUT, "--out", tmp_path / "again")
    assert res.returncode == 0, res.stdout + res.stderr
    sc, _ = reference_cut
    diffs = _compare(collect_trajectories(sc, lockstep_run), collect_trajectories(sc, tmp_path / "again"))
    assert max(diffs.values()) == 0.0, diffs


def test_topics_types_and_qos_match_the_documented_table(live_run):
    table = documented_topic_table()
    assert len(table) >= 5
    expected = live_run.expected
    assert live_run.graph.returncode == 0, live_run.graph.stderr
    seen = json.loads(live_run.graph.stdout.strip().splitlines()[-1])
    probe = live_run.graph
    assert set(seen) == set(expected), probe.stderr
    for topic, row in expected.items():
        info = seen[topic]
        assert info["types"] == [row["type"]], topic
        if row["publisher"] == "every node":
            want_pubs = {"leader", "topology_manager", "agent_1", "agent_5"}
        else:
            m = re.search(r"agent_(\d+)", topic)
            want_pubs = {row["publisher"].replace("<i>", m.group(1) if m else "")}
        assert want_pubs <= set(info["publishers"]), (topic, info["publishers"])
        want = row["qos"].lower()
        for q in info["qos"]:
            assert q["reliability"].lower() in want and q["durability"].lower() in want, (topic, q, want)


def test_killed_agent_is_reported_and_nothing_is_left(tmp_path):
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 20, "--out", out)
    try:
        wait_for_simulated_time(out, 0.2)    # the run is moving: agent_3 is well past its start
        victim = node_pid(out, "agent_3")
        assert victim, "agent_3 never started"
        subprocess.run(["kill", "-9", str(victim)])
        text, _ = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode != 0
    assert "agent_3" in text and "died" in text
    assert node_processes(out) == []


def test_sigint_ends_run_cleanly(tmp_path):
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 20, "--out", out)
    wait_for_simulated_time(out, 0.2)        # the run is moving: every agent has samples to save
    run.send_signal(signal.SIGINT)
    text, _ = run.communicate(timeout=60)
    assert run.returncode == 130, text
    assert "interrupted" in text
    assert node_processes(out) == []
    # Each agent saved what it had sent before it stopped.
    assert (RunDir(out).agent_samples(1)).exists()


def test_bad_scenario_refused_before_any_process(tmp_path):
    data = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    data["controller"]["eta"] = -16
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    res = el("run", bad, "--out", tmp_path / "run", timeout=60)
    assert res.returncode == 2
    assert "controller.eta: must be in [0, 10000], got -16" in res.stderr
    assert not (tmp_path / "run").exists()


def test_malformed_messages_dropped_and_results_unchanged(tmp_path, reference_cut):
    lease = DomainLease()
    domain = lease.domain_id
    lease.release()
    out = tmp_path / "run"
    env = probe_env(domain)
    env["PYTHONPATH"] = ":".join(str(p) for p in sorted((ROOT / "ros_ws" / "src").iterdir()))
    inject = subprocess.Popen([python(), str(ROOT / "tests" / "inject_malformed.py"), "8"], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env)
    # Bounded: an injector that never gets its node up fails the test instead of hanging it.
    up = select.select([inject.stdout], [], [], 60)[0]
    if not up:
        inject.kill()
    assert up and inject.stdout.readline().strip() == "ready", inject.communicate(timeout=30)
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", CUT, "--out", out, "--domain-id", domain)
    sent, errors = inject.communicate(timeout=90)
    text, _ = run.communicate(timeout=120)
    assert run.returncode == 0, text
    assert int(sent.strip()) > 0, errors
    sc, ref = reference_cut
    diffs = _compare(collect_trajectories(sc, out), ref)
    assert max(diffs.values()) <= 1e-9, diffs
    dropped = sum(json.loads((RunDir(out).report(f"agent_{i}")).read_text())["dropped"] for i in range(1, 6))
    assert dropped > 0
    assert "dropped a message" in (RunDir(out).log("agent_2")).read_text() + \
        (RunDir(out).log("agent_3")).read_text() + (RunDir(out).log("agent_1")).read_text()


SKELETON_RUN = ("import sys; from pathlib import Path; from el_bringup.launcher import RunOptions, run; "
                "from el_experiment.scenario import load_scenario; "
                "run(load_scenario(sys.argv[1]), Path(sys.argv[2]), RunOptions(mode='realtime', quiet=True, skeleton=True))")


def _realtime_rates(out) -> dict[int, dict]:
    return {i: json.loads(RunDir(out).report(f"agent_{i}").read_text())["realtime"] for i in range(1, 6)}


@pytest.mark.alone
@pytest.mark.flaky(reruns=2)   # two runs against the wall clock: a dip of the VM's capacity in one is retried
def test_realtime_reaches_rate_at_200_hz(tmp_path):
    """A realtime run at 200 Hz holds its rate as well as the middleware does here and now: the
    project's run against its skeleton's (the same nodes, topics, QoS and ticks, agents that
    compute nothing), run just before it. On this 2-core VM the rate both reach varies from day to
    day (0.7 to 0.98 of 200 Hz, for the code before and after a change alike), so only their
    ratio says anything of the code; a step that costs the realtime loop its period falls well
    below it."""
    data = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    data.update(name="paper_200hz", communication_period_s=0.005, duration_s=3.0)
    sc_path = tmp_path / "paper_200hz.yaml"
    sc_path.write_text(yaml.safe_dump(data))
    skeleton = subprocess.run([python(), "-c", SKELETON_RUN, str(sc_path), str(tmp_path / "skeleton")],
                              capture_output=True, text=True, timeout=120)
    limit = _realtime_rates(tmp_path / "skeleton")
    out = tmp_path / "run"
    res = el("run", sc_path, "--mode", "realtime", "--out", out, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    rate = min(r["achieved_rate_hz"] for r in limit.values())
    ticks = min(r["ticks"] for r in limit.values())
    assert rate >= 0.5 * 200.0, ("the skeleton itself fell far short: the machine, not the code", limit,
                                 skeleton.stderr[-500:])
    for i, rep in _realtime_rates(out).items():
        assert rep["achieved_rate_hz"] >= 0.9 * rate, (i, rep, rate)
        # Every agent ran from the common t = 0 (the start barrier), none joined late.
        assert rep["ticks"] >= 0.9 * ticks, (i, rep, ticks)
    doc = json.loads(RunDir(out).metrics.read_text())
    assert doc["mode"] == "realtime" and all(c["pass"] is None for c in doc["claims"])


@pytest.mark.system
def test_subscriptions_follow_the_switching_topology(tmp_path):
    """An agent subscribes to a neighbour only while an edge from it is in force or
    announced, so `ros2 topic info -v /el/agent_2/state` shows its readers change with G_A; the
    run still equals the reference and the bag holds every sample."""
    sc = load_scenario(SCENARIOS / "paper.yaml").with_duration(5.8)
    out = tmp_path / "run"
    lease = DomainLease()
    domain = lease.domain_id
    lease.release()
    # The probe joins the domain first, so that its own discovery is over when the run moves.
    nodes = ",".join(["recorder", "leader", "topology_manager"] + [f"agent_{i}" for i in sc.agent_ids])
    probe = subprocess.Popen([python(), str(ROOT / "tests" / "subscription_probe.py"), str(out), "/el/agent_2/state",
                              "5.6", nodes], stdout=subprocess.PIPE, text=True, env=probe_env(domain))
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 5.8, "--out", out, "--domain-id", domain)
    try:
        text, _ = run.communicate(timeout=300)
    finally:
        probe_out, _ = probe.communicate(timeout=120)
    assert run.returncode == 0, text
    seen = json.loads(probe_out)
    changes = [(t, names) for n, (t, names) in enumerate(seen) if n == 0 or names != seen[n - 1][1]]
    # Mid-graph (away from the switches, where make-before-break holds both sets): agent_2's
    # state is read by the recorder and exactly the agents G_A,sigma gives an edge from agent 2
    # (the leader of a recorded lockstep run paces on the recorder's progress and reads none).
    # The probe's view lags: its simulated time is the slowest agent's progress file, and its
    # graph is what discovery has told it so far, later on a loaded machine. So within each
    # mid-graph interval (0.25 .. 0.7 s into the second) the readers it sees must reach exactly
    # G_A,sigma's, and never be an agent that neither this graph nor its neighbours in time give
    # an edge from agent 2. The graphs 1, 2, 3 of the fourth to sixth second: under load the
    # probe may know every node only some seconds into the run.
    def readers(t_s):
        graph = sc.topology.sensing[sc.topology.sigma(round(t_s * 1e9)) - 1]
        return {f"agent_{e.target}" for e in graph.edges if e.source == 2}

    for a in (3.25, 4.25, 5.25):
        b = a + 0.45
        want, allowed = readers(a), readers(a - 1) | readers(a) | readers(a + 1)
        mid = [set(names) for t, names in seen if a < t < b]
        context = (a, want, [c for c in changes if a - 0.3 < c[0] < b + 0.1])
        assert mid, (a, seen[:5])
        agents = [{n for n in names if n.startswith("agent_")} for names in mid]
        assert want in agents, context
        assert all(got <= allowed for got in agents) and all("recorder" in names for names in mid), context
    got, ref = collect_trajectories(sc, out), run_reference(sc)
    assert not any(_compare(got, ref).values()), _compare(got, ref)
    meta = yaml.safe_load((RunDir(out).bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert all(counts[f"/el/agent_{i}/{kind}"] == sc.n_steps + 1 for i in sc.agent_ids for kind in ("state", "estimate"))
