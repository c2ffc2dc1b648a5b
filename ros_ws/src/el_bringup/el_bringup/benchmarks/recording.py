"""The recording's cost: the bag writer against a reference run, and the Foxglove bridge.
"""
from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path

from el_analysis.report import analyse
from el_bag.bag import SCENARIO_RECORD, BagWriter, qos_dict
from el_bringup.benchmarks.common import free_port, paper_scenario, run_usage
from el_bringup.launcher import RunOptions, launch
from el_experiment.reference import run_reference
from el_experiment.run_dir import RunDir
from el_foxglove.ws_client import watch
from el_msgs_shim import conventions as cv


def write_reference_bag(sc, traj, bag_dir: Path, compression: str = "zstd") -> int:
    """The messages a recorder would write for this run (states, estimates, leader, clock), from the
    reference run's series; returns the message count."""
    bag = BagWriter(bag_dir, compression=compression)
    bag.add_metadata(SCENARIO_RECORD, {"path": sc.source, "yaml": Path(sc.source).read_text(),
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
    sc = paper_scenario(duration)
    t0 = time.perf_counter()
    traj = run_reference(sc)
    ref = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        sizes = {}
        for comp in ("zstd", "none"):
            t0 = time.perf_counter()
            n = write_reference_bag(sc, traj, RunDir(Path(tmp) / comp).bag, comp)
            wall = time.perf_counter() - t0
            sizes[comp] = sum(f.stat().st_size for f in RunDir(Path(tmp) / comp).bag.glob("*.mcap"))
            print(f"recorder   bag writer ({comp}): {n} messages in {wall:.2f} s = {n / wall:,.0f} messages/s "
                  f"(the paper run publishes {n / sc.duration_s:,.0f} per simulated second); "
                  f"{sizes[comp] / sc.duration_s / 1024:.0f} KiB per simulated second")
        print(f"recorder   zstd bag / uncompressed = {sizes['zstd'] / sizes['none']:.2f}")
        t0 = time.perf_counter()
        analyse(Path(tmp) / "zstd")
        wall = time.perf_counter() - t0
        print(f"analysis   {sc.duration_s:g} s paper bag: {wall:.1f} s (target < 15 s), "
              f"{wall / ref:.2f} x the reference run that made the data ({ref:.1f} s)")


def bench_foxglove(duration=None, rounds: int = 3) -> None:
    """The Foxglove bridge with a client subscribed to every channel (el_foxglove.ws_client, in
    a thread of this process): steady real-time factor of recorded lockstep paper runs with and
    without it, alternated so that drift hits both alike."""
    sc = paper_scenario(duration or 3.0)
    rates: dict[bool, list[float]] = {True: [], False: []}
    served: list[int] = []
    cpu: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
    for _ in range(rounds):
        for bridge in (True, False):
            port = free_port()
            got: dict = {}
            viewer = threading.Thread(target=lambda p=port, g=got: g.update(watch(p, 600.0)[1]), daemon=True)
            if bridge:
                viewer.start()
            with tempfile.TemporaryDirectory() as tmp:
                res = launch(sc, Path(tmp), RunOptions(quiet=True, foxglove_port=port if bridge else None))
                usage = {n: d.get("usage", {}).get("cpu_s", 0.0) for n, d in run_usage(Path(tmp)).items()}
            cpu[bridge].append((usage.pop("foxglove_bridge", 0.0), sum(usage.values())))
            if bridge:
                viewer.join(30.0)
                served.append(sum(len(v) for v in got.values()))
            rates[bridge].append(res.steady_real_time_factor or float("nan"))
    on, off = (sum(rates[b]) / len(rates[b]) for b in (True, False))
    bridge_cpu = sum(c[0] for c in cpu[True]) / rounds
    nodes_cpu = {b: sum(c[1] for c in cpu[b]) / rounds for b in (True, False)}
    print(f"foxglove   paper lockstep, recorded, {sc.duration_s:g} s, {rounds} runs each: steady real-time factor "
          f"{on:.3f} with the bridge serving a client ({min(served)}-{max(served)} messages received), {off:.3f} "
          f"without: ratio {on / off:.3f} (target >= 0.95); runs {' '.join(f'{r:.3f}' for r in rates[True])} / "
          f"{' '.join(f'{r:.3f}' for r in rates[False])}; CPU of the bridge {bridge_cpu:.2f} s, of the other nodes "
          f"{nodes_cpu[True]:.1f} s with it and {nodes_cpu[False]:.1f} s without")
