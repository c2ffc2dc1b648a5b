"""``scripts/el sweep`` (el_experiment.sweep): a grid of scenario field values, one reference
run per point as a Dask task (a local cluster, or a running scheduler with scripts/el workers),
the table its rows make, a sweep resumed over its folder, and a worker lost mid-sweep."""
import contextlib
import csv
import os
import signal
import socket
import subprocess

import numpy as np
import pyarrow.parquet
import pytest

from conftest import ROOT, SCENARIOS
from el_bringup.studies.sweep_runs import sweep_task
from el_experiment.metrics import metrics
from el_experiment.overrides import load_scenario_with
from el_experiment.reference import run_reference
from el_experiment.scenario import ScenarioError
from el_experiment.sweep import (
    SEED_BALL_DQ,
    SEED_BALL_Q,
    check_points,
    grid,
    mean_interval,
    parse_field,
    point_key,
    seed_sets,
    summarise,
    sweep,
    write_parquet,
)
from sysutil import el, free_port

PAPER = str(SCENARIOS / "paper.yaml")


def test_values_split_at_commas_outside_brackets_and_read_as_yaml():
    assert parse_field("controller.beta=20, 30.5", PAPER).values == (20, 30.5)
    assert parse_field("agents[0].q0=[0, 1],[1.5, 0]", PAPER).values == ([0, 1], [1.5, 0])
    assert parse_field("controller.epsilon=null,0.5", PAPER).values == (None, 0.5)
    with pytest.raises(ScenarioError, match=r"--set controller.beta: 'controller.beta' is not PATH=V1,V2"):
        parse_field("controller.beta", PAPER)


def test_the_grid_is_the_product_or_the_fields_side_by_side():
    a, b = parse_field("controller.beta=1,2", PAPER), parse_field("controller.eta=3,4", PAPER)
    assert grid([a, b], False, PAPER) == [(1, 3), (1, 4), (2, 3), (2, 4)]
    assert grid([a, b], True, PAPER) == [(1, 3), (2, 4)]
    with pytest.raises(ScenarioError) as err:
        grid([a, parse_field("controller.mu=1,2,3", PAPER)], True, PAPER)
    assert "--zip: the fields have different numbers of values (controller.beta: 2, controller.mu: 3)" in str(err.value)


def test_every_point_is_checked_before_any_run(tmp_path):
    fields = [parse_field("controller.beta=20,-1", PAPER)]
    with pytest.raises(ScenarioError) as err:
        check_points(PAPER, fields, grid(fields, False, PAPER), 0.3)
    assert "controller.beta" in str(err.value) and "\n" not in str(err.value)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.cli
def test_a_sweeps_rows_are_its_runs_and_a_resumed_sweep_runs_nothing_twice(tmp_path):
    fields = [parse_field("controller.beta=20,30", PAPER), parse_field("controller.eta=10,16", PAPER)]
    points = grid(fields, False, PAPER)
    first = list(sweep(PAPER, fields, points[:3], tmp_path, 0.3, jobs=2))
    assert len(first) == 3
    rest = list(sweep(PAPER, fields, points, tmp_path, 0.3, jobs=2))   # started again over its folder
    assert [r["point"] for r in rest] == [point_key(fields, points[3])]
    rows = {r["point"]: r for r in _rows(tmp_path / "sweep.csv")}
    assert len(rows) == 4 and {r["machine"] for r in rows.values()} == {socket.gethostname()}
    # A row holds what that point's run gives on its own.
    sc = load_scenario_with(PAPER, ["controller.beta=30", "controller.eta=16"]).with_duration(0.3)
    doc = metrics(run_reference(sc), sc, "reference")
    row = rows[point_key(fields, (30, 16))]
    assert (row["controller.beta"], row["controller.eta"]) == ("30", "16")
    assert float(row["err_q_tail_max"]) == doc["summary"]["err_q_tail_max"]
    assert float(row["claim3_measured"]) == next(c["measured"] for c in doc["claims"] if c["id"] == 3)
    assert pyarrow.parquet.read_table(write_parquet(tmp_path)).num_rows == 4


@pytest.mark.cli
def test_the_sweep_command_writes_its_table_and_figures(tmp_path):
    res = el("sweep", "paper", "--duration", 0.2, "--set", "controller.beta=20,30", "--jobs", 2, "--out", tmp_path)
    assert res.returncode == 0, res.stderr
    assert len(_rows(tmp_path / "sweep.csv")) == 2
    assert {p.suffix for p in tmp_path.glob("sweep_controller_beta.*")} == {".png", ".pdf", ".svg"}
    bad = el("sweep", "paper", "--set", "controller.betta=1,2", "--out", tmp_path / "bad")
    assert bad.returncode == 2 and "controller.betta: unknown key" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and not (tmp_path / "bad").exists()



class _DaskCluster:
    """A real Dask scheduler and ``workers`` scripts/el workers, each its own process group."""

    def __init__(self, workers):
        self.address = f"tcp://127.0.0.1:{free_port()}"
        port = self.address.rsplit(":", 1)[1]
        self.scheduler = subprocess.Popen([str(ROOT / "scripts" / "el"), "scheduler", "--port", port],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        self.workers = [subprocess.Popen([str(ROOT / "scripts" / "el"), "worker", self.address, "--nworkers", "1"],
                                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                         start_new_session=True) for _ in range(workers)]
        from distributed import Client

        with Client(self.address, timeout="60s") as client:
            client.wait_for_workers(workers, timeout=120)

    def kill(self, proc):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)

    def close(self):
        for proc in [*self.workers, self.scheduler]:
            self.kill(proc)


@pytest.fixture
def cluster():
    made = _DaskCluster(2)
    yield made
    made.close()


def _numbers(rows):
    """The rows without what differs from run to run (wall time) or machine to machine."""
    return sorted(tuple((k, v) for k, v in r.items() if k not in ("wall_s", "machine")) for r in rows)


@pytest.mark.cli
def test_a_sweep_on_a_running_cluster_equals_the_local_one_and_survives_a_lost_worker(cluster, tmp_path):
    fields = [parse_field("controller.beta=20,30", PAPER), parse_field("controller.eta=10,16", PAPER)]
    points = grid(fields, False, PAPER)
    local = list(sweep(PAPER, fields, points, tmp_path / "local", 0.6, jobs=2))
    rows, killed = [], False
    for row in sweep(PAPER, fields, points, tmp_path / "remote", 0.6, jobs=1, scheduler=cluster.address):
        rows.append(row)
        if not killed:   # the first row is in: one of the two workers dies with a task of its own
            cluster.kill(cluster.workers[0])
            killed = True
    table = _rows(tmp_path / "remote" / "sweep.csv")
    assert len(table) == len(points) == len({r["point"] for r in table})   # every point once
    assert _numbers(table) == _numbers(_rows(tmp_path / "local" / "sweep.csv"))
    assert _numbers(rows) == _numbers(local)


def test_a_seed_moves_the_initial_state_within_its_ball_and_draws_the_phases_and_seed_0_is_the_scenario():
    assert seed_sets(PAPER, [], 0) == []
    sets = seed_sets(PAPER, ["controller.beta=30"], 4)
    assert sets == seed_sets(PAPER, ["controller.beta=30"], 4) != seed_sets(PAPER, ["controller.beta=30"], 5)
    plain, seeded = load_scenario_with(PAPER, []), load_scenario_with(PAPER, sets)
    for a, b in zip(plain.agents, seeded.agents):
        assert 0 < max(abs(x - y) for x, y in zip(a.q0, b.q0)) <= SEED_BALL_Q
        assert 0 < max(abs(x - y) for x, y in zip(a.dq0, b.dq0)) <= SEED_BALL_DQ
        assert b.disturbance.amplitude == a.disturbance.amplitude and b.disturbance.frequency == a.disturbance.frequency
        assert b.disturbance.phase != a.disturbance.phase
    assert seeded.controller == plain.controller and seeded.topology == plain.topology


def test_the_95_percent_interval_is_students():
    mean, half = mean_interval([1.0, 2.0, 3.0])
    assert mean == 2.0 and half == pytest.approx(4.303 / 3 ** 0.5)   # t(0.975, 2) s / sqrt(n), s = 1
    assert mean_interval([2.0, float("nan")])[0] == 2.0 and np.isnan(mean_interval([2.0])[1])


@pytest.mark.cli
def test_seeds_give_rows_per_seed_and_a_summary_with_intervals(tmp_path):
    fields = [parse_field("controller.beta=20,30", PAPER)]
    rows = list(sweep(PAPER, fields, grid(fields, False, PAPER), tmp_path, 0.3, jobs=2, seeds=3))
    assert sorted((r["controller.beta"], r["seed"]) for r in rows) == [(b, s) for b in ("20", "30") for s in range(3)]
    summary = _rows(summarise(tmp_path, fields))
    assert [(r["controller.beta"], r["runs"]) for r in summary] in ([("20", "3"), ("30", "3")], [("30", "3"), ("20", "3")])
    mine = [float(r["err_q_tail_max"]) for r in _rows(tmp_path / "sweep.csv") if r["controller.beta"] == "20"]
    mean, half = mean_interval(mine)
    row = next(r for r in summary if r["controller.beta"] == "20")
    assert float(row["err_q_tail_max_mean"]) == mean and float(row["err_q_tail_max_ci95"]) == half > 0


@pytest.mark.system
def test_a_lockstep_sweep_gives_the_reference_sweeps_rows(tmp_path):
    """Each point a lockstep ROS 2 run in a domain of its own, on the local cluster: its row is
    the reference run's, but for the wall time (lockstep equals its reference bit for bit)."""
    fields = [parse_field("controller.beta=20,30", PAPER)]
    points = grid(fields, False, PAPER)
    distributed = {r["point"]: r for r in sweep(PAPER, fields, points, tmp_path / "l", 0.3, jobs=2,
                                                task=sweep_task("lockstep"))}
    reference = {r["point"]: r for r in sweep(PAPER, fields, points, tmp_path / "r", 0.3, jobs=2)}
    assert distributed.keys() == reference.keys() and len(distributed) == 2
    for key, row in distributed.items():
        assert row["exit_code"] in (0, 4)   # 4: a claim of the cut run failed, as the reference says too
        assert {k: v for k, v in row.items() if k not in ("wall_s", "exit_code")} == {
            k: v for k, v in reference[key].items() if k != "wall_s"}
    refused = el("sweep", "paper", "--set", "controller.beta=20,30", "--repeat", 3, "--out", tmp_path / "x")
    assert refused.returncode == 2 and "a reference run is deterministic" in refused.stderr


@pytest.mark.cli
def test_a_scheduler_that_cannot_be_reached_or_a_bad_address_is_one_line(tmp_path):
    bad = el("sweep", "paper", "--set", "controller.beta=20,30", "--scheduler", "127.0.0.1:8786")
    assert bad.returncode == 2 and "'127.0.0.1:8786' is not tcp://HOST:PORT" in bad.stderr
    gone = el("sweep", "paper", "--set", "controller.beta=20,30", "--scheduler", f"tcp://127.0.0.1:{free_port()}",
              "--out", tmp_path, timeout=120)
    assert gone.returncode == 1 and len(gone.stderr.strip().splitlines()) == 1
    assert "cannot be reached within 20 s" in gone.stderr
