"""The speed of one run: the reference, lockstep, the team-size limit, markers, the models' steps,
and a flame graph of one node.
"""
from __future__ import annotations

import contextlib
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from el_bringup.benchmarks.common import (
    deliveries_per_step,
    generated_scenario,
    paper_scenario,
    run_usage,
    variant_runs,
)
from el_bringup.launcher import RunOptions, launch
from el_bringup.project import locate
from el_core import native
from el_core.follower import gather_held_inputs, leader_sample
from el_core.plant import semi_implicit_euler_step
from el_experiment.reference import make_follower, run_reference
from el_experiment.run_dir import RunDir
from el_experiment.scenario import Scenario, load_scenario, parse_scenario


def _plant_only_baseline(sc) -> float:
    """Seconds for the bare arm steps of the run (no controller, observer or network): the floor."""
    arm = sc.agents[0].model
    q: tuple[float, ...] = (0.0, 0.0)
    dq: tuple[float, ...] = (0.0, 0.0)
    steps = sc.n_steps * sc.substeps
    dt = sc.physics_step_s
    t0 = time.perf_counter()
    for _ in range(steps):
        q, dq = semi_implicit_euler_step(arm, q, dq, (0.0, 0.0), (0.0, 0.0), dt)
    return (time.perf_counter() - t0) * len(sc.agents)


def bench_reference(duration=None) -> float:
    sc = paper_scenario(duration)
    floor = _plant_only_baseline(sc)
    t0 = time.perf_counter()
    run_reference(sc)
    wall = time.perf_counter() - t0
    print(f"reference  paper {sc.duration_s:g} s, {len(sc.agents)} agents, {sc.substeps} physics steps/period: "
          f"{wall:.2f} s wall (target < 30 s), real-time factor {sc.duration_s / wall:.2f}, "
          f"{wall / floor:.2f} x the bare plant steps ({floor:.2f} s)")
    return wall


def bench_lockstep(duration=None) -> None:
    cut = duration or 3.0
    base = paper_scenario()
    cases = [("paper (5 agents)", base.with_duration(cut))]
    for n in (10, 20):
        raw = {k: v for k, v in base.raw.items() if k not in ("agents", "graphs", "name")}
        raw.update(name=f"generated{n}", generate={"agents": n, "seed": 1}, duration_s=cut)
        raw.pop("expect_claims", None)
        cases.append((f"generated ({n} agents)", parse_scenario(raw, f"<generated {n}>")))
    for label, sc in cases:
        t0 = time.perf_counter()
        run_reference(sc)
        ref = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            res = launch(sc, Path(tmp), RunOptions(record=False, quiet=True))
        edges = sum(len(g.edges) for g in sc.topology.sensing + sc.topology.estimate) / len(sc.topology.sensing)
        steady = res.steady_real_time_factor or float("nan")
        per_step = 1.0 / steady * sc.period_s
        print(f"lockstep   {label}: {sc.duration_s:g} s simulated in {res.wall_s:.1f} s wall -> real-time factor "
              f"{sc.duration_s / res.wall_s:.3f} (after a {res.startup_s or float('nan'):.1f} s start-up: "
              f"{steady:.3f}); reference run {ref:.2f} s (lockstep / reference = {res.wall_s / ref:.1f}); "
              f"{edges:.0f} edges per graph pair, {per_step / edges * 1e6:.0f} us wall per step per edge")


def bench_limit(duration=None, sizes=(5, 10, 20)) -> None:
    """The project against its own skeleton: the same processes, topics, QoS, payloads, edges and
    pacing, recorded, with agents that compute nothing (SkeletonCore). Efficiency = project
    steps/s over skeleton steps/s; per run: messages published per step, CPU per agent process per
    step, peak memory per agent process, start-up (launch to t > 0)."""
    cut = duration or 2.0
    base = paper_scenario()
    print(f"limit      lockstep, recorded, {cut:g} s per run; skeleton = the same run with agents that compute "
          "nothing")
    folder = Path(tempfile.mkdtemp(prefix="el-limit-"))
    for n in sizes:
        sc = generated_scenario(base, n, cut, folder)
        row = {}
        runs = variant_runs("limit", sc, [(label, RunOptions(quiet=True, skeleton=skeleton, stall_timeout_s=60))
                                           for label, skeleton in (("skeleton", True), ("project", False))])
        for label, (res, docs) in runs.items():
            steps = sc.n_steps
            agents = [d for name, d in docs.items() if name.startswith("agent_")]
            published = sum(v for name, d in docs.items() if name != "recorder"
                            for v in d.get("published", {}).values())
            row[label] = dict(
                steps_per_s=(res.steady_real_time_factor or float("nan")) / sc.period_s,
                msgs_per_step=published / steps,
                cpu_us_per_step=1e6 * sum(d["usage"]["cpu_s"] for d in agents) / len(agents) / steps,
                rss_mb=max(d["usage"]["max_rss_mb"] for d in agents), startup_s=res.startup_s or float("nan"),
                recorder_cpu_us_per_step=1e6 * docs.get("recorder", {}).get("usage", {}).get("cpu_s", 0.0) / steps)
        sk, pr = row.get("skeleton"), row.get("project")
        if sk and pr:
            print(f"limit      {n:>3} agents: skeleton {sk['steps_per_s']:7.1f} steps/s, project "
                  f"{pr['steps_per_s']:7.1f} steps/s: efficiency {pr['steps_per_s'] / sk['steps_per_s']:.2f} "
                  f"(target >= 0.8); {pr['msgs_per_step']:.1f} published and {deliveries_per_step(sc):.1f} "
                  f"delivered per step; CPU per agent process {sk['cpu_us_per_step']:.0f} us/step skeleton, "
                  f"{pr['cpu_us_per_step']:.0f} us/step project; recorder "
                  f"{pr['recorder_cpu_us_per_step']:.0f} us/step; peak memory per agent {pr['rss_mb']:.0f} MB; "
                  f"start-up {sk['startup_s']:.1f} s / {pr['startup_s']:.1f} s")
    shutil.rmtree(folder, ignore_errors=True)


def bench_markers(duration=None, rounds: int = 2) -> None:
    """The arms' MarkerArrays (30 per simulated second per agent): real-time factor of recorded
    lockstep paper runs with and without them, alternated so that drift hits both alike."""
    sc = paper_scenario(duration or 3.0)
    rates: dict[bool, list[float]] = {True: [], False: []}
    for _ in range(rounds):
        for markers in (True, False):
            with tempfile.TemporaryDirectory() as tmp:
                res = launch(sc, Path(tmp), RunOptions(quiet=True, arm_markers_per_s=30.0 if markers else 0.0))
            rates[markers].append(res.steady_real_time_factor or float("nan"))
    on, off = (sum(rates[m]) / len(rates[m]) for m in (True, False))
    print(f"markers    paper lockstep, recorded, {sc.duration_s:g} s, {rounds} runs each: steady real-time factor "
          f"{on:.3f} with the arms' markers, {off:.3f} without: ratio {on / off:.3f} (target >= 0.95)")


def at_paper_step(path: Path, duration: float) -> Scenario:
    """A shipped scenario at the paper's physics step (10 per period) and gains (which that step
    resolves): the model's cost alone, not that of the designed gains' finer step."""
    sc, paper = load_scenario(path), paper_scenario()
    raw = dict(sc.raw, physics_step_s=paper.physics_step_s, duration_s=duration, controller=paper.raw["controller"])
    return parse_scenario(raw, sc.source, sc.name)


def step_cpu_us(sc: Scenario, aid: int, count: int) -> float:
    """Median CPU time [us] of one step of agent ``aid`` of ``sc``, in this process."""
    core = make_follower(sc, aid)
    samples = {j: leader_sample(0, sc.leader.position(0.0), sc.leader.velocity(0.0)) for j in [0, *sc.agent_ids]}
    held = gather_held_inputs(aid, sc.topology.sensing_edges(0), sc.topology.estimate_edges(0), samples,
                              sc.controller.mu, len(core.q))
    cpus = []
    for _ in range(count):
        c0 = time.thread_time_ns()
        core.step(held)
        cpus.append(time.thread_time_ns() - c0)
    cpus.sort()
    return cpus[len(cpus) // 2] / 1e3


def _shipped_reference_ratio(robots: Path, cut: float) -> None:
    """The reference run of the shipped 7-joint team (its designed gains and physics step, its
    actuators saturating) against the paper's, both cut to ``cut`` simulated seconds; the team
    once more on the Python loop that the compiled step (el_core.native) replaces."""
    team = load_scenario(robots / "seven_joint_team.yaml").with_duration(cut)
    walls = {}
    for label, sc, loop in (("paper", paper_scenario(cut), contextlib.nullcontext),
                            ("compiled", team, contextlib.nullcontext), ("python", team, native.python_loop)):
        with loop():
            t0 = time.perf_counter()
            run_reference(sc)
            walls[label] = time.perf_counter() - t0
    wp, wc, wpy = walls["paper"], walls["compiled"], walls["python"]
    compiled = "compiled" if native.library() is not None else "Python (no C compiler: both loops are Python's)"
    print(f"models     reference run of {cut:g} s: paper {wp:.1f} s ({paper_scenario(cut).substeps} physics steps per "
          f"period), the shipped seven_joint_team {wc:.1f} s ({team.substeps} per period, {compiled} step): "
          f"{wc / wp:.1f} x (target <= 6); on the Python loop {wpy:.1f} s, {wpy / wp:.1f} x: the compiled step "
          f"{wpy / wc:.1f} x faster")


def bench_models(duration=None, rounds: int = 2) -> int:
    """The 6-joint URDF team (scenarios/robots/ur_team.yaml) against the paper's two-link team:
    one agent step (10 physics steps per period), the recorded lockstep real-time factor
    (alternated runs), each agent process's peak memory with pinocchio loaded, and the
    start-up; then the shipped team at its designed physics step."""
    cut = duration or 3.0
    robots = locate().scenarios / "robots"
    paper, ur = paper_scenario(cut), at_paper_step(robots / "ur_team.yaml", cut)
    two, six = step_cpu_us(paper, 1, 2000), step_cpu_us(ur, 2, 1000)
    print(f"models     one agent step, 10 physics steps, CPU p50: two-link arm {two:.1f} us, UR5 (pinocchio's "
          f"model, compiled step) {six:.1f} us: {six / two:.1f} x")
    rows: dict[str, list] = {"paper": [], "ur_team": []}
    for _ in range(rounds):
        for label, sc in (("paper", paper), ("ur_team", ur)):
            with tempfile.TemporaryDirectory() as tmp:
                res = launch(sc, Path(tmp), RunOptions(quiet=True))
                agents = [d for name, d in run_usage(Path(tmp)).items() if name.startswith("agent_")]
            rows[label].append((res.steady_real_time_factor or float("nan"), res.startup_s or float("nan"),
                                max(d["usage"]["max_rss_mb"] for d in agents)))
    mean = {k: [sum(r[j] for r in v) / len(v) for j in range(3)] for k, v in rows.items()}
    (rp, sp, mp), (ru, su, mu) = mean["paper"], mean["ur_team"]
    print(f"models     lockstep, recorded, {cut:g} s, {rounds} runs each: steady real-time factor {rp:.3f} (paper) "
          f"{ru:.3f} (the 6-joint team at the paper's step and gains): ratio {ru / rp:.3f} (target >= 0.5)")
    print(f"models     agent process peak memory {mp:.0f} MB (two-link) {mu:.0f} MB (pinocchio loaded): "
          f"+{mu - mp:.0f} MB; start-up {sp:.1f} s / {su:.1f} s")
    _shipped_reference_ratio(robots, 12.0 if duration is None else duration)
    shipped = load_scenario(robots / "ur_team.yaml").with_duration(min(cut, 0.5))
    with tempfile.TemporaryDirectory() as tmp:
        res = launch(shipped, Path(tmp), RunOptions(quiet=True))
    print(f"models     the shipped ur_team at its designed step ({shipped.physics_step_s:g} s, {shipped.substeps} per "
          f"period): real-time factor {shipped.duration_s / res.wall_s:.4f} over {shipped.duration_s:g} s "
          f"(start-up included)")
    return 0


def _node_pid(run_dir: Path, node: str) -> int | None:
    """The pid of the run's node ``node``, from DIR/run.json (nodes forked by the fork server
    share its command line, so /proc/PID/cmdline cannot tell them apart)."""
    try:
        pid = RunDir(run_dir).read_run_info()["pids"].get(node)
    except (OSError, ValueError, KeyError):
        return None
    return int(pid) if pid else None


def bench_profile(node: str, duration: float | None = None, out: Path | None = None) -> int:
    """A flame graph of one node of a recorded lockstep paper run, sampled by py-spy (without
    pausing it) for the run's steady part; written to runs/profile-<node>-<time>.svg."""
    sc = paper_scenario(duration or 5.0)
    valid = {"recorder", "leader", "topology_manager", *(f"agent_{i}" for i in sc.agent_ids)}
    if node not in valid:
        print(f"error: bench profile: unknown node {node!r} (one of {', '.join(sorted(valid))})", file=sys.stderr)
        return 2
    spy = Path(sys.executable).parent / "py-spy"
    if not spy.exists():
        print("error: bench profile: py-spy is not installed in this environment (requirements.txt has it)",
              file=sys.stderr)
        return 2
    out = out or locate().runs / f"profile-{node}-{time.strftime('%Y%m%d-%H%M%S')}.svg"
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        run = subprocess.Popen([sys.executable, "-m", "el_bringup.cli", "run", sc.source, "--duration",
                                repr(sc.duration_s), "--out", str(run_dir)], stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
        pid, deadline = None, time.monotonic() + 60
        while time.monotonic() < deadline and run.poll() is None:
            pid = pid or _node_pid(run_dir, node)
            if pid and RunDir(run_dir).progress("agent_1").exists():
                break
            time.sleep(0.1)
        if pid is None or run.poll() is not None:
            run.kill()
            print(f"error: bench profile: {node} did not start (the run: {run.communicate()[1].strip()[-300:]})",
                  file=sys.stderr)
            return 1
        # Sample until the node exits: the whole run after start-up.
        spied = subprocess.run([str(spy), "record", "--pid", str(pid), "--nonblocking", "--rate", "200",
                                "--format", "flamegraph", "--output", str(out)], capture_output=True, text=True)
        run.wait()
    if spied.returncode != 0 or not out.exists():
        print(f"error: bench profile: py-spy failed: {(spied.stderr or spied.stdout).strip()[-300:]}", file=sys.stderr)
        return 1
    print(f"profile    {node} of a recorded lockstep paper run of {sc.duration_s:g} s, sampled at 200 Hz by py-spy "
          f"-> {out}")
    return 0
