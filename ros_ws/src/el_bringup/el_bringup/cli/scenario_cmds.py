"""The commands of one scenario in one process: reference, check, gains, demo, bench.
"""
from __future__ import annotations

import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from el_bringup import benchmarks as bench
from el_bringup import demo
from el_bringup.cli.args import SET_HELP, duration_type, load
from el_bringup.console import print_claims
from el_bringup.launcher import MODES, claims_exit_code
from el_bringup.progress import Progress
from el_bringup.project import Project
from el_experiment import gains as gt
from el_experiment.actuator_limits import (
    TARGET_PHYSICS_STEP_S,
    design_within_limits,
    format_torques,
    joint_torques,
)
from el_experiment.gain_design import GainDesignError, graph_quantities
from el_experiment.metrics import strict_json
from el_experiment.reference import reference_run


def cmd_reference(project: Project, args) -> int:
    sc = load(project, args.scenario, args.duration, args.set)
    out = Path(args.out or project.runs / "reference" / sc.name)
    bar = Progress(f"{sc.name}: reference run", sc.duration_s, "s simulated")
    doc = reference_run(sc, out, note=lambda text: print(f"  ({text})", file=sys.stderr),
                        progress=lambda k, steps: bar.update_to(k * sc.period_s))
    bar.close(complete=True)
    print(f"{sc.name}: reference run of {sc.duration_s:g} s in {doc['wall_time_s']:.1f} s -> {out}/metrics.json")
    print_claims(doc)
    return claims_exit_code(doc)


def cmd_check(project: Project, args) -> int:
    sc = load(project, args.scenario)
    print(f"{sc.source}: OK: scenario {sc.name!r}, {len(sc.agents)} agents, {sc.duration_s:g} s, "
          f"h = {sc.period_s * 1e3:g} ms, physics {sc.physics_step_s * 1e3:g} ms ({sc.substeps} per period)")
    c = sc.controller
    print(f"  controller mu={c.mu:g} eta={c.eta:g} beta={c.beta:g} "
          f"{'sign (eq:claw_track_sign)' if c.epsilon is None else f'continuous epsilon={c.epsilon:g}'}; "
          f"observer omega1={sc.observer.omega1:g} omega2={sc.observer.omega2:g}")
    print(f"  agents ({sc.agents[0].model.dof} joints each): "
          + ", ".join(f"{a.agent_id} {a.model.describe()}" for a in sc.agents))
    for j, g in enumerate(sc.topology.sensing, 1):
        gq = graph_quantities(j, g.l22())
        print(f"  G_A,{j}: {len(g.edges)} edges, spanning tree from the leader, "
              f"lambda_min(Gamma L22 + L22^T Gamma) = {gq.lambda_min:.4g} (Gamma of scripts/el gains)")
    print("  gain conditions of the paper: scripts/el gains " + args.scenario)
    return 0


def _torques(sc, theory, an) -> tuple[list, str]:
    rows = joint_torques(sc, theory, an.gains)
    return rows, format_torques(rows, all(c.holds for c in an.conditions))


def _design(sc, theory, args) -> tuple[Any, dict]:
    """Designed gains (within the ratings with --within-limits), written to a scenario copy."""
    gains, step = gt.design_gains(sc, theory), None
    if args.within_limits:
        gains = design_within_limits(sc, gains)
        step = gt.coarsest_physics_step(sc, gains, TARGET_PHYSICS_STEP_S)
    src = Path(sc.source)
    out = Path(args.out) if args.out else src.with_name(f"{src.stem}_designed.yaml")
    raw = gt.write_designed(sc, gains, out, force=args.force, physics_step_s=step)
    designed, _ = gt.analyse_scenario(sc, gains, theory)
    return designed, {"path": str(out), "physics_step_s": raw["physics_step_s"], **designed.as_dict()}


def _print_designed(sc, theory, designed, doc: dict, within_limits: bool) -> None:
    g = designed.gains
    how = "Remark rem:gain_design" + (", then within the actuators' ratings" if within_limits else "")
    print(f"\ndesigned by {how}: mu = {g.mu:g}, eta = {g.eta:g}, beta = {g.beta:g}, omega2 = {g.omega2:g}, "
          f"physics step {doc['physics_step_s']:g} s -> {doc['path']}")
    for c in designed.conditions:
        if not c.holds:
            print(f"  not met with the designed gains: {c.text} [{c.label}] needs > {c.required:.5g}, has "
                  f"{c.value:.5g} (margin {c.margin:+.4g}) {c.note}")
    print(_torques(sc, theory, designed)[1])
    print(f"  run it: scripts/el run {doc['path']}   or   scripts/el reference {doc['path']}")


def cmd_gains(project: Project, args) -> int:
    sc = load(project, args.scenario)
    if args.within_limits and not args.design:
        print("error: --within-limits goes with --design", file=sys.stderr)
        return 2
    try:
        theory = gt.scenario_theory(sc)
        an, source = gt.analyse_scenario(sc, theory=theory)
        rows, table = _torques(sc, theory, an)
        doc = {"scenario": sc.name, "source": sc.source, "bounds_source": source, **an.as_dict(),
               "torques": [asdict(r) for r in rows]}
        designed = None
        if args.design:
            designed, doc["designed"] = _design(sc, theory, args)
    except GainDesignError as exc:
        print(f"error: {sc.source}: {exc}", file=sys.stderr)
        return 2
    if args.json:
        # Strict JSON for jq and friends: an infinite bound (no dwell time exists) becomes null.
        print(json.dumps(strict_json(doc), indent=2, allow_nan=False))
        return 0
    print(gt.format_table(sc, an, source))
    print()
    print(table)
    if designed is not None:
        _print_designed(sc, theory, designed, doc["designed"], args.within_limits)
    return 0


def cmd_demo(project: Project, args) -> int:
    return demo.demo(args.mode, args.duration, Path(args.out) if args.out else None)


def cmd_bench(project: Project, args) -> int:
    return bench.bench(args.what, args.duration, args.node)




def _add_reference(sub) -> None:
    s = sub.add_parser("reference", help="run a scenario in one process (the reference run)")
    s.add_argument("scenario", help="a scenario's name (scenarios/NAME.yaml) or a path")
    s.add_argument("--out", help="directory for metrics.json and the samples (default runs/reference/NAME)")
    s.add_argument("--duration", type=duration_type, help="cut the run to S seconds (default: the scenario's)")
    s.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help=SET_HELP)
    s.set_defaults(func=cmd_reference)


def _add_check(sub) -> None:
    s = sub.add_parser("check", help="check a scenario file and print what it describes")
    s.add_argument("scenario")
    s.set_defaults(func=cmd_check)


def _add_gains(sub) -> None:
    s = sub.add_parser("gains", help="the paper's gain and dwell-time conditions for a scenario; --design writes "
                       "a copy with designed gains")
    s.add_argument("scenario")
    s.add_argument("--json", action="store_true", help="print every number as JSON instead of the table")
    s.add_argument("--design", action="store_true", help="design mu, eta, beta (Remark rem:gain_design) and write "
                   "a scenario copy")
    s.add_argument("--out", help="where --design writes (default: SCENARIO_designed.yaml next to SCENARIO)")
    s.add_argument("--force", action="store_true", help="let --design overwrite an existing file")
    s.add_argument("--within-limits", action="store_true", help="with --design: bring the designed beta and eta "
                   "within the actuators' ratings (beta at most half the smallest, then the largest eta whose "
                   "torque at t = 0 fits every rating) and say which conditions then fail")
    s.set_defaults(func=cmd_gains)


def _add_demo(sub) -> None:
    s = sub.add_parser("demo", help="run the three paper scenarios and print their claims")
    s.add_argument("--out", default=None, help="directory for the three runs (default a new runs/demo-DATE-TIME)")
    s.add_argument("--duration", type=duration_type, help="cut each run to S seconds (default: the scenarios' 40 s)")
    s.add_argument("--mode", choices=(*MODES, "reference"), default="lockstep",
                   help="lockstep (default), realtime, or reference (one process, no ROS)")
    s.set_defaults(func=cmd_demo)


def _add_bench(sub) -> None:
    s = sub.add_parser("bench", help="benchmarks: " + " | ".join(bench.BENCHMARKS))
    s.add_argument("what", nargs="?", default="all", choices=bench.BENCHMARKS,
                   help="which benchmark (default all); each prints ratios against a baseline of the same call")
    s.add_argument("node", nargs="?", default="agent_3", help="profile: the node to sample (default agent_3)")
    s.add_argument("--duration", type=duration_type, help="simulated seconds per run (default: each benchmark's)")
    s.set_defaults(func=cmd_bench)


def add_commands(sub) -> None:
    """This family's commands, on the command line's subparsers."""
    _add_reference(sub)
    _add_check(sub)
    _add_gains(sub)
    _add_demo(sub)
    _add_bench(sub)
