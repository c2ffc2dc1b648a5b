"""A run's time series as tidy tables: ``load_run(DIR)`` for Python, ``scripts/el export DIR``
for files (CSV, or Parquet through pyarrow).

A run directory is either a recorded run (its bag: the scenario it ran and every sample) or a
reference run (DIR/samples.npz and DIR/scenario.yaml). Every table is a mapping of column name
to a numpy array, all of one length, one row per observation (docs/analysis.md, "Exporting a
run"):

``joints``
    one row per sample k, agent and joint: ``k``, ``t_s`` [s], ``agent``, ``joint`` (its name),
    ``q`` [rad], ``dq`` [rad/s], ``effort`` (applied) and ``commanded`` [N m], ``r_hat`` [rad],
    ``v_hat`` [rad/s] (the agent's leader estimate), ``q_leader`` [rad], ``dq_leader`` [rad/s].
``errors``
    one row per sample: ``k``, ``t_s``, and the stacked norms ``err_q``, ``err_dq``,
    ``err_rhat``, ``err_vhat`` (el_experiment.metrics.stacked_errors) [rad], [rad/s].
``topology``
    one row per edge in force per interval: ``from_s``, ``until_s`` [s], ``sigma``, ``graph``
    (sensing or estimate), ``source``, ``target`` (0: the leader), ``weight``, ``outage``
    (the graph was empty then), ``origin`` (schedule or an operator's request). Empty for a
    reference run, whose topology is its scenario's schedule.

A sample a recorded run lacks is NaN, as in the analysis.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from el_analysis.recording import AnalysisError, read_recording, topology_segments
from el_experiment.metrics import stacked_errors
from el_experiment.run_dir import RunDir
from el_experiment.samples import Trajectories
from el_experiment.scenario import Scenario, ScenarioError, load_scenario

FORMATS = ("csv", "parquet")
TABLES = ("joints", "errors", "topology")

Table = dict[str, np.ndarray]


@dataclass(frozen=True)
class RunTables:
    """What :func:`load_run` returns: the scenario the run ran, its mode (reference, lockstep or
    realtime) and its tables (see the module's docstring)."""

    scenario: Scenario
    mode: str
    joints: Table
    errors: Table
    topology: Table

    def table(self, name: str) -> Table:
        return {"joints": self.joints, "errors": self.errors, "topology": self.topology}[name]


def _joints_table(traj: Trajectories, sc: Scenario) -> Table:
    steps, n, p = traj.q.shape
    names = np.array([sc.agents[c].model.joint_names[j] for c in range(n) for j in range(p)], dtype=object)
    rows = steps * n * p

    def per_sample(a: np.ndarray) -> np.ndarray:
        return a.reshape(rows)

    leader = lambda a: np.repeat(a[:, None, :], n, axis=1).reshape(rows)  # noqa: E731
    return {"k": np.repeat(np.arange(steps), n * p), "t_s": np.repeat(traj.t, n * p),
            "agent": np.tile(np.repeat([a.agent_id for a in sc.agents], p), steps),
            "joint": np.tile(names, steps), "q": per_sample(traj.q), "dq": per_sample(traj.dq),
            "effort": per_sample(traj.effort), "commanded": per_sample(traj.commanded),
            "r_hat": per_sample(traj.r_hat), "v_hat": per_sample(traj.v_hat),
            "q_leader": leader(traj.q0), "dq_leader": leader(traj.dq0)}


def _errors_table(traj: Trajectories) -> Table:
    return {"k": np.arange(len(traj.t)), "t_s": traj.t, **stacked_errors(traj)}


def _topology_table(records: list) -> Table:
    rows = [(r.from_s, r.until_s, r.sigma, graph, e[0], e[1], e[2] if len(e) > 2 else 1.0, outage, r.origin)
            for r in records
            for graph, edges, outage in (("sensing", r.sensing, r.sensing_outage),
                                         ("estimate", r.estimate, r.estimate_outage))
            for e in edges]
    names = ("from_s", "until_s", "sigma", "graph", "source", "target", "weight", "outage", "origin")
    kinds = (float, float, int, object, int, int, float, bool, object)
    return {name: np.array([row[c] for row in rows], dtype=kind) for c, (name, kind) in enumerate(zip(names, kinds))}


def load_run(run_dir: str | Path) -> RunTables:
    """Every time series of the run in ``run_dir`` as tidy tables; AnalysisError naming the
    directory when it holds neither a bag nor a reference run's samples."""
    run_dir = Path(run_dir)
    rd = RunDir(run_dir)
    if rd.bag.exists():
        rec = read_recording(run_dir)
        return RunTables(rec.scenario, rec.mode, _joints_table(rec.traj, rec.scenario), _errors_table(rec.traj),
                         _topology_table(topology_segments(rec.topology)))
    if rd.reference_samples.exists() and rd.scenario_copy.exists():
        try:
            sc = load_scenario(rd.scenario_copy)
            traj = Trajectories.load(rd.reference_samples)
        except (ScenarioError, OSError, ValueError, KeyError) as exc:
            raise AnalysisError(f"{run_dir}: the reference run does not load: {exc}") from exc
        if traj.q.shape[0] and len(traj.t) != sc.n_steps + 1:
            sc = sc.with_duration(float(traj.t[-1]))
        return RunTables(sc, "reference", _joints_table(traj, sc), _errors_table(traj), _topology_table([]))
    raise AnalysisError(f"{run_dir}: neither a recorded run (no bag/) nor a reference run (no samples.npz and "
                        "scenario.yaml)")


def _write_csv(table: Table, path: Path) -> None:
    names = list(table)
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(names)
        out.writerows(zip(*(table[n].tolist() for n in names)))


def _write_parquet(table: Table, path: Path) -> None:
    import pyarrow
    import pyarrow.parquet

    pyarrow.parquet.write_table(pyarrow.table({n: pyarrow.array(table[n].tolist()) for n in table}), path)


def export_run(run_dir: str | Path, out: str | Path, fmt: str = "csv") -> list[Path]:
    """Write :func:`load_run`'s tables into ``out`` as ``joints``, ``errors`` and ``topology``
    files of format ``fmt`` (csv or parquet); returns their paths."""
    if fmt not in FORMATS:
        raise AnalysisError(f"export: format {fmt!r}: one of {', '.join(FORMATS)}")
    tables = load_run(run_dir)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name in TABLES:
        path = out / f"{name}.{fmt}"
        (_write_csv if fmt == "csv" else _write_parquet)(tables.table(name), path)
        written.append(path)
    return written
