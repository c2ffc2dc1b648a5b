"""scripts/el demo: the three paper scenarios through the launcher (or the reference run), then
the analysis of each recording."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from el_analysis.recording import AnalysisError
from el_analysis.report import analyse
from el_bringup.console import print_claims, print_run
from el_bringup.launcher import LaunchError, RunOptions, claims_exit_code, run
from el_bringup.project import PAPER_SCENARIOS, locate
from el_experiment.reference import reference_run
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario


def _note(text: str) -> None:
    print(f"  ({text})", file=sys.stderr)


def demo(mode: str = "lockstep", duration_s: float | None = None, out: Path | None = None) -> int:
    """Run paper, paper_mu4 and paper_eps in ``mode`` (``reference``, ``lockstep``, ``realtime``)
    into ``out`` (default: a new runs/demo-<time>/), analyse the recordings; returns an exit code."""
    project = locate()
    # A fresh directory per demo: an earlier recording is never overwritten.
    out = Path(out) if out is not None else project.runs / f"demo-{time.strftime('%Y%m%d-%H%M%S')}"
    rc = 0
    for name in PAPER_SCENARIOS:
        sc = load_scenario(project.scenarios / f"{name}.yaml")
        if duration_s is not None:
            sc = sc.with_duration(duration_s)
        if mode == "reference":
            doc = reference_run(sc, out / name, note=_note)
            print(f"{sc.name}: reference run of {sc.duration_s:g} s in {doc['wall_time_s']:.1f} s -> "
                  f"{out / name}/metrics.json")
            print_claims(doc)
            rc = rc or claims_exit_code(doc)
        else:
            try:
                result = run(sc, out / name, RunOptions(mode=mode))
            except LaunchError as exc:
                print(f"error: {exc}", file=sys.stderr)
                rc = rc or 1
                continue
            print_run(sc, result)
            rc = rc or result.exit_code
    if mode != "reference":
        for name in PAPER_SCENARIOS:
            try:
                doc = analyse(out / name)
            except AnalysisError as exc:
                print(f"error: {exc}")
                rc = rc or 1
                continue
            print(f"{name}: analysed from its bag -> {RunDir(out / name).analysis / 'report.html'}")
            print_claims(doc)
            rc = rc or claims_exit_code(doc)
    print(f"demo: runs are in {out}/; each run's report is RUN/report/report.html")
    return rc
