"""scripts/el bench [reference|lockstep|all]: speed, as ratios against a baseline measured in
the same invocation (never in a timed test)."""
from __future__ import annotations

import tempfile
import time
from pathlib import Path


def _plant_only_baseline(sc) -> float:
    """Seconds for the bare arm steps of the run (no controller, observer or network): the floor."""
    from el_agent.plant import semi_implicit_euler_step
    arm = sc.agents[0].arm
    q, dq = (0.0, 0.0), (0.0, 0.0)
    steps = sc.n_steps * sc.substeps
    dt = sc.physics_step_s
    t0 = time.perf_counter()
    for _ in range(steps):
        q, dq = semi_implicit_euler_step(arm, q, dq, (0.0, 0.0), (0.0, 0.0), dt)
    return (time.perf_counter() - t0) * len(sc.agents)


def bench_reference(duration=None) -> float:
    from el_bringup.reference import run_reference
    from el_bringup.cli import _load
    sc = _load("paper", duration)
    floor = _plant_only_baseline(sc)
    t0 = time.perf_counter()
    run_reference(sc)
    wall = time.perf_counter() - t0
    print(f"reference  paper {sc.duration_s:g} s, {len(sc.agents)} agents, {sc.substeps} physics steps/period: "
          f"{wall:.2f} s wall (target < 30 s), real-time factor {sc.duration_s / wall:.2f}, "
          f"{wall / floor:.2f} x the bare plant steps ({floor:.2f} s)")
    return wall


def bench_lockstep(duration=None) -> None:
    from el_bringup.cli import _load
    from el_bringup.launcher import run
    from el_bringup.reference import run_reference
    from el_bringup.scenario import parse_scenario
    cut = duration or 3.0
    base = _load("paper")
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
            res = run(sc, Path(tmp), "lockstep", quiet=True, record=False)
        edges = sum(len(g.edges) for g in sc.topology.sensing + sc.topology.estimate) / len(sc.topology.sensing)
        steady = res.get("steady_real_time_factor", float("nan"))
        per_step = 1.0 / steady * sc.period_s
        print(f"lockstep   {label}: {sc.duration_s:g} s simulated in {res['wall_s']:.1f} s wall -> real-time factor "
              f"{sc.duration_s / res['wall_s']:.3f} (after a {res.get('startup_s', float('nan')):.1f} s start-up: "
              f"{steady:.3f}); reference run {ref:.2f} s (lockstep / reference = {res['wall_s'] / ref:.1f}); "
              f"{edges:.0f} edges per graph pair, {per_step / edges * 1e6:.0f} us wall per step per edge")


def _write_reference_bag(sc, traj, bag_dir: Path, compression: str = "zstd") -> int:
    """The messages a recorder would write for this run (states, estimates, leader, clock), from the
    reference run's series; returns the message count."""
    from el_msgs_shim import conventions as cv
    from el_recorder.bag import BagWriter, qos_dict
    bag = BagWriter(bag_dir, compression=compression)
    bag.add_metadata("el_scenario", {"path": sc.source, "yaml": Path(sc.source).read_text(),
                                     "duration_s": repr(sc.duration_s), "mode": "bench"})
    qos = [qos_dict("reliable", "volatile")]
    ids = [a.agent_id for a in sc.agents]
    bag.add_topic("/el/leader/state", "sensor_msgs/msg/JointState", qos)
    for i in ids:
        bag.add_topic(cv.state_topic(i), "sensor_msgs/msg/JointState", qos)
        bag.add_topic(cv.estimate_topic(i), "sensor_msgs/msg/JointState", qos)
    base = time.time_ns()
    for k in range(traj.t.size):
        t_ns = k * round(sc.period_s * 1e9)
        log = base + t_ns
        bag.write("/el/leader/state", cv.encode_joint_bytes(0, t_ns, traj.q0[k], traj.dq0[k], (0.0, 0.0)), log)
        for c, i in enumerate(ids):
            bag.write(cv.state_topic(i), cv.encode_joint_bytes(i, t_ns, traj.q[k, c], traj.dq[k, c],
                                                               traj.effort[k, c]), log)
            bag.write(cv.estimate_topic(i), cv.encode_joint_bytes(i, t_ns, traj.r_hat[k, c], traj.v_hat[k, c]), log)
        bag.flush_if_due(log)
    bag.close()
    return bag.message_count


def bench_recording(duration=None) -> None:
    """Bag writer throughput, bag bytes per simulated second, and the analysis of a 40 s bag."""
    from el_analysis.report import analyse
    from el_bringup.cli import _load
    from el_bringup.reference import run_reference
    sc = _load("paper", duration)
    t0 = time.perf_counter()
    traj = run_reference(sc)
    ref = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        sizes = {}
        for comp in ("zstd", "none"):
            t0 = time.perf_counter()
            n = _write_reference_bag(sc, traj, Path(tmp) / comp / "bag", comp)
            wall = time.perf_counter() - t0
            sizes[comp] = (Path(tmp) / comp / "bag" / "bag_0.mcap").stat().st_size
            print(f"recorder   bag writer ({comp}): {n} messages in {wall:.2f} s = {n / wall:,.0f} messages/s "
                  f"(the paper run publishes {n / sc.duration_s:,.0f} per simulated second); "
                  f"{sizes[comp] / sc.duration_s / 1024:.0f} KiB per simulated second")
        print(f"recorder   zstd bag / uncompressed = {sizes['zstd'] / sizes['none']:.2f}")
        t0 = time.perf_counter()
        analyse(Path(tmp) / "zstd")
        wall = time.perf_counter() - t0
        print(f"analysis   {sc.duration_s:g} s paper bag: {wall:.1f} s (target < 15 s), "
              f"{wall / ref:.2f} x the reference run that made the data ({ref:.1f} s)")


def main(args) -> int:
    what = args.what
    if what in ("reference", "all"):
        bench_reference(args.duration)
    if what in ("recording", "all"):
        bench_recording(args.duration)
    if what in ("lockstep", "all"):
        bench_lockstep(args.duration)
    return 0
