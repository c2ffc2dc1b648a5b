"""The sweep: a scenario run at every point of a grid of field values (el_experiment.sweep).
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

from el_analysis.compare_figures import compare_figure
from el_analysis.sweep_figures import sweep_figures
from el_bringup.cli.args import duration_type, scheduler_type
from el_bringup.cli.study_cmds import study
from el_bringup.progress import Progress
from el_bringup.project import Project
from el_bringup.studies.presets import shown
from el_bringup.studies.sweep_runs import SWEEP_MODES, sweep_task
from el_experiment import compare
from el_experiment.overrides import load_scenario_with
from el_experiment.presets import PRESETS, read_rows
from el_experiment.search import OBJECTIVES, parse_search_field, search
from el_experiment.sweep import (
    RESULTS,
    SweepError,
    SweepTable,
    SweptField,
    check_points,
    grid,
    parse_field,
    summarise,
    sweep,
    write_parquet,
)


def _search(source: str, args, out: Path, jobs: int) -> int:
    """``--search N``: optuna's TPE over the --set ranges (el_experiment.search)."""
    fields = [parse_search_field(item, source) for item in args.set]
    name = Path(source).stem
    bar = Progress(f"{name}: search of {args.search} trials ({args.objective})", args.search, "trials")
    best = None
    expect = load_scenario_with(source).expect_claims
    for row in search(source, fields, args.search, out, args.duration, jobs, args.scheduler, args.objective, expect):
        bar.advance()
        better = best is None or row["objective"] < best["objective"]
        if row["feasible"] and math.isfinite(row["objective"]) and better:
            best = row
    bar.close(complete=True)
    sweep_figures(out, [f.path for f in fields], search=True)
    write_parquet(out)
    found = ("none feasible" if best is None else
             f"best feasible trial {best['trial']}: {args.objective} {best['objective']:.4g} at "
             + ", ".join(f"{f.path} = {best[f.path]}" for f in fields))
    print(f"{name}: {args.search} trials -> {out / RESULTS}; {found}")
    return 0


def cmd_sweep(project: Project, args) -> int:
    try:
        return _sweep(project, args)
    except SweepError as exc:
        print(f"error: el sweep: {exc}", file=sys.stderr)
        return 1


def _preset(project: Project, args) -> int:
    """``--preset NAME``: the study NAME (its own grid and mode), the --set items fixed in every run."""
    extra = [opt for opt, on in (("--search", args.search), ("--zip", args.zip), ("--seeds", args.seeds > 1),
                                 ("--repeat", args.repeat > 1), ("--mode", args.mode != "reference")) if on]
    if extra:
        print(f"error: el sweep: --preset {args.preset} runs the study's own grid and mode; {', '.join(extra)} "
              "does not apply", file=sys.stderr)
        return 2
    return study(project, args.preset, args)


def _sweep(project: Project, args) -> int:
    if args.preset:
        return _preset(project, args)
    source = str(project.scenario_path(args.scenario))
    if not args.set:
        print("error: el sweep: give at least one --set PATH=V1,V2,...", file=sys.stderr)
        return 2
    if args.search:
        out = Path(args.out or project.runs / f"search-{Path(source).stem}-{time.strftime('%Y%m%d-%H%M%S')}")
        return _search(source, args, out, args.jobs or os.cpu_count() or 1)
    fields = [parse_field(item, source) for item in args.set]
    points = grid(fields, args.zip, source)
    check_points(source, fields, points, args.duration)
    name = Path(source).stem
    out = Path(args.out or project.runs / f"sweep-{name}-{time.strftime('%Y%m%d-%H%M%S')}")
    jobs = args.jobs or os.cpu_count() or 1
    where = f"the Dask cluster at {args.scheduler}" if args.scheduler else f"{jobs} local processes"
    if args.repeat > 1 and args.mode != "realtime":
        print(f"error: el sweep: --repeat {args.repeat}: a {args.mode} run is deterministic, its repetitions the "
              "same row; repeat realtime runs, or vary --seeds", file=sys.stderr)
        return 2
    runs = len(points) * args.seeds * args.repeat
    bar = Progress(f"{name}: sweep of {runs} {args.mode} runs on {where}", runs, "runs")
    ran = 0
    for _ in sweep(source, fields, points, out, args.duration, jobs, args.scheduler, args.seeds, args.repeat,
                   sweep_task(args.mode, out / "runs" if args.keep_runs else None)):
        ran += 1
        bar.advance()
    bar.close(complete=True)
    summarise(out, fields)
    figures = sweep_figures(out, [f.path for f in fields])
    parquet = write_parquet(out)
    print(f"{name}: {ran} runs ({runs - ran} already in {out / RESULTS}) -> {out / RESULTS}, {parquet.name}, "
          "sweep_summary.csv"
          + (f", {len(figures)} figure files" if figures else ""))
    return 0


def _add_sweep(sub) -> None:
    s = sub.add_parser("sweep", help="a scenario's reference run at every point of a grid of field values: one row "
                       "per run (values, claims with margins, tail errors, wall time, machine) in DIR/sweep.csv and "
                       ".parquet, a figure per swept field")
    s.add_argument("scenario", help="a scenario's name (scenarios/NAME.yaml) or a path")
    s.add_argument("--set", action="append", default=[], metavar="PATH=V1,V2,...",
                   help="a field and its values (YAML, split at commas outside brackets; repeatable: the grid is "
                   "the fields' product)")
    s.add_argument("--search", type=int, metavar="N", help="N trials of optuna's TPE search over the --set ranges "
                   "(PATH=LOW..HIGH[:log] or PATH=V1,V2,...) instead of a grid; the expected claims' margins are "
                   "the constraints")
    s.add_argument("--preset", choices=PRESETS, help="one of the studies (docs/studies.md, \"Presets\"): its own "
                   "grid, mode, table and figure; the --set items are then fixed in each of its runs")
    s.add_argument("--objective", choices=sorted(OBJECTIVES), default="tail_error",
                   help="what a search minimises (default tail_error: the tail max of the stacked tracking error)")
    s.add_argument("--mode", choices=SWEEP_MODES, default="reference", help="each point as a reference run "
                   "(default), or a lockstep or realtime ROS 2 run on its worker's machine in a domain of its own")
    s.add_argument("--repeat", type=int, default=1, metavar="K", help="realtime: run each point and seed K times "
                   "(the summary's mean and 95 %% interval cover them)")
    s.add_argument("--keep-runs", action="store_true", help="lockstep and realtime: keep each run's folder (bag, "
                   "records, metrics) in DIR/runs on its worker's machine, named in the row's run_dir")
    s.add_argument("--zip", action="store_true", help="the fields' values side by side instead of their product")
    s.add_argument("--seeds", type=int, default=1, help="runs per point with seeds 0..N-1: a seed above 0 moves "
                   "each agent's q0 and dq0 within 0.05 rad and 0.05 rad/s and draws its disturbance phases "
                   "(docs/studies.md); the summary gives mean and 95 %% interval")
    s.add_argument("--duration", type=duration_type, help="cut each run to S seconds (default: the scenario's)")
    s.add_argument("--jobs", type=int, help="worker processes of the local cluster (default: the machine's cores)")
    s.add_argument("--scheduler", type=scheduler_type, metavar="tcp://HOST:PORT",
                   help="send the runs to this running Dask scheduler (scripts/el scheduler; each machine joins with "
                   "scripts/el worker) instead of a local cluster")
    s.add_argument("--out", help="the sweep's folder (default runs/sweep-NAME-DATE-TIME); a sweep started again "
                   "over its folder runs only the points it lacks")
    s.set_defaults(func=cmd_sweep)


def cmd_compare(project: Project, args) -> int:
    try:
        return _compare(project, args)
    except SweepError as exc:
        print(f"error: el compare: {exc}", file=sys.stderr)
        return 1


def _compare(project: Project, args) -> int:
    """The scenario once per controller and condition (el_experiment.compare), as a sweep."""
    source = str(project.scenario_path(args.scenario))
    sc = load_scenario_with(source)
    laws = compare.parse_controllers(args.controllers, source)
    blocks = compare.controller_blocks(sc, laws, compare.parse_law_settings(args.law, source))
    conditions = [parse_field(item, source) for item in args.set]
    fields = [SweptField("controller", blocks), *conditions]
    points = [(block, *rest) for block in blocks for rest in grid(conditions, args.zip, source)]
    check_points(source, fields, points, args.duration, args.mode)
    out = Path(args.out or project.runs / f"compare-{Path(source).stem}-{time.strftime('%Y%m%d-%H%M%S')}")
    jobs = args.jobs or (1 if args.mode == "realtime" else os.cpu_count() or 1)
    runs = len(points) * args.seeds * args.repeat
    bar = Progress(f"{sc.name}: {len(laws)} controllers, {runs} {args.mode} runs", runs, "runs")
    for _ in sweep(source, fields, points, out, args.duration, jobs, args.scheduler, args.seeds, args.repeat,
                   sweep_task(args.mode, out / "runs" if args.keep_runs else None)):
        bar.advance()
    bar.close(complete=True)
    rows = compare.compare_rows(read_rows(SweepTable(out, tuple(fields), tuple(points))), fields)
    table = compare.write_table(rows, out)
    figures = compare_figure(rows, out / "compare.png", sc.name, sc.expect_claims)
    for r in rows:
        print(f"  {r['controller']:<40} {r['condition']}: tail {shown(r['err_q_tail_max'], 3)} rad, outage ball "
              f"{shown(r['err_q_outage_max'], 3)} rad, peak/rating {shown(r['peak_over_rating'], 3)}")
    print(f"{sc.name}: -> {table}, {', '.join(p.name for p in figures)}, {out / RESULTS}")
    return 0


def _add_compare(sub) -> None:
    s = sub.add_parser("compare", help="a scenario once per controller under every condition (the other --set "
                       "fields, seeds): DIR/compare.csv (tail error, outage ball, peak torque against the ratings, "
                       "saturation, claims with margins) and compare.png")
    s.add_argument("scenario", help="a scenario's name (scenarios/NAME.yaml) or a path")
    s.add_argument("--controllers", required=True, metavar="A,B,C", help="the laws, comma-separated, each a name "
                   "or {type: NAME, PARAM: VALUE}: sign and continuous take the scenario's gains, any other "
                   "registered law its defaults")
    s.add_argument("--law", action="append", default=[], metavar="NAME.PARAM=VALUE",
                   help="a parameter of one of the laws (repeatable)")
    s.add_argument("--set", action="append", default=[], metavar="PATH=V1,V2,...",
                   help="a condition: a field and its values (repeatable; every controller meets their product)")
    s.add_argument("--zip", action="store_true", help="the conditions' values side by side instead of their product")
    s.add_argument("--seeds", type=int, default=1, help="runs per condition with seeds 0..N-1 (docs/studies.md)")
    s.add_argument("--mode", choices=SWEEP_MODES, default="reference", help="reference runs (default), or "
                   "lockstep or realtime ROS 2 runs")
    s.add_argument("--repeat", type=int, default=1, metavar="K", help="realtime: each run K times")
    s.add_argument("--duration", type=duration_type, help="cut each run to S seconds (default: the scenario's)")
    s.add_argument("--jobs", type=int, help="worker processes of the local Dask cluster (default: the cores; "
                   "realtime 1)")
    s.add_argument("--scheduler", type=scheduler_type, metavar="tcp://HOST:PORT",
                   help="send the runs to this running Dask scheduler instead of a local cluster")
    s.add_argument("--keep-runs", action="store_true", help="lockstep and realtime: keep each run's folder")
    s.add_argument("--out", help="the comparison's folder (default runs/compare-NAME-DATE-TIME); started again "
                   "over it, it runs only what is missing")
    s.set_defaults(func=cmd_compare)


def cmd_worker(project: Project, args) -> int:
    """A Dask worker of this machine in the project's environment (PYTHONPATH and EL_ROOT as
    scripts/el sets them), until it is stopped."""
    command = [sys.executable, "-m", "distributed.cli.dask_worker", args.scheduler, "--nthreads", "1",
               "--nworkers", str(args.nworkers or os.cpu_count() or 1), "--no-dashboard"]
    root = {"EL_ROOT": str(project.source_tree)} if project.source_tree else {}
    return subprocess.call(command, env={**os.environ, **root})


def _add_worker(sub) -> None:
    s = sub.add_parser("worker", help="join a Dask cluster as a worker of sweeps (this machine, the project's "
                       "environment)")
    s.add_argument("scheduler", type=scheduler_type, metavar="tcp://HOST:PORT",
                   help="the scheduler's address (scripts/el scheduler)")
    s.add_argument("--nworkers", type=int, help="worker processes, one thread each (default: the machine's cores)")
    s.set_defaults(func=cmd_worker)


def cmd_scheduler(project: Project, args) -> int:
    """Dask's scheduler in the project's environment: it unpickles every task's function, so it
    must import the project's packages as the workers do."""
    command = [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", args.host, "--port",
               str(args.port), "--no-dashboard"]
    root = {"EL_ROOT": str(project.source_tree)} if project.source_tree else {}
    return subprocess.call(command, env={**os.environ, **root})


def _add_scheduler(sub) -> None:
    s = sub.add_parser("scheduler", help="run the Dask scheduler of a cluster of sweeps (this machine, the "
                       "project's environment) until it is stopped; machines join it with scripts/el worker")
    s.add_argument("--host", default="127.0.0.1", help="the address to listen on (default 127.0.0.1: this machine "
                   "only; give the address the workers reach)")
    s.add_argument("--port", type=int, default=8786, help="the port to listen on (default 8786)")
    s.set_defaults(func=cmd_scheduler)


def add_commands(sub) -> None:
    """This family's commands, on the command line's subparsers."""
    _add_sweep(sub)
    _add_compare(sub)
    _add_worker(sub)
    _add_scheduler(sub)
