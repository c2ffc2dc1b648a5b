"""scripts/el demo: the three paper scenarios through the launcher (or the reference run)."""
from __future__ import annotations

import argparse
from pathlib import Path


def main(args) -> int:
    from el_bringup.cli import ROOT, PAPER_SCENARIOS, cmd_reference
    from el_bringup import launcher
    out = Path(args.out or ROOT / "runs" / "demo")
    rc = 0
    for name in PAPER_SCENARIOS:
        scenario = str(ROOT / "scenarios" / f"{name}.yaml")
        if args.mode == "reference":
            rc |= cmd_reference(argparse.Namespace(scenario=scenario, out=str(out / name), duration=args.duration))
        else:
            rc |= launcher.main(argparse.Namespace(
                scenario=scenario, out=str(out / name), mode=args.mode, duration=args.duration, domain_id=None,
                nodes=None, network=False, no_record=False, stall_timeout=60.0))
    print(f"demo: runs are in {out}/")
    return rc
