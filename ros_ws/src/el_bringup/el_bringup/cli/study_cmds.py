"""The studies: study floor | gains | exact | delay, and netsweep.
"""
from __future__ import annotations

import argparse
import functools
import math
import sys
import time
from pathlib import Path

from el_bringup.cli.args import duration_type, load, numbers_type
from el_bringup.deployment.hosts import unavailable_reason
from el_bringup.project import Project
from el_bringup.studies import theory
from el_bringup.studies.netsweep import netsweep
from el_experiment.delay_study import DelayStudyError
from el_experiment.gain_study import GAINS as GAIN_STUDY_GAINS
from el_experiment.gain_study import with_gain
from el_experiment.scenario import Scenario


def _gain_names(text: str) -> tuple[str, ...]:
    names = tuple(n for n in text.split(",") if n)
    unknown = [n for n in names if n not in GAIN_STUDY_GAINS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"{text!r}: expected gains among {','.join(GAIN_STUDY_GAINS)}")
    return names


def _study_dir(project: Project, args, kind: str, sc: Scenario) -> Path:
    """The study's folder, made: ``--out``, else runs/study-KIND-SCENARIO-TIME."""
    out = Path(args.out or project.runs / f"study-{kind}-{sc.name.replace(' ', '_')}-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    return out


def cmd_study(project: Project, args) -> int:
    """scripts/el study floor | gains | exact | delay (el_bringup.studies.theory)."""
    sc = load(project, args.scenario, args.duration)
    if args.what == "exact":
        try:
            for gain, value in args.with_gains:
                sc = with_gain(sc, gain, value)
        except ValueError as exc:
            print(f"error: --with: {exc}", file=sys.stderr)
            return 2
    out = _study_dir(project, args, args.what, sc)
    say = functools.partial(print, flush=True)
    try:
        if args.what == "gains":
            theory.gains(sc, args.gains, out, say)
        else:
            {"floor": theory.floor, "exact": theory.exact, "delay": theory.delay}[args.what](sc, out, say)
    except DelayStudyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def _gain_setting(text: str) -> tuple[str, float]:
    name, _, value = text.partition("=")
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected GAIN=VALUE, a number") from None
    if name not in GAIN_STUDY_GAINS or not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"{text!r}: expected GAIN=VALUE with GAIN among {','.join(GAIN_STUDY_GAINS)}")
    return name, number


def cmd_netsweep(project: Project, args) -> int:
    sc = load(project, args.scenario, args.duration)
    if any(x > 100 for x in args.loss):
        print(f"error: --loss: a loss is at most 100 %, got {max(args.loss):g}", file=sys.stderr)
        return 2
    why = unavailable_reason()
    if why:
        print(f"error: netsweep: {why}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else project.runs / f"netsweep-{sc.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    rows = netsweep(sc, args.delay_ms, args.loss, out,
                    compensations={"off": (False,), "on": (True,), "both": (False, True)}[args.compensation])
    print(f"-> {out}/netsweep.csv, netsweep.json, netsweep.png")
    return 1 if any(r["error"] for r in rows) else 0




def _add_study(sub) -> None:
    s = sub.add_parser("study", help="studies: floor (where the tracking floor comes from), gains (each gain "
                       "across its certified boundary), exact (the tracking floor against the physics step), "
                       "delay (the largest delay claims 1 and 2 take, with and without compensation)")
    s.add_argument("what", choices=("floor", "gains", "exact", "delay"))
    s.add_argument("scenario", nargs="?", default="paper")
    s.add_argument("--duration", type=duration_type, help="cut each run to S seconds (default: the scenario's)")
    s.add_argument("--gains", type=_gain_names, default=GAIN_STUDY_GAINS,
                   help=f"gains: comma-separated among {','.join(GAIN_STUDY_GAINS)} (default: all)")
    s.add_argument("--with", dest="with_gains", action="append", default=[], type=_gain_setting,
                   metavar="GAIN=VALUE", help="study exact: run the scenario with this gain changed (repeatable)")
    s.add_argument("--out", help="directory for the study's CSV, JSON and PNG")
    s.set_defaults(func=cmd_study)


def _add_netsweep(sub) -> None:
    s = sub.add_parser("netsweep", help="realtime runs over a grid of link delay and loss, every agent on its own "
                       "host, against the single-host run (table and figures)")
    s.add_argument("scenario", nargs="?", default="paper_200hz")
    s.add_argument("--delay-ms", type=numbers_type, default=[0.0, 2.0, 5.0, 10.0, 20.0], help="delays per link [ms], "
                   "comma-separated (default 0,2,5,10,20)")
    s.add_argument("--loss", type=numbers_type, default=[0.0, 1.0, 5.0, 10.0, 20.0], help="losses per link [%%], "
                   "comma-separated (default 0,1,5,10,20)")
    s.add_argument("--duration", type=duration_type, help="cut each run to S seconds (default: the scenario's)")
    s.add_argument("--compensation", choices=("off", "on", "both"), default="off",
                   help="the delay compensation (el_core.delay) of every agent: off, on, or each cell both ways")
    s.add_argument("--out", help="directory for the runs and netsweep.csv/.json/.png")
    s.set_defaults(func=cmd_netsweep)


def add_commands(sub) -> None:
    """This family's commands, on the command line's subparsers."""
    _add_study(sub)
    _add_netsweep(sub)
