"""A sweep: one scenario run at every point of a grid of field values (``--set PATH=V1,V2,...``),
one row of results per run (no ROS; the runs are reference runs, in Dask's worker processes).

The grid is the product of the fields' values, or with ``zip`` their values side by side. Every
point's scenario is loaded and checked before the first run. A row holds the point's values,
each claim's measured value, threshold, margin and verdict, the tail errors, the run's wall time
and the machine it ran on; rows are appended to DIR/sweep.csv as runs end, so a sweep started
again over its folder runs only the points it lacks. The runs are Dask tasks: on a local cluster
of the machine's cores, or on a running cluster (``scripts/el scheduler``, and ``scripts/el
worker`` on each machine). The studies are presets of it (el_experiment.presets).
"""
from __future__ import annotations

import contextlib
import csv
import itertools
import json
import math
import os
import socket
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from el_experiment.metrics import metrics
from el_experiment.overrides import load_scenario_with
from el_experiment.reference import RunDiverged, run_reference
from el_experiment.scenario import ScenarioError
from el_experiment.yamlfile import yaml_value

SEED_BALL_Q = 0.05
"""[rad]: a seed moves each agent's initial q by up to this much per joint (uniform)."""
SEED_BALL_DQ = 0.05
"""[rad/s]: and its initial dq by up to this much per joint (uniform)."""
CLAIMS = (1, 2, 3, 4, 5)
TAILS = ("err_q_tail_max", "err_q_tail_rms", "err_rhat_tail_max", "err_q_before_outage", "err_q_outage_max")
RUN_COLUMNS = ("observer_reconvergence_s", "peak_torque_nm", "peak_over_rating", "saturated_share", "diverged",
               "real_time_factor", "rate_held", "missing_data_steps")
MAX_POINTS = 10000
LINK_KEYS = ("delay_ms", "jitter_ms", "loss_percent")
"""``--set link.KEY=V``: not the scenario's but a lockstep or realtime run's network: every agent
on its own host, each agent's link impaired so (el_bringup.studies.sweep_runs); null: one host."""
MAX_LINK_DELAY_MS = 10_000.0
RESULTS = "sweep.csv"


class SweepError(ValueError):
    """A sweep cannot go on: its cluster cannot be reached, or one of its runs failed (the rows
    written before stay, and a sweep started again over its folder goes on from them)."""


@dataclass(frozen=True)
class SweptField:
    """One ``--set PATH=V1,V2,...`` of a sweep: the field's dotted path and its values."""

    path: str
    values: tuple[Any, ...]

    def sets(self, value: Any) -> str:
        return f"{self.path}={json.dumps(value)}"


def split_values(text: str) -> list[str]:
    """V1,V2,... split at the commas outside brackets (``[0, 1],[1, 0]`` is two values)."""
    out, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            out.append(text[start:i])
            start = i + 1
    out.append(text[start:])
    return [v.strip() for v in out]


def parse_field(item: str, source: str) -> SweptField:
    """``PATH=V1,V2,...`` as a :class:`SweptField`; ScenarioError (field ``--set PATH``)."""
    path, eq, text = item.partition("=")
    path = path.strip()
    if not eq or not path or not text.strip():
        raise ScenarioError(source, f"--set {path or item}", f"{item!r} is not PATH=V1,V2,...")
    values = []
    for v in split_values(text):
        try:
            values.append(yaml_value(v))
        except yaml.YAMLError as exc:
            raise ScenarioError(source, f"--set {path}",
                                f"{v!r} is not a YAML value: {str(exc).splitlines()[0]}") from None
    return SweptField(path, tuple(values))


def grid(fields: Sequence[SweptField], zipped: bool, source: str) -> list[tuple[Any, ...]]:
    """The points: one value per field, the fields' product or (``zipped``) their values side by side."""
    if zipped:
        sizes = {len(f.values) for f in fields}
        if len(sizes) > 1:
            raise ScenarioError(source, "--zip", "the fields have different numbers of values "
                                f"({', '.join(f'{f.path}: {len(f.values)}' for f in fields)})")
        points = list(zip(*(f.values for f in fields)))
    else:
        points = list(itertools.product(*(f.values for f in fields)))
    if len(points) > MAX_POINTS:
        raise ScenarioError(source, "--set", f"{len(points)} runs; at most {MAX_POINTS}")
    return points


def _as_key(value: Any) -> Any:
    """A value as a point's identity has it: every number a float (``5`` and ``5.0`` are one point)."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, (list, tuple)):
        return [_as_key(v) for v in value]
    if isinstance(value, dict):
        return {k: _as_key(v) for k, v in value.items()}
    return value


def point_key(fields: Sequence[SweptField], point: Sequence[Any], seed: int = 0, repetition: int = 0) -> str:
    """The row's identity in DIR/sweep.csv: its values (numbers as floats), seed and repetition as
    JSON, in field order."""
    return json.dumps({**{f.path: _as_key(v) for f, v in zip(fields, point)}, "seed": seed, "repetition": repetition},
                      sort_keys=False)


def seed_sets(source: str, sets: Sequence[str], seed: int) -> list[str]:
    """What seed ``seed`` changes of the scenario (with ``sets`` applied), as more --set items.

    Seed 0 is the scenario as it is. Any other seed, from its own random generator, moves each
    agent's q0 and dq0 by a uniform draw within SEED_BALL_Q [rad] and SEED_BALL_DQ [rad/s] per
    joint, gives each joint's disturbance a uniform phase in [0, 2 pi) (its amplitude and
    frequency kept), and, with an emulated loss, draws the lost samples with loss.seed = seed.
    Nothing else: the graphs, the gains and the leader stay the scenario's."""
    if seed == 0:
        return []
    sc = load_scenario_with(source, sets)
    if "agents" not in sc.raw:
        raise ScenarioError(source, "--seeds", "a scenario that generates its agents has its own seed "
                            "(generate.seed): sweep that field instead")
    rng = np.random.default_rng(seed)
    out = []
    for k, a in enumerate(sc.agents):
        p = len(a.q0)
        q0 = [x + float(d) for x, d in zip(a.q0, rng.uniform(-SEED_BALL_Q, SEED_BALL_Q, p))]
        dq0 = [x + float(d) for x, d in zip(a.dq0, rng.uniform(-SEED_BALL_DQ, SEED_BALL_DQ, p))]
        phase = [float(x) for x in rng.uniform(0.0, 2.0 * math.pi, p)]
        disturbance = {"amplitude": list(a.disturbance.amplitude), "frequency": list(a.disturbance.frequency),
                       "phase": phase}
        out += [f"agents[{k}].q0={json.dumps(q0)}", f"agents[{k}].dq0={json.dumps(dq0)}",
                f"agents[{k}].disturbance={json.dumps(disturbance)}"]
    if sc.loss.percent > 0:   # and which samples the emulated loss drops
        out.append(f"loss.seed={seed}")
    return out


def _number(x: Any) -> Any:
    return None if isinstance(x, float) and not math.isfinite(x) else x


def run_point(source: str, sets: Sequence[str], duration: float | None) -> dict[str, Any]:
    """One reference run of the scenario ``source`` with ``sets`` applied: its row. A run whose
    state leaves the reals is a row too: ``diverged``, every claim its scenario expects failed."""
    sc = load_scenario_with(source, sets)
    if duration is not None:
        sc = sc.with_duration(duration)
    t0 = time.perf_counter()
    try:
        traj = run_reference(sc)
    except RunDiverged:
        row = {"wall_s": time.perf_counter() - t0, "machine": socket.gethostname(), "diverged": True}
        return {**row, **{f"claim{k}_pass": False for k in sc.expect_claims}}
    doc = metrics(traj, sc, "reference")
    diverged = not (np.isfinite(traj.q[-1]).all() and np.isfinite(traj.dq[-1]).all())
    return metrics_row(doc, time.perf_counter() - t0, diverged)


def metrics_row(doc: dict, wall_s: float, diverged: bool = False) -> dict[str, Any]:
    """A sweep's row of a run's metrics document (el_experiment.metrics) and wall time [s]; a
    realtime run's adds its real-time factor, whether it held its rate, and its agents' missing
    data steps. ``diverged``: the run's state left the reals."""
    row: dict[str, Any] = {"wall_s": wall_s, "machine": socket.gethostname(), "diverged": diverged}
    claims = {c["id"]: c for c in doc["claims"]}
    for k in CLAIMS:
        c = claims.get(k, {})
        row.update({f"claim{k}_measured": _number(c.get("measured")), f"claim{k}_threshold": c.get("threshold"),
                    f"claim{k}_margin": _number(c.get("margin")), f"claim{k}_pass": c.get("pass")})
    summary = doc["summary"]
    row.update({name: _number(summary.get(name)) for name in TAILS})
    reconverged = [x for x in summary.get("observer_reconvergence_s") or [] if x is not None]
    row["observer_reconvergence_s"] = _number(max(reconverged)) if reconverged else None
    row.update(_actuation(doc.get("actuation") or {}))
    if doc.get("realtime"):
        row.update(real_time_factor=doc.get("real_time_factor"), rate_held=doc.get("realtime_rate_held"),
                   missing_data_steps=sum(r.get("realtime", {}).get("missing_data_steps", 0)
                                          for r in doc["realtime"].values()))
    return row


def _actuation(agents: dict) -> dict[str, Any]:
    """The run's largest |commanded| mean torque [N m], the largest over its joint's rating, and
    the share of joint-periods saturated (None where no joint has a limit)."""
    docs = [a for a in agents.values() if a.get("peak_commanded") is not None]
    peak = max((x for a in docs for x in a["peak_commanded"]), default=None)
    rated = [a["peak_over_rating"] for a in docs if a.get("peak_over_rating") is not None]
    limited = [x for a in docs if a.get("effort_limit") is not None for x in a["saturated_share"]]
    return {"peak_torque_nm": _number(peak) if peak is not None else None,
            "peak_over_rating": _number(max(rated)) if rated else None,
            "saturated_share": float(np.mean(limited)) if limited else None}


def columns(fields: Sequence[SweptField]) -> list[str]:
    """DIR/sweep.csv's header."""
    claim_cols = [f"claim{k}_{what}" for k in CLAIMS for what in ("measured", "threshold", "margin", "pass")]
    return ["point", *(f.path for f in fields), "seed", "repetition", *claim_cols, *TAILS, *RUN_COLUMNS, "wall_s",
            "machine", "run_dir", "exit_code"]


def done_points(path: Path) -> set[str]:
    """The points DIR/sweep.csv holds already (a sweep started again runs only the others)."""
    if not path.exists():
        return set()
    with open(path, newline="") as f:
        return {row["point"] for row in csv.DictReader(f)}


def split_link(sets: Sequence[str], source: str) -> tuple[list[str], dict[str, float]]:
    """The scenario's items of ``sets`` and the run's link (``link.delay_ms=5`` -> {"delay_ms": 5.0};
    a null value leaves that key out); ScenarioError for a link key or value that is not one."""
    scenario_sets, link = [], {}
    for item in sets:
        path, _, text = item.partition("=")
        path = path.strip()
        if not path.startswith("link."):
            scenario_sets.append(item)
            continue
        key, field = path.removeprefix("link."), f"--set {path}"
        if key not in LINK_KEYS:
            raise ScenarioError(source, field, f"a link has {', '.join(f'link.{k}' for k in LINK_KEYS)}")
        value = yaml_value(text) if text.strip() else None
        if value is None:
            continue
        top = 100.0 if key == "loss_percent" else MAX_LINK_DELAY_MS
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= top:
            raise ScenarioError(source, field, f"{text.strip()!r}: a number in [0, {top:g}]")
        link[key] = float(value)
    return scenario_sets, link


def check_points(source: str, fields: Sequence[SweptField], points: Sequence[tuple], duration: float | None,
                 mode: str = "reference") -> None:
    """Load every point's scenario (no run): the first bad one raises its one-line ScenarioError."""
    for point in points:
        sets, link = split_link([f.sets(v) for f, v in zip(fields, point)], source)
        if link and mode == "reference":
            raise ScenarioError(source, f"--set link.{next(iter(link))}", "a reference run has no network: the "
                                "link fields are those of lockstep and realtime runs (--mode)")
        sc = load_scenario_with(source, sets)
        if duration is not None:
            sc.with_duration(duration)


def task_scenario(source: str) -> str:
    """The scenario as a task names it: relative to the project's root where it lies inside it,
    so that a worker on another machine finds it in its own checkout (el_bringup sets EL_ROOT)."""
    root = os.environ.get("EL_ROOT")
    path = Path(source).resolve()
    if root and path.is_relative_to(Path(root).resolve()):
        return str(path.relative_to(Path(root).resolve()))
    return str(path)


def task_path(scenario: str) -> str:
    """The file a task's scenario (:func:`task_scenario`) is on this worker."""
    path = Path(scenario)
    return str(path if path.is_absolute() else Path(os.environ.get("EL_ROOT", ".")) / path)


def run_task(scenario: str, sets: Sequence[str], duration: float | None, seed: int = 0) -> dict[str, Any]:
    """A sweep's task on a worker: :func:`run_point` of a scenario named by :func:`task_scenario`,
    with what ``seed`` changes (:func:`seed_sets`)."""
    path = task_path(scenario)
    scenario_sets, link = split_link(sets, path)
    if link:
        raise ScenarioError(path, "--set link", "a reference run has no network (the link fields need --mode)")
    return run_point(path, [*scenario_sets, *seed_sets(path, scenario_sets, seed)], duration)


@contextlib.contextmanager
def dask_client(scheduler: str | None, jobs: int) -> Iterator[Any]:
    """A client of the Dask scheduler at ``scheduler`` (tcp://HOST:PORT), or of a local cluster
    of ``jobs`` single-threaded worker processes on loopback."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"the Dask scheduler at {scheduler} cannot be reached within 20 s: {exc}") from None
        with client:
            yield client
        return
    # Its HTTP server on a free loopback port: several local clusters at once never collide.
    with LocalCluster(n_workers=max(1, jobs), threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:
        yield client


def _open_table(source: str, path: Path, header: list[str]) -> set[str]:
    """The points DIR/sweep.csv holds, after checking it is this sweep's table."""
    if path.exists():
        with open(path, newline="") as f:
            found = next(csv.reader(f), [])
        if found != header:
            raise ScenarioError(source, "--out", f"{path} holds another sweep's table (columns {found[:4]}...); "
                                "give another --out")
    return done_points(path)


@dataclass(frozen=True)
class SweepTable:
    """One table of a sweep: its folder (DIR/sweep.csv there), fields, points, seeds 0 ..
    ``seeds`` - 1 and ``repeats`` runs of each. A preset (el_experiment.presets) runs several at once."""

    out: Path
    fields: tuple[SweptField, ...]
    points: tuple[tuple, ...]
    seeds: int = 1
    repeats: int = 1


def sweep(source: str, fields: Sequence[SweptField], points: Sequence[tuple], out: Path, duration: float | None,
          jobs: int, scheduler: str | None = None, seeds: int = 1, repeats: int = 1,
          task: Callable[..., dict] = run_task, client: Any | None = None) -> Iterator[dict]:
    """Run each point with seeds 0 .. ``seeds`` - 1 (:func:`seed_sets`), ``repeats`` times each,
    those DIR/sweep.csv lacks, as Dask tasks (a local cluster of ``jobs`` processes, or the
    cluster at ``scheduler``), appending each row as its run ends (and yielding it). ``task``
    (scenario, sets, duration, seed) gives a row: a reference run by default, or a distributed
    run (el_bringup.studies.sweep_runs). A task whose worker is lost is run again on another; a
    row is written once, when it arrives. ``client``: a Dask client already connected (kept open),
    in place of ``scheduler`` and ``jobs``."""
    table = SweepTable(out, tuple(fields), tuple(points), seeds, repeats)
    connected = contextlib.nullcontext(client) if client is not None else dask_client(scheduler, jobs)
    for _, row in sweep_tables(source, [table], duration, task, connected):
        yield row


def _todo(source: str, table: SweepTable) -> list[tuple[tuple, int, int]]:
    table.out.mkdir(parents=True, exist_ok=True)
    done = _open_table(source, table.out / RESULTS, columns(table.fields))
    return [(p, s, r) for p in table.points for s in range(table.seeds) for r in range(table.repeats)
            if point_key(table.fields, p, s, r) not in done]


def sweep_tables(source: str, tables: Sequence[SweepTable], duration: float | None, task: Callable[..., dict],
                 connected: contextlib.AbstractContextManager) -> Iterator[tuple[SweepTable, dict]]:
    """:func:`sweep` of several tables at once on one cluster (``connected`` gives its client),
    yielding (table, row) as runs end; nothing is submitted when every table is complete."""
    from distributed import as_completed

    todo = [(table, item) for table in tables for item in _todo(source, table)]
    if not todo:
        return
    scenario, tag = task_scenario(source), uuid.uuid4().hex[:12]
    with connected as client, contextlib.ExitStack() as files:
        writers = {}
        for table in tables:
            f = files.enter_context(open(table.out / RESULTS, "a", newline=""))
            writers[table.out] = (f, csv.DictWriter(f, columns(table.fields)))
            if f.tell() == 0:
                writers[table.out][1].writeheader()
        futures = {client.submit(task, scenario, [fl.sets(v) for fl, v in zip(table.fields, p)], duration, seed,
                                 key=f"el-sweep-{tag}-{n}", pure=False): (table, p, seed, rep)
                   for n, (table, (p, seed, rep)) in enumerate(todo)}
        for fut in as_completed(futures):
            table, point, seed, rep = futures[fut]
            row = _row_of(fut, table, point, seed, rep)
            f, writer = writers[table.out]
            writer.writerow(row)
            f.flush()
            yield table, row


def _row_of(fut: Any, table: SweepTable, point: tuple, seed: int, rep: int) -> dict:
    key = point_key(table.fields, point, seed, rep)
    try:
        result = fut.result()
    except Exception as exc:   # the run's own failure, whatever it was: named, and the sweep stops
        said = str(exc).strip().splitlines()
        raise SweepError(f"the run of {key} failed: {type(exc).__name__}: {said[-1] if said else ''} "
                         f"({table.out / RESULTS} keeps the rows before it)") from None
    return {"point": key, **{fl.path: json.dumps(v) for fl, v in zip(table.fields, point)}, "seed": seed,
            "repetition": rep, **result}


# Student's t, two-sided 95 %, by degrees of freedom (1.96 beyond the table).
_T95 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
        2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045,
        2.042)
SUMMARISED = ("err_q_tail_max", "err_q_tail_rms", *(f"claim{k}_measured" for k in CLAIMS))
SUMMARY = "sweep_summary.csv"


def mean_interval(values: Sequence[float]) -> tuple[float, float]:
    """The mean of the finite ``values`` and the half-width of its 95 % interval (Student's t;
    NaN with fewer than two values)."""
    x = np.array([v for v in values if math.isfinite(v)], dtype=float)
    if len(x) == 0:
        return math.nan, math.nan
    if len(x) == 1:
        return float(x[0]), math.nan
    t = _T95[len(x) - 2] if len(x) - 1 <= len(_T95) else 1.96
    return float(x.mean()), float(t * x.std(ddof=1) / math.sqrt(len(x)))


def _float(text: str) -> float:
    return float(text) if text not in ("", None) else math.nan


def summarise(out: Path, fields: Sequence[SweptField]) -> Path:
    """DIR/sweep_summary.csv: per point, over its seeds and repetitions, the number of runs, the mean and the 95 %
    interval's half-width of the tail errors and of each claim's measured value, and the share
    of runs in which each claim held."""
    with open(out / RESULTS, newline="") as f:
        rows = list(csv.DictReader(f))
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row[fl.path] for fl in fields), []).append(row)
    header = [*(fl.path for fl in fields), "runs", *(f"{n}_{w}" for n in SUMMARISED for w in ("mean", "ci95")),
              *(f"claim{k}_held_share" for k in CLAIMS)]
    target = out / SUMMARY
    with open(target, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for values, members in groups.items():
            stats = [x for n in SUMMARISED for x in mean_interval([_float(r[n]) for r in members])]
            shares = []
            for k in CLAIMS:
                verdicts = [r[f"claim{k}_pass"] for r in members if r[f"claim{k}_pass"] != ""]
                shares.append(sum(v == "True" for v in verdicts) / len(verdicts) if verdicts else "")
            writer.writerow([*values, len(members), *stats, *shares])
    return target


def write_parquet(out: Path) -> Path:
    """DIR/sweep.parquet from DIR/sweep.csv (every row, the types pyarrow reads in them)."""
    import pyarrow.csv
    import pyarrow.parquet

    target = out / "sweep.parquet"
    pyarrow.parquet.write_table(pyarrow.csv.read_csv(out / RESULTS), target)
    return target
