"""The commands on a run's recording: analyze, recover.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from el_analysis.export import FORMATS, export_run
from el_analysis.recording import AnalysisError
from el_analysis.report import (
    ANALYSIS_STAGES,
    analyse,
    compare,
)
from el_bag.bag import BagError, recover
from el_bringup.console import print_claims
from el_bringup.launcher import claims_exit_code
from el_bringup.progress import Progress
from el_bringup.project import Project
from el_experiment.run_dir import RunDir


def cmd_analyze(project: Project, args) -> int:
    t0 = time.perf_counter()
    bar = Progress(f"{args.run_dir}: analysis", len(ANALYSIS_STAGES), "stages")
    try:
        doc = analyse(Path(args.run_dir), args.scenario, figures=not args.no_figures,
                      progress=lambda stage: bar.advance())
        bar.close(complete=True)
        print(f"{args.run_dir}: {doc['scenario']} ({doc['mode']}) analysed in {time.perf_counter() - t0:.1f} s "
              f"-> {RunDir(args.run_dir).analysis / 'report.html'}")
        print_claims(doc)
        for p in doc["problems"]:
            print(f"   problem: {p}")
        rc = claims_exit_code(doc)
        if args.other:
            cmp = compare(Path(args.run_dir), Path(args.other))
            worst = max(max(v.values()) for v in cmp["max_abs_difference"].values())
            print(f"compared with {args.other}: largest difference of any agent's series {worst:.3g} -> "
                  f"{RunDir(args.run_dir).analysis / ('compare-' + Path(args.other).name + '.md')}")
    except AnalysisError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return rc


def cmd_recover(project: Project, args) -> int:
    run_dir = Path(args.run_dir)
    bag = RunDir(run_dir).bag
    src = next(iter(sorted(bag.glob("*_0.mcap"))), None) if bag.is_dir() else None
    if src is None:
        print(f"error: no bag file {bag}/*_0.mcap", file=sys.stderr)
        return 2
    dst = run_dir / "bag_recovered"
    if dst.exists():
        print(f"error: {dst} exists already", file=sys.stderr)
        return 2
    try:
        res = recover(src, dst)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"recovered {res['messages']} messages from {src} into {dst}"
          + (f"; the file ends with damage: {res['problem']}" if res["problem"] else ""))
    for topic, n in sorted(res["per_topic"].items()):
        print(f"  {topic}: {n}")
    return 0


def cmd_export(project: Project, args) -> int:
    out = Path(args.out) if args.out else RunDir(args.run_dir).root / "export"
    try:
        written = export_run(Path(args.run_dir), out, args.format)
    except AnalysisError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = ", ".join(f"{p.name} ({_rows(p)} rows)" if args.format == "csv" else p.name for p in written)
    print(f"{args.run_dir}: exported {rows} -> {out}")
    return 0


def _rows(path: Path) -> int:
    with open(path) as f:
        return sum(1 for _ in f) - 1


def _add_analyze(sub) -> None:
    s = sub.add_parser("analyze", help="metrics, figures and a report from a run's bag (RUN_DIR/report/)")
    s.add_argument("run_dir")
    s.add_argument("other", nargs="?", help="a second run to compare with")
    s.add_argument("--scenario", help="refuse a bag recorded from another scenario (by name)")
    s.add_argument("--no-figures", action="store_true", help="metrics.json and the claims only: no figures, "
                   "animation or report (a quick check, in CI for instance)")
    s.set_defaults(func=cmd_analyze)


def _add_export(sub) -> None:
    s = sub.add_parser("export", help="a run's time series (states, estimates, efforts, errors, topology) as tidy "
                       "tables: joints, errors and topology files (docs/studies.md)")
    s.add_argument("run_dir", help="a recorded run's directory, or a reference run's")
    s.add_argument("--format", choices=FORMATS, default="csv", help="csv (default) or parquet")
    s.add_argument("--out", help="directory for the tables (default RUN_DIR/export)")
    s.set_defaults(func=cmd_export)


def _add_recover(sub) -> None:
    s = sub.add_parser("recover", help="rebuild a complete bag from a killed recorder's file")
    s.add_argument("run_dir")
    s.set_defaults(func=cmd_recover)


def add_commands(sub) -> None:
    """This family's commands, on the command line's subparsers."""
    _add_analyze(sub)
    _add_export(sub)
    _add_recover(sub)
