"""The soak: its scenario repeats the schedule, its verdicts catch growth, drift and loss, and a
short realtime soak of the real network records every sample in a bag split at its size."""
import json
import time

import pytest
from mcap.reader import make_reader

from conftest import SCENARIOS
from el_bringup.studies.soak import (
    MEMORY_GROWTH_MAX,
    cpu_per_simulated_second,
    lateness_verdicts,
    memory_verdicts,
    soak_scenario,
)
from el_bringup.supervision.run_state import simulated_time_s
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario
from sysutil import el

PAPER = load_scenario(SCENARIOS / "paper.yaml")


def test_the_soak_scenario_repeats_the_outage_once_per_scenario_length(tmp_path):
    sc = soak_scenario(PAPER, 95.0, tmp_path)
    assert sc.duration_s == 95.0 and sc.name == "paper_soak"
    outages = [(o.start_ns / 1e9, o.end_ns / 1e9) for o in sc.topology.outages]
    assert outages == [(10.0, 20.0), (50.0, 60.0), (90.0, 95.0)]
    for t in (5.0, 47.5, 55.0, 85.25):   # the switching law goes on as the scenario defines it
        ns = round(t * 1e9)
        assert sc.topology.sigma(ns) == PAPER.topology.sigma(ns)
        assert sc.topology.sensing_edges(ns) == PAPER.topology.sensing_edges(ns)
    assert sc.topology.estimate_edges(round(55e9)) == ()
    assert sc.agents == PAPER.agents and sc.controller == PAPER.controller


def _rows(rss_of, lateness_of=None, n=20, step_s=10.0):
    """Samples every ``step_s`` of wall time; node values from functions of the sample index."""
    rows = []
    for k in range(n):
        nodes = {"agent_1": {"pid": 7, "rss_mb": rss_of(k), "cpu_s": 0.5 * k, "published": 0, "steps": 1000 * k}}
        if lateness_of is not None:
            nodes["agent_1"]["lateness"] = {"lateness_p99_ms": lateness_of(k)}
        rows.append({"wall_s": k * step_s, "sim_s": float(k), "nodes": nodes})
    return rows


def test_memory_that_grows_after_settling_is_not_flat_and_start_up_growth_is_forgiven():
    start_up = memory_verdicts(_rows(lambda k: 40.0 if k < 6 else 70.0), settle_s=60.0)["agent_1"]
    assert start_up["flat"] and start_up["settled_mb"] == 70.0
    leak = memory_verdicts(_rows(lambda k: 70.0 + 0.5 * k), settle_s=60.0)["agent_1"]
    assert leak["growth"] > MEMORY_GROWTH_MAX and not leak["flat"]


def test_a_node_restarted_by_a_storm_is_judged_across_its_processes():
    """Each process starts small and grows to its working size: restarts every 4 samples are flat
    when each process reaches the same size, and a size that grows from process to process (a
    leak that outlives a restart) is not."""
    def storm(rss_of):
        rows = _rows(rss_of, n=40)
        for k, row in enumerate(rows):
            row["nodes"]["agent_1"]["pid"] = 100 + k // 4
        return rows
    steady = memory_verdicts(storm(lambda k: 40.0 if k % 4 == 0 else 70.0), settle_s=60.0)["agent_1"]
    assert steady["restarted"] and steady["flat"] and steady["max_mb"] == 70.0, steady
    growing = memory_verdicts(storm(lambda k: (40.0 if k % 4 == 0 else 70.0) + 2.0 * (k // 4)), settle_s=60.0)
    assert not growing["agent_1"]["flat"], growing


def test_lateness_that_drifts_is_not_flat_and_a_steady_one_is():
    assert lateness_verdicts(_rows(lambda k: 70.0, lambda k: 0.4 + 0.01 * (k % 3)), 0.0)["agent_1"]["flat"]
    drift = lateness_verdicts(_rows(lambda k: 70.0, lambda k: 0.4 + 0.5 * k), 0.0)["agent_1"]
    assert not drift["flat"] and drift["last_quarter_p99_ms"] > drift["first_quarter_p99_ms"]


def test_the_run_time_is_the_wall_clock_since_t0_in_realtime_and_the_slowest_agent_in_lockstep(tmp_path):
    samples = RunDir(tmp_path).samples
    samples.mkdir()
    for a in PAPER.agents:   # every agent's progress file, one far behind
        (samples / f"agent_{a.agent_id}.progress").write_text("0.5" if a.agent_id == 3 else "7.25")
    assert simulated_time_s(tmp_path, PAPER, "lockstep") == 0.5
    assert simulated_time_s(tmp_path, PAPER, "realtime") is None   # no epoch yet
    (samples / "leader.start").write_text(f"{time.time_ns() - 2_000_000_000}\n")
    assert 2.0 <= simulated_time_s(tmp_path, PAPER, "realtime") < 2.0 + 5.0
    (samples / "leader.start").write_text(f"{time.time_ns() + 60_000_000_000}\n")
    assert simulated_time_s(tmp_path, PAPER, "realtime") is None   # t = 0 is still to come
    (samples / "leader.start").write_text(f"{time.time_ns() - round(2 * PAPER.duration_s * 1e9)}\n")
    assert simulated_time_s(tmp_path, PAPER, "realtime") == PAPER.duration_s


def test_cpu_per_simulated_second_is_per_interval_and_breaks_at_a_respawn():
    rows = _rows(lambda k: 70.0, n=4)
    rows[2]["nodes"]["agent_1"]["pid"] = rows[3]["nodes"]["agent_1"]["pid"] = 8
    assert cpu_per_simulated_second(rows) == {"agent_1": [0.5, None, 0.5]}


@pytest.mark.system
@pytest.mark.slow
def test_a_short_realtime_soak_records_everything_in_a_split_bag_and_samples_every_node(tmp_path):
    out = tmp_path / "soak"
    res = el("soak", "paper_200hz", "--minutes", 0.25, "--mode", "realtime", "--interval", 1.5, "--settle", 6,
             "--max-bag-size", 1, "--out", out, timeout=300)
    doc = json.loads((out / "soak.json").read_text())
    assert res.returncode == (0 if doc["flat"] else 1), res.stdout + res.stderr
    assert "every published message is in the bag" in res.stdout and doc["complete"] and not doc["lost"]
    assert doc["simulated_s"] == 15.0 and (out / "soak.png").stat().st_size > 10_000
    nodes = {"leader", "topology_manager", "recorder", *(f"agent_{i}" for i in PAPER.agent_ids)}
    assert set(doc["memory"]) == nodes and set(doc["lateness"]) == {f"agent_{i}" for i in PAPER.agent_ids}
    # Every node in every sample while the run goes (after its end, finished nodes have left /proc).
    going = [r for r in doc["samples"] if r["sim_s"] is not None and 0 < r["sim_s"] < doc["simulated_s"]]
    assert len(going) >= 6 and all(set(r["nodes"]) == nodes for r in going), [sorted(r["nodes"]) for r in going]
    last = doc["samples"][-1]
    assert last["nodes"]["recorder"]["recorded"] > 0 and last["bag_bytes"] > 2 ** 20
    # Split at 1 MiB: several files, each whole, together every message the recorder counted.
    files = doc["bag_files"]
    assert len(files) >= 2
    total = 0
    for name in files:
        with open(RunDir(out).bag / name, "rb") as fh:
            total += make_reader(fh).get_summary().statistics.message_count
    recorded = json.loads((RunDir(out).report("recorder")).read_text())["recorded"]
    assert total == sum(recorded.values())
