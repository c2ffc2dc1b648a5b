"""The studies: study floor | gains | exact | delay, and netsweep, each a preset of the sweep
(el_experiment.presets, run by el_bringup.studies.presets); ``sweep --preset NAME`` is the same.
"""
from __future__ import annotations

import argparse
import functools
import math
import os
import sys
import time
from pathlib import Path

from el_bringup.cli.args import duration_type, load, numbers_type, scheduler_type
from el_bringup.deployment.hosts import unavailable_reason
from el_bringup.project import Project
from el_bringup.studies.presets import run_preset
from el_experiment import presets
from el_experiment.gain_study import GAINS as GAIN_STUDY_GAINS
from el_experiment.scenario import ScenarioError
from el_experiment.sweep import SweepError, SweptField, parse_field


def _gain_names(text: str) -> tuple[str, ...]:
    names = tuple(n for n in text.split(",") if n)
    unknown = [n for n in names if n not in GAIN_STUDY_GAINS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f"{text!r}: expected gains among {','.join(GAIN_STUDY_GAINS)}")
    return names


def _gain_setting(text: str) -> str:
    """``--with GAIN=VALUE`` as the ``--set`` item it is."""
    name, _, value = text.partition("=")
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected GAIN=VALUE, a number") from None
    if name not in GAIN_STUDY_GAINS or not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"{text!r}: expected GAIN=VALUE with GAIN among {','.join(GAIN_STUDY_GAINS)}")
    return f"{presets.GAIN_PATHS[name]}={number!r}"


def fixed_fields(items: list[str], source: str) -> list[SweptField]:
    """A study's ``--set PATH=VALUE`` items: one value each, the same in every run."""
    fields = [parse_field(item, source) for item in items]
    for f in fields:
        if len(f.values) != 1:
            raise ScenarioError(source, f"--set {f.path}", f"a study's --set takes one value, got {len(f.values)} "
                                "(sweep them with scripts/el sweep)")
    return fields


def build_preset(what: str, project: Project, args, out: Path) -> tuple[presets.Preset, str]:
    """The preset ``what`` of the command line's scenario and options, and the scenario's path."""
    source = str(project.scenario_path(args.scenario))
    fixed = fixed_fields([*args.set, *getattr(args, "with_gains", [])], source)
    sc = load(project, args.scenario, args.duration, [f.sets(f.values[0]) for f in fixed])
    if what == "gains":
        return presets.gains_preset(sc, out, fixed, getattr(args, "gains", GAIN_STUDY_GAINS)), source
    if what == "netsweep":
        compensations = {"off": (False,), "on": (True,), "both": (False, True)}[getattr(args, "compensation", "off")]
        return presets.netsweep_preset(sc, out, fixed, getattr(args, "delay_ms", presets.NETSWEEP_DELAYS_MS),
                                       getattr(args, "loss", presets.NETSWEEP_LOSSES), compensations), source
    build = {"exact": presets.exact_preset, "delay": presets.delay_preset, "floor": presets.floor_preset}[what]
    return build(sc, out, fixed), source


def study(project: Project, what: str, args) -> int:
    """Run the preset ``what`` with the command line's options; 1 when a run failed or (netsweep)
    a realtime run gave no result."""
    if what == "netsweep":
        why = unavailable_reason()
        if why:
            print(f"error: netsweep: {why}", file=sys.stderr)
            return 2
    stamp = time.strftime('%Y%m%d-%H%M%S')
    out = Path(args.out or project.runs / f"study-{what}-{Path(args.scenario).stem}-{stamp}")
    preset, source = build_preset(what, project, args, out)
    # Realtime runs on one machine at once would share its cores: one at a time unless told.
    jobs = args.jobs or (1 if preset.mode == "realtime" else os.cpu_count() or 1)
    try:
        rows = run_preset(preset, source, out, args.duration, jobs, args.scheduler,
                          functools.partial(print, flush=True))
    except SweepError as exc:
        print(f"error: study {what}: {exc}", file=sys.stderr)
        return 1
    return 1 if what == "netsweep" and any(r["error"] for r in rows) else 0


def cmd_study(project: Project, args) -> int:
    """scripts/el study floor | gains | exact | delay."""
    return study(project, args.what, args)


def cmd_netsweep(project: Project, args) -> int:
    if any(x > 100 for x in args.loss):
        print(f"error: --loss: a loss is at most 100 %, got {max(args.loss):g}", file=sys.stderr)
        return 2
    return study(project, "netsweep", args)


def add_cluster_options(s) -> None:
    """--jobs, --scheduler and --set of a command that runs a preset."""
    s.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="a scenario field changed in every run of the study (repeatable)")
    s.add_argument("--jobs", type=int, help="worker processes of the local Dask cluster (default: the machine's "
                   "cores; realtime studies 1)")
    s.add_argument("--scheduler", type=scheduler_type, metavar="tcp://HOST:PORT",
                   help="send the runs to this running Dask scheduler instead of a local cluster")


def _add_study(sub) -> None:
    s = sub.add_parser("study", help="studies, each a preset of the sweep: floor (where the tracking floor comes "
                       "from), gains (each gain across its certified boundary), exact (the tracking floor against "
                       "the physics step), delay (the largest delay claims 1 and 2 take, with and without "
                       "compensation)")
    s.add_argument("what", choices=("floor", "gains", "exact", "delay"))
    s.add_argument("scenario", nargs="?", default="paper")
    s.add_argument("--duration", type=duration_type, help="cut each run to S seconds (default: the scenario's)")
    s.add_argument("--gains", type=_gain_names, default=GAIN_STUDY_GAINS,
                   help=f"gains: comma-separated among {','.join(GAIN_STUDY_GAINS)} (default: all)")
    s.add_argument("--with", dest="with_gains", action="append", default=[], type=_gain_setting,
                   metavar="GAIN=VALUE", help="run the study with this gain changed (repeatable; as --set)")
    s.add_argument("--out", help="the study's folder: its sweep tables and its CSV, JSON and figure; started "
                   "again over it, a study runs only what its tables lack")
    add_cluster_options(s)
    s.set_defaults(func=cmd_study)


def _add_netsweep(sub) -> None:
    s = sub.add_parser("netsweep", help="realtime runs over a grid of link delay and loss, every agent on its own "
                       "host, against the single-host run (table and figures; a preset of the sweep)")
    s.add_argument("scenario", nargs="?", default="paper_200hz")
    s.add_argument("--delay-ms", type=numbers_type, default=list(presets.NETSWEEP_DELAYS_MS),
                   help="delays per link [ms], comma-separated (default 0,2,5,10,20)")
    s.add_argument("--loss", type=numbers_type, default=list(presets.NETSWEEP_LOSSES),
                   help="losses per link [%%], comma-separated (default 0,1,5,10,20)")
    s.add_argument("--duration", type=duration_type, help="cut each run to S seconds (default: the scenario's)")
    s.add_argument("--compensation", choices=("off", "on", "both"), default="off",
                   help="the delay compensation (el_core.delay) of every agent: off, on, or each cell both ways")
    s.add_argument("--out", help="the study's folder: its sweep table and netsweep.csv/.json/.png")
    add_cluster_options(s)
    s.set_defaults(func=cmd_netsweep)


def add_commands(sub) -> None:
    """This family's commands, on the command line's subparsers."""
    _add_study(sub)
    _add_netsweep(sub)
