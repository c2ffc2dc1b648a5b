"""``el`` / ``scripts/el``: the project's command line (``el help``).

The only module that parses arguments: every command turns its arguments into typed calls of
the libraries below it (launcher, demo, bench, el_experiment, el_analysis, el_recorder).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import secrets
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from el_analysis.recording import AnalysisError
from el_analysis.report import (
    ANALYSIS_STAGES,
    analyse,
    compare,
    draw_delay_study,
    draw_floor_study,
    draw_gain_study,
)
from el_bag.bag import BagError, recover
from el_bringup import bench, demo, system_packages
from el_bringup.console import print_claims, print_run
from el_bringup.hosts import unavailable_reason
from el_bringup.launcher import MODES, LaunchError, RunOptions, claims_exit_code, recorded_requests, run
from el_bringup.netsweep import netsweep
from el_bringup.nodes import node_names
from el_bringup.processes import MAX_DOMAIN_ID, interface_address, profile_on_interfaces
from el_bringup.progress import Progress
from el_bringup.project import Project, ProjectNotFound, locate
from el_bringup.remote import RemoteOptions, deploy_over_ssh
from el_bringup.runinfo import CtlError, ctl_command, gone, run_file_info, run_info, view_command
from el_bringup.soak import SoakError, SoakOptions, soak, soak_lines
from el_core.node_config import FOXGLOVE_PORT as DEFAULT_FOXGLOVE_PORT
from el_experiment import gains as gt
from el_experiment.delay_study import DelayStudyError, delay_study, largest_delay
from el_experiment.deployment import MAX_HOSTS, Deployment, DeploymentError, load_deployment, spread
from el_experiment.exactness import refinement
from el_experiment.floor_study import PHYSICS_STEPS_S, floor_study
from el_experiment.floor_study import VARIANTS as FLOOR_VARIANTS
from el_experiment.gain_design import GainDesignError, graph_quantities
from el_experiment.gain_study import GAINS as GAIN_STUDY_GAINS
from el_experiment.gain_study import gain_study, with_gain
from el_experiment.reference import reference_run
from el_experiment.run_dir import RunDir
from el_experiment.runfile import RunFileError, new_run_file, read_run_file, write_run_file
from el_experiment.scenario import Scenario, ScenarioError, load_scenario


def _load(project: Project, arg: str, duration: float | None = None) -> Scenario:
    sc = load_scenario(project.scenario_path(arg))
    return sc.with_duration(duration) if duration is not None else sc


def _ranged(kind: type, what: str, low: float, high: float, expected: str, low_open: bool = False
            ) -> Callable[[str], Any]:
    """An argparse type: a finite ``kind`` (int or float) in [low, high], or (low, high]; a value
    that is not ``what`` or not ``expected`` is one line from argparse."""
    def convert(text: str):
        try:
            x = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
        if not (math.isfinite(x) and (low < x if low_open else low <= x) and x <= high):
            raise argparse.ArgumentTypeError(f"must be {expected}, got {text!r}")
        return x
    return convert


# --duration: the scenario then checks the grid; --domain-id: a ROS_DOMAIN_ID this project may use.
_duration = _ranged(float, "a number of seconds", 0.0, math.inf, "a positive, finite number of seconds",
                    low_open=True)
_host_count = _ranged(int, "a number of hosts", 1, MAX_HOSTS - 1, f"in 1..{MAX_HOSTS - 1}")
_domain_id = _ranged(int, "an integer", 0, MAX_DOMAIN_ID, f"in 0..{MAX_DOMAIN_ID}")
_port = _ranged(int, "a TCP port", 1, 65535, "in 1..65535")
_minutes = _ranged(float, "a number of minutes", 0.0, 24 * 60, "minutes in (0, 1440]", low_open=True)
_interval = _ranged(float, "a number of seconds", 0.5, 3600, "seconds in [0.5, 3600]")
_settle = _ranged(float, "a number of seconds", 0.0, 24 * 3600, "seconds in [0, 86400]")
_bag_mb = _ranged(float, "a size in MiB", 0.0, 2 ** 20, "0 (one file) or a size up to 1 TiB in MiB")


class BadEnvironment(ValueError):
    """An environment variable the command reads holds a value it cannot use."""


def _run_domain(given: int | None) -> int | None:
    """--domain-id, else ROS_DOMAIN_ID from the environment (as every ROS 2 tool takes it), else
    None: a free domain. A malformed ROS_DOMAIN_ID is one line and exit 2, as a bad argument."""
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if given is not None or not text:
        return given
    try:
        return _domain_id(text)
    except argparse.ArgumentTypeError as exc:
        raise BadEnvironment(f"ROS_DOMAIN_ID={text!r} in the environment: {exc}") from None


def cmd_reference(project: Project, args) -> int:
    sc = _load(project, args.scenario, args.duration)
    out = Path(args.out or project.runs / "reference" / sc.name)
    bar = Progress(f"{sc.name}: reference run", sc.duration_s, "s simulated")
    doc = reference_run(sc, out, note=lambda text: print(f"  ({text})", file=sys.stderr),
                        progress=lambda k, steps: bar.update_to(k * sc.period_s))
    bar.close(complete=True)
    print(f"{sc.name}: reference run of {sc.duration_s:g} s in {doc['wall_time_s']:.1f} s -> {out}/metrics.json")
    print_claims(doc)
    return claims_exit_code(doc)


def cmd_check(project: Project, args) -> int:
    sc = _load(project, args.scenario)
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


def _strict_json(x):
    if isinstance(x, float):
        return x if x == x and abs(x) != float("inf") else None
    if isinstance(x, dict):
        return {k: _strict_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_strict_json(v) for v in x]
    return x


def cmd_gains(project: Project, args) -> int:
    sc = _load(project, args.scenario)
    try:
        theory = gt.scenario_theory(sc)
        an, source = gt.analyse_scenario(sc, theory=theory)
        doc = {"scenario": sc.name, "source": sc.source, "bounds_source": source, **an.as_dict()}
        designed = None
        if args.design:
            gains = gt.design_gains(sc, theory)
            src = Path(sc.source)
            out = Path(args.out) if args.out else src.with_name(f"{src.stem}_designed.yaml")
            raw = gt.write_designed(sc, gains, out, force=args.force)
            designed, _ = gt.analyse_scenario(sc, gains, theory)
            doc["designed"] = {"path": str(out), "physics_step_s": raw["physics_step_s"], **designed.as_dict()}
    except GainDesignError as exc:
        print(f"error: {sc.source}: {exc}", file=sys.stderr)
        return 2
    if args.json:
        # Strict JSON for jq and friends: an infinite bound (no dwell time exists) becomes null.
        print(json.dumps(_strict_json(doc), indent=2, allow_nan=False))
        return 0
    print(gt.format_table(sc, an, source))
    if designed is not None:
        g = designed.gains
        print(f"\ndesigned by Remark rem:gain_design: mu = {g.mu:g}, eta = {g.eta:g}, beta = {g.beta:g}, "
              f"omega2 = {g.omega2:g}, physics step {doc['designed']['physics_step_s']:g} s "
              f"-> {doc['designed']['path']}")
        for c in designed.conditions:
            if not c.holds:
                print(f"  still not met with designed gains: {c.text} [{c.label}] {c.note}")
        path = doc['designed']['path']
        print(f"  run it: scripts/el run {path}   or   scripts/el reference {path}")
    return 0


QUICK_MARKERS = "not cli and not system and not slow"


TEST_WORKERS = 2


def _workers(args: Sequence[str]) -> list[str]:
    """pytest-xdist's options for the suite or a tier: two workers, a module's tests on one
    (``--dist loadgroup``), unless the arguments choose (``-n``, ``--dist``, ``-p no:xdist``) or
    the machine has a single core. On two cores the serial suite keeps them about 60 % busy (its
    runs wait on discovery, the wall clock, timeouts); two workers fill the rest
    (docs/benchmarks.md, "Test suite")."""
    chosen = any(a in ("--numprocesses", "--dist", "no:xdist") or a.startswith(("-n", "--numprocesses=", "--dist="))
                 for a in args)
    if chosen or (os.cpu_count() or 1) < TEST_WORKERS:
        return []
    return ["-n", str(TEST_WORKERS), "--dist", "loadgroup"]


def cmd_test(project: Project, pytest_args: Sequence[str]) -> int:
    """pytest over tests/ (or over the paths among ``pytest_args``); ``--quick``: the pure tier only."""
    if project.source_tree is None:
        print("el test: the tests are in a clone of the project (set EL_ROOT or run inside one)", file=sys.stderr)
        return 2
    args = list(pytest_args)
    quick = "--quick" in args
    args = [a for a in args if a != "--quick"]
    root = project.source_tree
    picked = any(not a.startswith("-") and Path(a.split("::")[0]).exists() for a in args)
    cmd = [sys.executable, "-m", "pytest", *([] if picked else [str(root / "tests")]), "-p", "no:cacheprovider",
           *(["-m", QUICK_MARKERS] if quick else []), *([] if picked else _workers(args)), *args]
    env = dict(os.environ, EL_ROOT=str(root))
    # Every test leases a free domain of its own; a shell's ROS_DOMAIN_ID would put them all on one.
    env.pop("ROS_DOMAIN_ID", None)
    rc = subprocess.call(cmd, cwd=root, env=env)
    if rc == 5:
        print("scripts/el test: pytest collected no tests", file=sys.stderr)
        return 1
    return rc


def cmd_demo(project: Project, args) -> int:
    return demo.demo(args.mode, args.duration, Path(args.out) if args.out else None)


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
    """scripts/el study floor | gains (el_experiment.floor_study, el_experiment.gain_study)."""
    if args.what == "gains":
        return _study_gains(project, args)
    if args.what == "exact":
        return _study_exact(project, args)
    if args.what == "delay":
        return _study_delay(project, args)
    sc = _load(project, args.scenario, args.duration)
    out = _study_dir(project, args, "floor", sc)
    print(f"floor study of {sc.name}, {sc.duration_s:g} s runs, error over the last 5 s -> {out}")
    bar = Progress(f"floor study of {sc.name}", len(FLOOR_VARIANTS) * len(PHYSICS_STEPS_S), "runs", stream=sys.stdout)

    def row_done(r) -> None:
        bar.write(f"  {r.variant:40s} physics {r.physics_step_s * 1e3:6.3f} ms: RMS {r.rms_err_q:.4f} rad, "
                  f"max {r.max_err_q:.4f} rad ({r.wall_s:.1f} s)")
        bar.advance()
    rows = floor_study(sc, progress=row_done)
    bar.close(complete=True)
    with open(out / "floor.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["variant", "physics_step_s", "rms_err_q_rad", "max_err_q_rad", "wall_s"])
        writer.writerows([r.variant, r.physics_step_s, r.rms_err_q, r.max_err_q, r.wall_s] for r in rows)
    (out / "floor.json").write_text(json.dumps({"scenario": sc.name, "duration_s": sc.duration_s,
                                                "window_s": [max(0.0, sc.duration_s - 5.0), sc.duration_s],
                                                "rows": [asdict(r) for r in rows]}, indent=2) + "\n")
    draw_floor_study(rows, out / "floor.png")
    print(f"  -> {out / 'floor.csv'}, floor.json, floor.png")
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


def _study_exact(project: Project, args) -> int:
    """The tracking floor against the physics step, its fitted order and the verdict."""
    sc = _load(project, args.scenario, args.duration)
    try:
        for gain, value in args.with_gains:
            sc = with_gain(sc, gain, value)
    except ValueError as exc:
        print(f"error: --with: {exc}", file=sys.stderr)
        return 2
    out = _study_dir(project, args, "exact", sc)
    print(f"exactness by refinement of {sc.name}: {sc.duration_s:g} s reference runs at physics steps "
          f"{', '.join(f'{s * 1e3:g}' for s in PHYSICS_STEPS_S)} ms -> {out}", flush=True)
    res = refinement(sc)
    for step, floor, wall in zip(res.steps_s, res.floors, res.walls_s):
        print(f"  physics step {step * 1e3:6.3f} ms: tail RMS ||q - q0|| {floor:.5f} rad ({wall:.1f} s)")
    print(f"  {res.verdict()}")
    (out / "exact.json").write_text(json.dumps({**asdict(res), "verdict": res.verdict()}, indent=2) + "\n")
    print(f"  -> {out / 'exact.json'}")
    return 0


def _study_delay(project: Project, args) -> int:
    """Claims 1 and 2 against a delay on every received sample, for h = 1 and 5 ms."""
    sc = _load(project, args.scenario, args.duration)
    out = _study_dir(project, args, "delay", sc)
    print(f"delay study of {sc.name}, {sc.duration_s:g} s reference runs, two at a time -> {out}", flush=True)
    bar: list[Progress] = []

    def row_done(r, total: int) -> None:
        if not bar:
            bar.append(Progress(f"delay study of {sc.name}", total, "runs", stream=sys.stdout))
        bar[0].write(f"  h = {r.period_s * 1e3:g} ms, delay {r.delay_s * 1e3:5.1f} ms"
                     f"{' compensated' if r.compensate else '            '}: tail {r.tail_err_q:.4f} rad, outage "
                     f"ball {r.outage_ball:.3f} rad, claims 1 and 2 {'hold' if r.holds_1_and_2 else 'FAIL'}")
        bar[0].advance()
    try:
        rows = delay_study(sc, progress=row_done)
    except DelayStudyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if bar:
        bar[0].close(complete=True)
    summary_rows = []
    for period in sorted({r.period_s for r in rows}):
        for comp in (False, True):
            best = largest_delay(rows, period, comp)
            summary_rows.append({"period_s": period, "compensate": comp, "largest_delay_s": best})
            print(f"  h = {period * 1e3:g} ms{', compensated' if comp else ''}: claims 1 and 2 hold up to a delay of "
                  + (f"{best * 1e3:g} ms" if math.isfinite(best) else "none (not even without delay)"))
    with open(out / "delay_study.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["period_s", "delay_steps", "delay_s", "compensate", "tail_err_q_rad", "outage_ball_rad",
                         "claim1", "claim2", "claim3", "wall_s"])
        writer.writerows([r.period_s, r.delay_steps, r.delay_s, r.compensate, r.tail_err_q, r.outage_ball,
                          *(r.claims.get(k) for k in (1, 2, 3)), r.wall_s] for r in rows)
    (out / "delay_study.json").write_text(json.dumps({"scenario": sc.name, "largest": summary_rows,
                                                      "rows": [asdict(r) for r in rows]}, indent=2) + "\n")
    draw_delay_study(rows, out / "delay_study.png", sc.name)
    print(f"  -> {out / 'delay_study.csv'}, delay_study.json, delay_study.png")
    return 0


def _study_gains(project: Project, args) -> int:
    """Each gain across the boundary `scripts/el gains` certifies, confirmed by reference runs."""
    sc = _load(project, args.scenario, args.duration)
    out = _study_dir(project, args, "gains", sc)
    print(f"gain study of {sc.name}, {sc.duration_s:g} s reference runs, two at a time -> {out}")
    bar: list[Progress] = []

    def row_done(r, total: int) -> None:
        if not bar:
            bar.append(Progress(f"gain study of {sc.name}", total, "runs", stream=sys.stdout))
        held = " ".join(f"{k}:{'-' if v is None else 'yes' if v else 'NO'}" for k, v in sorted(r.claims.items()))
        bar[0].write(f"  {r.gain:>6} = {r.value:<8.4g} ({'certified' if r.certified else 'not certified'}, physics "
                     f"{r.physics_step_s * 1e6:g} us): " + ("diverged" if r.diverged else
                     f"tail {r.tail_err_q:.4f} rad, observer {r.tail_err_rhat:.4f} rad, outage ball "
                     f"{r.outage_ball:.3f} rad") + f"; claims {held}")
        bar[0].advance()
    rows = gain_study(sc, args.gains, progress=row_done)
    if bar:
        bar[0].close(complete=True)
    with open(out / "gains_study.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["gain", "value", "boundary", "certified", "physics_step_s", "diverged", "tail_err_q_rad",
                         "tail_err_rhat_rad", "outage_ball_rad", "claim1", "claim2", "claim3", "wall_s"])
        writer.writerows([r.gain, r.value, r.boundary, r.certified, r.physics_step_s, r.diverged, r.tail_err_q,
                          r.tail_err_rhat, r.outage_ball, *(r.claims.get(k) for k in (1, 2, 3)), r.wall_s]
                         for r in rows)
    (out / "gains_study.json").write_text(json.dumps({"scenario": sc.name, "duration_s": sc.duration_s,
                                                      "rows": [asdict(r) for r in rows]}, indent=2,
                                                     default=str) + "\n")
    draw_gain_study(rows, out / "gains_study.png", sc.name)
    print(f"  -> {out / 'gains_study.csv'}, gains_study.json, gains_study.png")
    return 0


def _numbers(text: str) -> list[float]:
    try:
        xs = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers") from None
    if not xs or not all(math.isfinite(x) and x >= 0 for x in xs):
        raise argparse.ArgumentTypeError(f"must be non-negative finite numbers, got {text!r}")
    return xs


def cmd_netsweep(project: Project, args) -> int:
    sc = _load(project, args.scenario, args.duration)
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


def _ctl_target(project: Project, args, scratch: Path) -> tuple[dict, list[str]]:
    """(what reaches the run, the words of the request): from RUN_DIR (the first word) or from
    --run-file FILE on a machine that has only the run file."""
    words = list(args.words)
    if args.run_file is None:
        if len(words) < 2:
            raise CtlError("ctl: expected RUN_DIR param|topology ..., or --run-file FILE param|topology ...")
        return run_info(Path(words[0])), words[1:]
    profile = project.fastdds_profile(network=True)
    info = run_file_info(Path(args.run_file), profile)
    if info["interfaces"]:
        addresses = [interface_address(n) for n in info["interfaces"]]
        info["fastdds_profile"] = str(profile_on_interfaces(profile, addresses, scratch / "fastdds_interfaces.xml"))
    return info, words


def cmd_ctl(project: Project, args) -> int:
    with tempfile.TemporaryDirectory(prefix="el-ctl-") as scratch:
        try:
            info, words = _ctl_target(project, args, Path(scratch))
            cmd, env = ctl_command(info)
        except (CtlError, LaunchError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        what, words = words[0], words[1:]
        if what not in ("param", "topology"):
            print(f"error: ctl: {what!r}: expected param or topology", file=sys.stderr)
            return 2
        if what == "param" and (not words or words[0] not in ("get", "set", "list", "describe")):
            print("error: ctl param: expected get|set|list|describe NODE [NAME [VALUE]]", file=sys.stderr)
            return 2
        # The topology's words are checked by el_bringup.ctl itself, before this would name the manager.
        node = words[1] if what == "param" and len(words) > 1 else None
        pid = gone(info, node) if node else None
        if pid is not None:
            # Without this a request to a finished run waits for a service that never comes.
            print(f"error: {node} (pid {pid}) is not running: the run is over or the node is gone", file=sys.stderr)
            return 1
        # Its own process: a DDS participant in the run's domain (and host), not in this one.
        return subprocess.run([*cmd, *(["topology"] if what == "topology" else []), *words], env=env).returncode


def cmd_view(project: Project, args) -> int:
    """The Foxglove bridge in the run's domain, as its own DDS participant, until the run ends."""
    try:
        info = run_info(Path(args.run_dir))
        cmd, env = view_command(info, Path(args.run_dir), args.port)
    except CtlError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.run_dir}: serving the run on ws://127.0.0.1:{args.port} until it ends (Ctrl-C to stop); "
          f"layout {RunDir(args.run_dir).foxglove_layout}", flush=True)
    try:
        return subprocess.run(cmd, env=env).returncode
    except KeyboardInterrupt:
        return 130


def cmd_bench(project: Project, args) -> int:
    return bench.bench(args.what, args.duration, args.node)


def load_run_deployment(project: Project, sc: Scenario, deploy: str | None, hosts: int | None,
                        record: bool) -> Deployment | None:
    """The deployment of ``--deploy FILE`` or ``--hosts N`` (raises DeploymentError), or None."""
    nodes, agents = node_names(sc, record)
    if deploy:
        return load_deployment(project.deployment_path(deploy), nodes, agents, sc.duration_s)
    if hosts:
        return spread(hosts, nodes, agents)
    return None


def _respawn_nodes(sc, value: str | None, record: bool) -> tuple[str, ...]:
    """``--respawn`` (every node) or ``--respawn NODE,NODE``, checked against the run's nodes."""
    if value is None:
        return ()
    if value == "all":
        return ("all",)
    names = tuple(n for n in value.split(",") if n)
    known = node_names(sc, record)[0]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise SystemExit(f"el run: error: --respawn: {', '.join(unknown)} is not a node of this run "
                         f"({', '.join(known)})")
    return names


def _storm_period(sc, value: float | None) -> float | None:
    """--fault-storm SECONDS: positive, finite, and shorter than the run (else one line, exit 2)."""
    if value is None:
        return None
    if not (math.isfinite(value) and 0 < value < sc.duration_s):
        raise SystemExit(f"el run: error: --fault-storm: {value:g} s must be positive and shorter than the run "
                         f"({sc.duration_s:g} s)")
    return value


def _positive_storm(value: float | None) -> float | None:
    """soak --fault-storm SECONDS: positive and finite (the soak's length is known only later)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise SystemExit(f"el soak: error: --fault-storm: {value:g} s must be positive")
    return value


def _fault_group(args) -> int:
    """--fault-group N: with --fault-storm only, and at least 1 (else one line, exit 2)."""
    if args.fault_group is None:
        return 1
    if args.fault_storm is None:
        raise SystemExit("el run: error: --fault-group goes with --fault-storm SECONDS")
    if args.fault_group < 1:
        raise SystemExit(f"el run: error: --fault-group: {args.fault_group} must be at least 1")
    return args.fault_group


def _host_port(text: str) -> str:
    """--discovery-server HOST:PORT."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT")
    return text


def _run_file_domain(given: int | None) -> int:
    """A run file's domain: --domain-id, else ROS_DOMAIN_ID, else one drawn at random (every
    machine of the run takes it from the file, so no machine's lock can choose it)."""
    domain = _run_domain(given)
    return domain if domain is not None else secrets.randbelow(MAX_DOMAIN_ID) + 1


def cmd_run_file(project: Project, args) -> int:
    sc = _load(project, args.scenario, args.duration)
    domain = _run_file_domain(args.domain_id)
    rf = new_run_file(sc, domain, args.mode, args.duration, args.discovery_server, tuple(args.interface),
                      open_control=args.open_control)
    write_run_file(rf, Path(args.file))
    print(f"{args.file}: run {rf.run_id[:12]} of {sc.name} ({rf.mode}, {rf.duration_s:g} s) on ROS_DOMAIN_ID={domain}; "
          f"copy it to every machine of the run (it holds the run's key: mode 0600, keep it so), then on each: "
          f"scripts/el run --run-file FILE --nodes NAMES --out DIR")
    return 0


def _run_file_scenario(project: Project, args):
    """--run-file: the run file and its scenario (written to DIR/scenario.yaml). A SCENARIO or a
    --mode given beside it must be the run file's: otherwise one line and exit 2."""
    rf = read_run_file(Path(args.run_file))
    if args.scenario and not rf.same_scenario(_load(project, args.scenario)):
        print(f"error: {args.scenario} is not the scenario of the run file {args.run_file} ({rf.scenario_name}, "
              f"from {rf.scenario_source}): give the same one, or none", file=sys.stderr)
        raise SystemExit(2)
    if args.mode_given is not None and args.mode_given != rf.mode:
        print(f"error: --mode {args.mode_given}: the run file {args.run_file} is a {rf.mode} run", file=sys.stderr)
        raise SystemExit(2)
    out = Path(args.out) if args.out else project.runs / f"{rf.scenario_name}-{rf.run_id[:12]}"
    out.mkdir(parents=True, exist_ok=True)
    return rf, rf.scenario(RunDir(out).scenario_copy), out


def cmd_run(project: Project, args) -> int:
    if args.run_file:
        return _run_with_file(project, args)
    if not args.scenario:
        print("error: el run: give a SCENARIO, or --run-file FILE", file=sys.stderr)
        return 2
    sc = _load(project, args.scenario, args.duration)
    if args.deploy and args.hosts:
        print("error: --deploy and --hosts: give one of them", file=sys.stderr)
        return 2
    dep = load_run_deployment(project, sc, args.deploy, args.hosts, not args.no_record)
    if dep is not None and dep.remote:
        return _run_over_ssh(sc, dep, args)
    if args.ssh_config:
        print("error: --ssh-config is for a deployment of machines reached over ssh (hosts with ssh: USER@ADDRESS)",
              file=sys.stderr)
        return 2
    try:
        requests = recorded_requests(Path(args.replay_requests)) if args.replay_requests else ()
        options = RunOptions(mode=args.mode_given or "lockstep", domain_id=_run_domain(args.domain_id),
                             nodes=tuple(args.nodes.split(",")) if args.nodes else None, network=args.network,
                             record=not args.no_record, stall_timeout_s=args.stall_timeout, deployment=dep,
                             respawn=_respawn_nodes(sc, args.respawn, not args.no_record),
                             topology_requests=requests, forkserver=not args.exec_nodes,
                             foxglove_port=args.foxglove, fault_storm_s=_storm_period(sc, args.fault_storm),
                             fault_seed=args.fault_seed, fault_group=_fault_group(args),
                             max_bagfile_size=int(args.max_bag_size * 2 ** 20),
                             open_control=args.open_control)
        result = run(sc, Path(args.out) if args.out else None, options)
    except LaunchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print_run(sc, result)
    return result.exit_code


def cmd_soak(project: Project, args) -> int:
    sc = _load(project, args.scenario)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else project.runs / f"{sc.name}-soak-{args.mode}-{stamp}"
    options = SoakOptions(minutes=args.minutes, mode=args.mode, interval_s=args.interval, settle_s=args.settle,
                          max_bag_mb=args.max_bag_size, domain_id=_run_domain(args.domain_id),
                          fault_storm_s=_positive_storm(args.fault_storm), fault_group=_fault_group(args),
                          fault_seed=args.fault_seed)
    try:
        doc = soak(sc, out, options)
    except (LaunchError, SoakError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for line in soak_lines(doc):
        print(line)
    return 0 if doc["flat"] else 1


def _run_over_ssh(sc: Scenario, dep: Deployment, args) -> int:
    """``el run SCENARIO --deploy FILE`` whose hosts are machines reached over ssh (el_bringup.remote)."""
    local_only = [flag for flag, given in (("--nodes", args.nodes), ("--network", args.network),
                                           ("--foxglove", args.foxglove is not None),
                                           ("--fault-storm", args.fault_storm is not None),
                                           ("--replay-requests", args.replay_requests),
                                           ("--exec-nodes", args.exec_nodes))
                  if given]
    if local_only:
        print(f"error: --deploy {args.deploy}: {', '.join(local_only)} cannot go with machines reached over ssh "
              f"(each host's launcher runs its own nodes)", file=sys.stderr)
        return 2
    rf = new_run_file(sc, _run_file_domain(args.domain_id), args.mode_given or "lockstep", sc.duration_s,
                      open_control=args.open_control)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else locate().runs / f"{sc.name}-{dep.name}-{stamp}"
    options = RemoteOptions(ssh_config=Path(args.ssh_config) if args.ssh_config else None,
                            respawn=_respawn_nodes(sc, args.respawn, not args.no_record),
                            stall_timeout_s=args.stall_timeout, max_bag_mib=args.max_bag_size,
                            record=not args.no_record)
    return deploy_over_ssh(sc, dep, rf, out, options)


def _run_with_file(project: Project, args) -> int:
    """``el run --run-file FILE --nodes NAMES``: this machine's nodes of a run of several machines."""
    if args.deploy or args.hosts or args.duration is not None or args.open_control:
        print("error: --run-file: the run file fixes the run; --deploy, --hosts, --duration and --open-control "
              "cannot go with it", file=sys.stderr)
        return 2
    rf, sc, out = _run_file_scenario(project, args)
    nodes = tuple(args.nodes.split(",")) if args.nodes else None
    options = RunOptions(mode=rf.mode, domain_id=rf.domain_id, nodes=nodes, network=True, record=not args.no_record,
                         stall_timeout_s=args.stall_timeout,
                         respawn=_respawn_nodes(sc, args.respawn, not args.no_record), forkserver=not args.exec_nodes,
                         max_bagfile_size=int(args.max_bag_size * 2 ** 20), run_key=rf.key, run_id=rf.run_id,
                         interfaces=tuple(args.interface) or rf.interfaces, discovery_server=rf.discovery_server,
                         open_control=rf.open_control, run_file=Path(args.run_file),
                         fault_storm_s=_storm_period(sc, args.fault_storm), fault_seed=args.fault_seed,
                         fault_group=_fault_group(args))
    try:
        result = run(sc, out, options)
    except LaunchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print_run(sc, result)
    return result.exit_code


class _Parser(argparse.ArgumentParser):
    """Bad arguments get one line, naming the argument (not the whole usage)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


OPEN_CONTROL_HELP = ("open the run's control to its whole domain: the nodes take gain changes and topology "
                     "requests unsealed, from anyone there (ros2 param set, ros2 service call); without it only "
                     "'scripts/el ctl', which seals them with the run's key")


def _add_scenario_commands(sub) -> None:
    """The commands of one scenario in one process: reference, check, gains, test, demo, bench, study."""
    s = sub.add_parser("reference", help="run a scenario in one process (the reference run)")
    s.add_argument("scenario", help="a scenario's name (scenarios/NAME.yaml) or a path")
    s.add_argument("--out", help="directory for metrics.json and the samples (default runs/reference/NAME)")
    s.add_argument("--duration", type=_duration, help="cut the run to S seconds (default: the scenario's)")
    s.set_defaults(func=cmd_reference)
    s = sub.add_parser("check", help="check a scenario file and print what it describes")
    s.add_argument("scenario")
    s.set_defaults(func=cmd_check)
    s = sub.add_parser("gains", help="the paper's gain and dwell-time conditions for a scenario; --design writes "
                       "a copy with designed gains")
    s.add_argument("scenario")
    s.add_argument("--json", action="store_true", help="print every number as JSON instead of the table")
    s.add_argument("--design", action="store_true", help="design mu, eta, beta (Remark rem:gain_design) and write "
                   "a scenario copy")
    s.add_argument("--out", help="where --design writes (default: SCENARIO_designed.yaml next to SCENARIO)")
    s.add_argument("--force", action="store_true", help="let --design overwrite an existing file")
    s.set_defaults(func=cmd_gains)
    sub.add_parser("test", help="run the test suite (--quick: the pure tier; other arguments go to pytest)")
    s = sub.add_parser("demo", help="run the three paper scenarios and print their claims")
    s.add_argument("--out", default=None, help="directory for the three runs (default a new runs/demo-DATE-TIME)")
    s.add_argument("--duration", type=_duration, help="cut each run to S seconds (default: the scenarios' 40 s)")
    s.add_argument("--mode", choices=(*MODES, "reference"), default="lockstep",
                   help="lockstep (default), realtime, or reference (one process, no ROS)")
    s.set_defaults(func=cmd_demo)
    s = sub.add_parser("bench", help="benchmarks: " + " | ".join(bench.BENCHMARKS))
    s.add_argument("what", nargs="?", default="all", choices=bench.BENCHMARKS,
                   help="which benchmark (default all); each prints ratios against a baseline of the same call")
    s.add_argument("node", nargs="?", default="agent_3", help="profile: the node to sample (default agent_3)")
    s.add_argument("--duration", type=_duration, help="simulated seconds per run (default: each benchmark's)")
    s.set_defaults(func=cmd_bench)
    s = sub.add_parser("study", help="studies: floor (where the tracking floor comes from), gains (each gain "
                       "across its certified boundary), exact (the tracking floor against the physics step), "
                       "delay (the largest delay claims 1 and 2 take, with and without compensation)")
    s.add_argument("what", choices=("floor", "gains", "exact", "delay"))
    s.add_argument("scenario", nargs="?", default="paper")
    s.add_argument("--duration", type=_duration, help="cut each run to S seconds (default: the scenario's)")
    s.add_argument("--gains", type=_gain_names, default=GAIN_STUDY_GAINS,
                   help=f"gains: comma-separated among {','.join(GAIN_STUDY_GAINS)} (default: all)")
    s.add_argument("--with", dest="with_gains", action="append", default=[], type=_gain_setting,
                   metavar="GAIN=VALUE", help="study exact: run the scenario with this gain changed (repeatable)")
    s.add_argument("--out", help="directory for the study's CSV, JSON and PNG")
    s.set_defaults(func=cmd_study)


def _add_recording_commands(sub) -> None:
    """The commands on a run's recording: analyze, recover."""
    s = sub.add_parser("analyze", help="metrics, figures and a report from a run's bag (RUN_DIR/report/)")
    s.add_argument("run_dir")
    s.add_argument("other", nargs="?", help="a second run to compare with")
    s.add_argument("--scenario", help="refuse a bag recorded from another scenario (by name)")
    s.add_argument("--no-figures", action="store_true", help="metrics.json and the claims only: no figures, "
                   "animation or report (a quick check, in CI for instance)")
    s.set_defaults(func=cmd_analyze)
    s = sub.add_parser("recover", help="rebuild a complete bag from a killed recorder's file")
    s.add_argument("run_dir")
    s.set_defaults(func=cmd_recover)


def _add_run_commands(sub) -> None:
    """The distributed run: run-file, run, soak."""
    s = sub.add_parser("run-file", help="write the run file of a run split over machines (its scenario, domain, "
                       "mode, duration and key), for 'el run --run-file' on each")
    s.add_argument("scenario")
    s.add_argument("file")
    s.add_argument("--duration", type=_duration, help="cut the scenario to S seconds")
    s.add_argument("--mode", choices=MODES, default="lockstep")
    s.add_argument("--domain-id", type=_domain_id, help="ROS_DOMAIN_ID 0..101 (default: ROS_DOMAIN_ID from the "
                   "environment, else one drawn at random)")
    s.add_argument("--discovery-server", type=_host_port, metavar="HOST:PORT",
                   help="discover through this Fast DDS discovery server instead of multicast")
    s.add_argument("--interface", action="append", default=[], metavar="NAME",
                   help="a network interface the nodes may use (repeatable; default: every one)")
    s.add_argument("--open-control", action="store_true", help=OPEN_CONTROL_HELP)
    s.set_defaults(func=cmd_run_file)
    s = sub.add_parser("run", help="run a scenario as a distributed ROS 2 system")
    s.add_argument("scenario", nargs="?")
    s.add_argument("--run-file", metavar="FILE", help="start this machine's nodes (--nodes) of the run the run "
                   "file describes (scripts/el run-file)")
    s.add_argument("--interface", action="append", default=[], metavar="NAME",
                   help="with --run-file: a network interface the nodes may use (repeatable; default: the run "
                   "file's, else every one)")
    s.add_argument("--out", help="run directory (default runs/<scenario>-<mode>-<date>-<time>, new for every run)")
    s.add_argument("--open-control", action="store_true", help=OPEN_CONTROL_HELP)
    s.add_argument("--ssh-config", metavar="FILE", help="with --deploy of machines reached over ssh: the ssh "
                   "client configuration to use (ssh -F FILE)")
    s.add_argument("--mode", choices=MODES, default=None, dest="mode_given",
                   help="lockstep (default) or realtime")
    s.add_argument("--duration", type=_duration, help="cut the scenario to S seconds")
    s.add_argument("--domain-id", type=_domain_id,
                   help="ROS_DOMAIN_ID 0..101 (default: ROS_DOMAIN_ID from the environment, else a free one)")
    s.add_argument("--nodes", help="comma-separated node names to start here (default: all)")
    s.add_argument("--network", action="store_true", help="let DDS discover beyond localhost")
    s.add_argument("--no-record", action="store_true", help="do not start the recorder")
    s.add_argument("--stall-timeout", type=float, default=60.0, help="fail if no progress for this long [s]")
    s.add_argument("--deploy", metavar="FILE", help="place the nodes on hosts (network namespaces) as the deployment "
                   "file says (a path, or a name from deployments/)")
    s.add_argument("--hosts", type=_host_count, metavar="N", help="the agents spread over N hosts, the other nodes "
                   "on one more (network namespaces, no impairment)")
    s.add_argument("--respawn", nargs="?", const="all", metavar="NODES",
                   help="start a node that dies again (at most 3 times, with a back-off); it resumes where it was. "
                   "Alone: every node; or a comma-separated list")
    s.add_argument("--fault-storm", type=float, metavar="SECONDS", help="a fault storm: SIGKILL a node drawn at "
                   "random every SECONDS of simulated time and start it again (implies --respawn); "
                   "--fault-seed draws another sequence")
    s.add_argument("--fault-seed", type=int, default=0, metavar="N", help="seed of --fault-storm's draws (default 0)")
    s.add_argument("--fault-group", type=int, metavar="N", help="with --fault-storm: kill N distinct nodes drawn "
                   "together at each time, at once (default 1)")
    s.add_argument("--exec-nodes", action="store_true", help="start each node with its own Python interpreter "
                   "instead of forking it from the fork server (slower start-up; what a launch file does)")
    s.add_argument("--replay-requests", metavar="RUN_DIR", help="the operator's topology requests of an earlier "
                   "run, at the steps they took effect there (a lockstep run then repeats it exactly)")
    s.add_argument("--foxglove", nargs="?", type=_port, const=DEFAULT_FOXGLOVE_PORT, metavar="PORT",
                   help=f"serve the run live to Foxglove on ws://127.0.0.1:PORT (default {DEFAULT_FOXGLOVE_PORT}); "
                   "its layout is DIR/foxglove-layout.json")
    s.add_argument("--max-bag-size", type=_bag_mb, default=0.0, metavar="MIB", help="split the bag into files of "
                   "about MIB MiB, as rosbag2's --max-bag-size does (default 0: one file)")
    s.set_defaults(func=cmd_run)
    s = sub.add_parser("soak", help="run the network for a long wall time, sampling every node's memory, CPU, "
                       "lateness and the bag; check that it stays flat (DIR/soak.json, DIR/soak.png)")
    s.add_argument("scenario", nargs="?", default="paper")
    s.add_argument("--minutes", type=_minutes, default=30.0, help="wall time to run [min] (default 30)")
    s.add_argument("--mode", choices=MODES, default="lockstep")
    s.add_argument("--interval", type=_interval, default=15.0,
                   help="wall time between two samples of the nodes [s] (default 15)")
    s.add_argument("--settle", type=_settle, default=60.0,
                   help="wall time after which memory must stay flat [s] (default 60)")
    s.add_argument("--max-bag-size", type=_bag_mb, default=50.0, metavar="MIB",
                   help="split the bag into files of about MIB MiB (default 50; 0: one file)")
    s.add_argument("--domain-id", type=_domain_id, help="ROS_DOMAIN_ID 0..101 (default: a free one)")
    s.add_argument("--out", help="run directory (default runs/<scenario>-soak-<mode>-<date>-<time>)")
    s.add_argument("--fault-storm", type=float, metavar="SECONDS", help="a fault storm through the soak: kill and "
                   "start again nodes drawn at random every SECONDS of simulated time (as run --fault-storm)")
    s.add_argument("--fault-group", type=int, metavar="N", help="with --fault-storm: N nodes at once (default 1)")
    s.add_argument("--fault-seed", type=int, default=0, metavar="N", help="seed of --fault-storm's draws (default 0)")
    s.set_defaults(func=cmd_soak)


def _add_live_commands(sub) -> None:
    """A run going on: view, ctl."""
    s = sub.add_parser("view", help="serve a running run live to Foxglove (ws://127.0.0.1:PORT) until it ends")
    s.add_argument("run_dir", metavar="RUN_DIR")
    s.add_argument("--port", type=_port, default=DEFAULT_FOXGLOVE_PORT,
                   help=f"TCP port of the WebSocket server (default {DEFAULT_FOXGLOVE_PORT})")
    s.set_defaults(func=cmd_view)
    s = sub.add_parser("ctl", help="live control of a running run: 'param get|set|list|describe NODE ...' (what "
                       "ros2 param does, for a user without ros2cli); 'topology outage sensing|estimate on|off', "
                       "'topology hold on|off', 'topology switch J' (the topology manager's services)")
    s.add_argument("--run-file", metavar="FILE", help="reach the run its run file describes, from any machine "
                   "that has the file (instead of RUN_DIR)")
    s.add_argument("words", nargs="+", metavar="RUN_DIR param|topology ...",
                   help="param: VERB NODE [NAME [VALUE]]; topology: outage F on|off, hold on|off, switch J")
    s.set_defaults(func=cmd_ctl)


def _add_network_commands(sub) -> None:
    """Runs over emulated links: netsweep."""
    s = sub.add_parser("netsweep", help="realtime runs over a grid of link delay and loss, every agent on its own "
                       "host, against the single-host run (table and figures)")
    s.add_argument("scenario", nargs="?", default="paper_200hz")
    s.add_argument("--delay-ms", type=_numbers, default=[0.0, 2.0, 5.0, 10.0, 20.0], help="delays per link [ms], "
                   "comma-separated (default 0,2,5,10,20)")
    s.add_argument("--loss", type=_numbers, default=[0.0, 1.0, 5.0, 10.0, 20.0], help="losses per link [%%], "
                   "comma-separated (default 0,1,5,10,20)")
    s.add_argument("--duration", type=_duration, help="cut each run to S seconds (default: the scenario's)")
    s.add_argument("--compensation", choices=("off", "on", "both"), default="off",
                   help="the delay compensation (el_core.delay) of every agent: off, on, or each cell both ways")
    s.add_argument("--out", help="directory for the runs and netsweep.csv/.json/.png")
    s.set_defaults(func=cmd_netsweep)

def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="el", description="EL leader-tracking network on ROS 2.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_scenario_commands(sub)
    _add_recording_commands(sub)
    _add_run_commands(sub)
    _add_live_commands(sub)
    _add_network_commands(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        project = locate()
        if argv in ([], ["help"]):
            build_parser().print_help()
            return 0
        if argv[:1] == ["help"]:
            argv = [*argv[1:], "--help"]   # scripts/el help COMMAND: that command's options
        if argv[:1] == ["test"]:
            # Everything after 'test' goes to pytest untouched (-x, -k EXPR, ...).
            if not {"-h", "--help"} & set(argv[1:]):
                system_packages.ensure("test", argv[1:])
            return cmd_test(project, argv[1:])
        args = build_parser().parse_args(argv)
        system_packages.ensure(args.command, argv[1:])
        return args.func(project, args)
    except (ScenarioError, DeploymentError, ProjectNotFound, BadEnvironment, RunFileError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # Output piped into head and the like: the reader has all it wanted.
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
