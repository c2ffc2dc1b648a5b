"""A run's time series as tidy tables (el_analysis.export): ``load_run`` for Python and
``scripts/el export`` for files, read back by readers of their own."""
import csv

import numpy as np
import pytest

from conftest import SCENARIOS
from el_analysis.export import export_run, load_run
from el_analysis.recording import AnalysisError, read_recording
from el_experiment.metrics import stacked_errors
from el_experiment.reference import reference_run, run_reference
from el_experiment.scenario import load_scenario
from sysutil import el

SERIES = ("q", "dq", "effort", "commanded", "r_hat", "v_hat")


@pytest.fixture(scope="module")
def reference_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "ref"
    sc = load_scenario(SCENARIOS / "robots" / "ur_team.yaml").with_duration(0.02)
    reference_run(sc, out)
    return out, sc


def _csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def test_load_run_gives_a_reference_runs_series_one_row_per_sample_agent_and_joint(reference_dir):
    out, sc = reference_dir
    traj, tables = run_reference(sc), load_run(out)
    steps, n, p = traj.q.shape
    assert tables.mode == "reference" and tables.scenario.name == "ur_team"
    assert len(tables.joints["q"]) == steps * n * p == 21 * 5 * 6
    # Row (k, agent i, joint j) holds the agent's series at k: agent 3's elbow at k = 7.
    row = 7 * n * p + 2 * p + 2
    assert (tables.joints["k"][row], tables.joints["agent"][row], tables.joints["joint"][row]) == (7, 3, "elbow_joint")
    for name in SERIES:
        assert np.array_equal(tables.joints[name].reshape(steps, n, p), getattr(traj, name)), name
    assert np.array_equal(tables.joints["q_leader"].reshape(steps, n, p)[:, 4], traj.q0)
    assert np.array_equal(tables.errors["err_q"], stacked_errors(traj)["err_q"])


def test_the_csv_export_reads_back_with_the_standard_library(reference_dir, tmp_path):
    out, sc = reference_dir
    written = export_run(out, tmp_path / "csv")
    assert [p.name for p in written] == ["joints.csv", "errors.csv", "topology.csv"]
    header, rows = _csv(tmp_path / "csv" / "joints.csv")
    assert header == ["k", "t_s", "agent", "joint", *SERIES, "q_leader", "dq_leader"]
    traj = run_reference(sc)
    effort = np.array([float(r[header.index("effort")]) for r in rows]).reshape(traj.effort.shape)
    assert np.array_equal(effort, traj.effort)   # every digit: floats are written as repr
    header, rows = _csv(tmp_path / "csv" / "errors.csv")
    assert header == ["k", "t_s", "err_q", "err_dq", "err_rhat", "err_vhat"] and len(rows) == 21


def test_the_parquet_export_is_parquet_with_the_same_columns(reference_dir, tmp_path):
    import pyarrow.parquet

    out, _ = reference_dir
    export_run(out, tmp_path / "pq", "parquet")
    path = tmp_path / "pq" / "joints.parquet"
    data = path.read_bytes()
    assert data[:4] == data[-4:] == b"PAR1"   # the format's own framing
    table = pyarrow.parquet.read_table(path)
    assert table.num_rows == 21 * 5 * 6
    assert table.column("q").to_pylist() == load_run(out).joints["q"].tolist()


def test_a_directory_without_a_run_is_one_line(tmp_path):
    with pytest.raises(AnalysisError) as err:
        load_run(tmp_path)
    assert str(err.value).startswith(f"{tmp_path}: neither a recorded run") and "\n" not in str(err.value)
    with pytest.raises(AnalysisError, match="format 'xlsx': one of csv, parquet"):
        export_run(tmp_path, tmp_path / "out", "xlsx")


@pytest.mark.system
def test_a_recorded_runs_export_holds_its_bag_and_its_topology(lockstep_run, tmp_path):
    res = el("export", lockstep_run, "--out", tmp_path / "x")
    assert res.returncode == 0, res.stderr
    assert "joints.csv (" in res.stdout
    rec, tables = read_recording(lockstep_run), load_run(lockstep_run)
    assert tables.mode == "lockstep"
    assert np.array_equal(tables.joints["q"].reshape(rec.traj.q.shape), rec.traj.q, equal_nan=True)
    header, rows = _csv(tmp_path / "x" / "topology.csv")
    assert header == ["from_s", "until_s", "sigma", "graph", "source", "target", "weight", "outage", "origin"]
    # paper.yaml switches every second through three graphs of 5 or 6 edges each, per family.
    first = [r for r in rows if float(r[0]) == 0.0]
    assert {r[3] for r in first} == {"sensing", "estimate"} and {r[2] for r in first} == {"1"}
    assert sorted({int(r[2]) for r in rows}) == [1, 2, 3]
