"""scripts/el demo: the three paper scenarios through the launcher (or the reference run)."""
from __future__ import annotations

import argparse
from pathlib import Path


def main(args) -> int:
    from el_bringup.cli import ROOT, PAPER_SCENARIOS, cmd_reference
    from el_bringup import launcher
    import time
    # A fresh directory per demo: an earlier recording is never overwritten.
    out = Path(args.out or ROOT / "runs" / f"demo-{time.strftime('%Y%m%d-%H%M%S')}")
    rc = 0
    for name in PAPER_SCENARIOS:
        scenario = str(ROOT / "scenarios" / f"{name}.yaml")
        if args.mode == "reference":
            rc |= cmd_reference(argparse.Namespace(scenario=scenario, out=str(out / name), duration=args.duration))
        else:
            rc |= launcher.main(argparse.Namespace(
                scenario=scenario, out=str(out / name), mode=args.mode, duration=args.duration, domain_id=None,
                nodes=None, network=False, no_record=False, stall_timeout=60.0))
    if args.mode != "reference":
        from el_analysis.recording import AnalysisError
        from el_analysis.report import analyse
        from el_bringup.cli import print_claims
        for name in PAPER_SCENARIOS:
            try:
                doc = analyse(out / name)
            except AnalysisError as exc:
                print(f"error: {exc}")
                rc |= 1
                continue
            print(f"{name}: analysed from its bag -> {out / name / 'report' / 'report.html'}")
            print_claims(doc, {"paper": (1, 2, 3), "paper_mu4": (4,), "paper_eps": (5,)}[name])
    print(f"demo: runs are in {out}/; each run's report is RUN/report/report.html")
    return rc
