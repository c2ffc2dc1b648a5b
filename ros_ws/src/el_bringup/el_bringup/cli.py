"""scripts/el: the project's command line (``scripts/el help``)."""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(os.environ.get("EL_ROOT", Path(__file__).resolve().parents[4]))
PAPER_SCENARIOS = ("paper", "paper_mu4", "paper_eps")


def _scenario_path(arg: str) -> Path:
    p = Path(arg)
    if not p.exists() and (ROOT / "scenarios" / f"{arg}.yaml").exists():
        return ROOT / "scenarios" / f"{arg}.yaml"
    return p


def _load(arg: str, duration: float | None = None):
    from el_bringup.scenario import load_scenario
    sc = load_scenario(_scenario_path(arg))
    return sc.with_duration(duration) if duration else sc


def baseline_summary(scenario, run_dir: Path, mode: str):
    """The mu = 1.5 run's summary for claims 4 and 5: a sibling run directory, else a reference run."""
    if scenario.baseline is None:
        return None
    from el_bringup.scenario import load_scenario
    base_path = Path(scenario.source).parent / scenario.baseline
    base = load_scenario(base_path)
    if abs(base.duration_s - scenario.duration_s) > 1e-9:
        base = base.with_duration(scenario.duration_s)
    sibling = run_dir.parent / base.name / "metrics.json"
    if sibling.exists():
        doc = json.loads(sibling.read_text())
        if abs(doc.get("duration_s", -1) - scenario.duration_s) < 1e-9 and "summary" in doc:
            return doc["summary"]
    from el_analysis.metrics import summary
    from el_bringup.reference import run_reference
    print(f"  (computing the baseline {base.name} with the reference run for claims 4/5)", file=sys.stderr)
    return dict(summary(run_reference(base), base), mu=base.controller.mu)


def write_metrics(doc: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(doc, indent=2, allow_nan=True) + "\n")


def print_claims(doc: dict, expect=()) -> None:
    for c in doc["claims"]:
        mark = {True: "PASS", False: "FAIL", None: "n/a (run ends before the claim's window)"}[c["pass"]]
        star = "*" if c["id"] in expect else " "
        print(f"   {star}claim {c['id']}: {mark}  measured {c['measured']:.4g}  {c['text']}")


def cmd_reference(args) -> int:
    from el_analysis.metrics import metrics
    from el_bringup.reference import run_reference
    sc = _load(args.scenario, args.duration)
    out = Path(args.out or ROOT / "runs" / "reference" / sc.name)
    t0 = time.perf_counter()
    traj = run_reference(sc)
    wall = time.perf_counter() - t0
    doc = metrics(traj, sc, "reference", baseline_summary(sc, out, "reference"))
    doc["wall_time_s"] = wall
    doc["real_time_factor"] = sc.duration_s / wall
    write_metrics(doc, out)
    traj.save(out / "samples.npz")
    shutil.copy(sc.source, out / "scenario.yaml")
    print(f"{sc.name}: reference run of {sc.duration_s:g} s in {wall:.1f} s -> {out}/metrics.json")
    print_claims(doc, sc.expect_claims)
    return 0


def cmd_check(args) -> int:
    from el_topology.gain_design import graph_quantities
    sc = _load(args.scenario)
    print(f"{sc.source}: OK: scenario {sc.name!r}, {len(sc.agents)} agents, {sc.duration_s:g} s, "
          f"h = {sc.period_s * 1e3:g} ms, physics {sc.physics_step_s * 1e3:g} ms ({sc.substeps} per period)")
    c = sc.controller
    print(f"  controller mu={c.mu:g} eta={c.eta:g} beta={c.beta:g} "
          f"{'sign (eq:claw_track_sign)' if c.epsilon is None else f'continuous epsilon={c.epsilon:g}'}; "
          f"observer omega1={sc.observer.omega1:g} omega2={sc.observer.omega2:g}")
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


def cmd_gains(args) -> int:
    from el_bringup import gains as gt
    from el_topology.gain_design import GainDesignError
    sc = _load(args.scenario)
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
              f"omega2 = {g.omega2:g}, physics step {doc['designed']['physics_step_s']:g} s -> {doc['designed']['path']}")
        for c in designed.conditions:
            if not c.holds:
                print(f"  still not met with designed gains: {c.text} [{c.label}] {c.note}")
        print(f"  run it: scripts/el run {doc['designed']['path']}   or   scripts/el reference {doc['designed']['path']}")
    return 0


def cmd_test(args) -> int:
    env = dict(os.environ)
    # Paths among the arguments narrow the run (scripts/el test tests/test_dynamics.py); none: every test.
    picked = any(not a.startswith("-") and Path(a.split("::")[0]).exists() for a in args.pytest_args)
    cmd = [sys.executable, "-m", "pytest", *([] if picked else [str(ROOT / "tests")]), "-p", "no:cacheprovider",
           *args.pytest_args]
    rc = subprocess.call(cmd, cwd=ROOT, env=env)
    if rc == 5:
        print("scripts/el test: pytest collected no tests", file=sys.stderr)
        return 1
    return rc


def cmd_demo(args) -> int:
    from el_bringup import demo
    return demo.main(args)


def cmd_analyze(args) -> int:
    from el_analysis.recording import AnalysisError
    from el_analysis.report import analyse, compare
    t0 = time.perf_counter()
    try:
        doc = analyse(Path(args.run_dir), args.scenario)
        print(f"{args.run_dir}: {doc['scenario']} ({doc['mode']}) analysed in {time.perf_counter() - t0:.1f} s "
              f"-> {Path(args.run_dir) / 'report' / 'report.html'}")
        print_claims(doc)
        for p in doc["problems"]:
            print(f"   problem: {p}")
        if args.other:
            cmp = compare(Path(args.run_dir), Path(args.other))
            worst = max(max(v.values()) for v in cmp["max_abs_difference"].values())
            print(f"compared with {args.other}: largest difference of any agent's series {worst:.3g} -> "
                  f"{Path(args.run_dir) / 'report' / ('compare-' + Path(args.other).name + '.md')}")
    except AnalysisError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def cmd_recover(args) -> int:
    from el_recorder.bag import recover
    run_dir = Path(args.run_dir)
    src = next(iter(sorted((run_dir / "bag").glob("*_0.mcap"))), None) if (run_dir / "bag").is_dir() else None
    if src is None:
        print(f"error: no bag file {run_dir}/bag/*_0.mcap", file=sys.stderr)
        return 2
    dst = run_dir / "bag_recovered"
    if dst.exists():
        print(f"error: {dst} exists already", file=sys.stderr)
        return 2
    res = recover(src, dst)
    print(f"recovered {res['messages']} messages from {src} into {dst}"
          + (f"; the file ends with damage: {res['problem']}" if res["problem"] else ""))
    for topic, n in sorted(res["per_topic"].items()):
        print(f"  {topic}: {n}")
    return 0


def cmd_bench(args) -> int:
    from el_bringup import bench
    return bench.main(args)


def cmd_run(args) -> int:
    from el_bringup import launcher
    return launcher.main(args)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="scripts/el", description="EL leader-tracking network on ROS 2.")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("reference", help="run a scenario in one process (the reference run)")
    s.add_argument("scenario")
    s.add_argument("--out")
    s.add_argument("--duration", type=float)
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
    s = sub.add_parser("test", help="run the test suite")
    s.add_argument("pytest_args", nargs=argparse.REMAINDER)
    s.set_defaults(func=cmd_test)
    s = sub.add_parser("demo", help="run the three paper scenarios and print their claims")
    s.add_argument("--out", default=None)
    s.add_argument("--duration", type=float)
    s.add_argument("--mode", choices=("lockstep", "realtime", "reference"), default="lockstep")
    s.set_defaults(func=cmd_demo)
    s = sub.add_parser("bench", help="benchmarks: reference | recording | lockstep | all")
    s.add_argument("what", nargs="?", default="all", choices=("reference", "recording", "lockstep", "all"))
    s.add_argument("--duration", type=float)
    s.set_defaults(func=cmd_bench)
    s = sub.add_parser("analyze", help="metrics, figures and a report from a run's bag (RUN_DIR/report/)")
    s.add_argument("run_dir")
    s.add_argument("other", nargs="?", help="a second run to compare with")
    s.add_argument("--scenario", help="refuse a bag recorded from another scenario (by name)")
    s.set_defaults(func=cmd_analyze)
    s = sub.add_parser("recover", help="rebuild a complete bag from a killed recorder's file")
    s.add_argument("run_dir")
    s.set_defaults(func=cmd_recover)
    s = sub.add_parser("run", help="run a scenario as a distributed ROS 2 system")
    from el_bringup.launcher import add_run_arguments
    add_run_arguments(s)
    s.set_defaults(func=cmd_run)
    return p


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["test"]:
        # Everything after 'test' goes to pytest untouched (-x, -k EXPR, ...).
        return cmd_test(argparse.Namespace(pytest_args=argv[1:]))
    args = build_parser().parse_args(argv)
    from el_bringup.scenario import ScenarioError
    try:
        return args.func(args)
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
