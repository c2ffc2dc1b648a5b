"""Issue 12, faults: a node SIGKILLed in the middle of a run is started again by the launcher
(--respawn) and resumes where it was; the lockstep result equals the reference bit for bit and
the bag holds every message once, or, for the recorder, states the interval it missed."""
import json
import os
import signal
import time

import numpy as np
import pytest
import yaml

from el_bringup.launcher import collect_trajectories
from el_experiment.reference import run_reference
from el_experiment.scenario import load_scenario
from conftest import SCENARIOS
from sysutil import el, el_popen, wait_for_simulated_time

PAPER = load_scenario(SCENARIOS / "paper.yaml")
DURATION = 3.0


def _kill_during_run(tmp_path, victims, at_s=1.0, *extra):
    """A recorded lockstep run of paper.yaml with --respawn, each of ``victims`` SIGKILLed (by
    its pid in DIR/run.json, as a user would) once simulated time has passed ``at_s``."""
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", DURATION, "--out", out, "--respawn", *extra)
    try:
        wait_for_simulated_time(out, at_s, timeout=120)
        pids = json.loads((out / "run.json").read_text())["pids"]
        for name in victims:
            os.kill(pids[name], signal.SIGKILL)
            time.sleep(0.3)
    finally:
        text, _ = run.communicate(timeout=400)
    return out, run.returncode, text


def _bag_counts(out):
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return meta, {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}


def _assert_equal_to_reference_and_complete(out, returncode, text, victims):
    assert returncode == 0, text
    for name in victims:
        assert f"restart: {name} died (killed by SIGKILL)" in text and f"restart: {name} started again" in text, text
    sc = PAPER.with_duration(DURATION)
    got, ref = collect_trajectories(sc, out), run_reference(sc)
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(got, name), getattr(ref, name)), name
    # The bag: every sample once (the repeats a restart sends are not recorded twice), and as
    # many messages per topic as the nodes say they sent.
    _, counts = _bag_counts(out)
    steps = round(DURATION / sc.period_s) + 1
    for i in sc.agent_ids:
        assert counts[f"/el/agent_{i}/state"] == counts[f"/el/agent_{i}/estimate"] == steps
    assert counts["/el/leader/state"] == steps and counts["/clock"] == steps
    res = el("analyze", out, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    report = (out / "report" / "report.md").read_text()
    assert "samples missing" not in report and "duplicate sample" not in report, report


@pytest.mark.system
def test_an_agent_killed_and_started_again_resumes_bit_for_bit(tmp_path):
    out, rc, text = _kill_during_run(tmp_path, ["agent_3"])
    _assert_equal_to_reference_and_complete(out, rc, text, ["agent_3"])
    report = json.loads((out / "reports" / "agent_3.json").read_text())
    assert 900 <= report["resumed_from_step"] <= 2900
    log = (out / "logs" / "agent_3.log").read_text()
    assert "started again by the launcher" in log and f"resuming from its sample {report['resumed_from_step']}" in log


@pytest.mark.system
def test_the_leader_and_the_topology_manager_killed_and_started_again_resume_bit_for_bit(tmp_path):
    victims = ["leader", "topology_manager"]
    out, rc, text = _kill_during_run(tmp_path, victims)
    _assert_equal_to_reference_and_complete(out, rc, text, victims)
    leader = json.loads((out / "reports" / "leader.json").read_text())
    assert leader["resumed_from_step"] is not None and leader["resumed_from_step"] >= 900
    # The topology manager announced every change again from the schedule; the agents took the
    # repeats as what they are (no update refused as forged).
    for i in PAPER.agent_ids:
        agent = json.loads((out / "reports" / f"agent_{i}.json").read_text())
        assert agent["forged_topologies"] == 0 and agent["dropped"] == 0, agent


@pytest.mark.system
def test_a_recorder_killed_and_started_again_splits_the_bag_and_states_the_gap(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    out, rc, text = _kill_during_run(tmp_path, ["recorder"])
    assert "restart: recorder died (killed by SIGKILL)" in text and "restart: recorder started again" in text, text
    # The run itself is untouched. In lockstep the run waits for the new recorder, and what the
    # first one had not written yet is still in the writers' histories: nothing is lost...
    sc = PAPER.with_duration(DURATION)
    got, ref = collect_trajectories(sc, out), run_reference(sc)
    assert np.array_equal(got.q, ref.q) and np.array_equal(got.v_hat, ref.v_hat)
    assert rc == 0, text
    meta, counts = _bag_counts(out)
    assert meta["relative_file_paths"] == ["bag_0.mcap", "bag_1.mcap"]
    assert [f["path"] for f in meta["files"]] == meta["relative_file_paths"]
    assert sum(f["message_count"] for f in meta["files"]) == meta["message_count"]
    gaps = json.loads(meta["custom_data"]["el.gaps"])
    assert len(gaps) == 1 and gaps[0]["after"] == "bag_0.mcap" and gaps[0]["seconds"] > 0
    # Both files complete: the first one was completed by the second recorder. Every reader
    # reads both, each message once.
    n_mcap, stamps = 0, {}
    for name in meta["relative_file_paths"]:
        with open(out / "bag" / name, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            assert reader.get_summary() is not None
            for _, ch, m, msg in reader.iter_decoded_messages():
                n_mcap += 1
                if ch.topic == "/el/agent_3/state":
                    k = round((msg.header.stamp.sec * 1e9 + msg.header.stamp.nanosec) / 1e6)
                    stamps[k] = stamps.get(k, 0) + 1
    assert n_mcap == meta["message_count"]
    assert max(stamps.values()) == 1 and stamps.keys() >= {0, 3000}
    assert sorted(stamps) == list(range(3001))
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(out / "bag") as reader:
        n_rosbags = sum(1 for conn, _, raw in reader.messages() if store.deserialize_cdr(raw, conn.msgtype) is not None)
    assert n_rosbags == n_mcap
    res = el("analyze", out, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    report = (out / "report" / "report.md").read_text()
    assert "the recorder restarted: nothing was recorded for" in report, report
    # ... but the interval in which nothing was recorded is stated, not silently joined.
    assert "samples missing" not in report and "duplicate sample" not in report, report
