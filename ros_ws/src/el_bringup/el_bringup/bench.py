"""scripts/el bench [reference|lockstep|all]: speed, as ratios against a baseline measured in
the same invocation (never in a timed test)."""
from __future__ import annotations

import json
import math
import multiprocessing
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable
from contextlib import contextmanager, suppress
from pathlib import Path

import numpy as np
import yaml

from el_analysis.recording import read_recording
from el_analysis.report import analyse
from el_bag.bag import SCENARIO_RECORD, BagWriter, qos_dict
from el_bringup.hosts import unavailable_reason
from el_bringup.launcher import LaunchError, RunOptions, launch
from el_bringup.machines import emulated_machines
from el_bringup.nodes import node_names, node_specs
from el_bringup.processes import FASTDDS_NS, DomainLease, profile_without_shared_memory, ros_env
from el_bringup.project import locate
from el_core.clock import CLOCK_OFFSET_ENV
from el_core.follower import gather_held_inputs, leader_sample
from el_core.graphs import segments
from el_core.plant import semi_implicit_euler_step
from el_experiment.deployment import spread
from el_experiment.reference import make_follower, run_reference
from el_experiment.run_dir import RunDir
from el_experiment.runfile import new_run_file, read_run_file, write_run_file
from el_experiment.scenario import Scenario, load_scenario, parse_scenario
from el_foxglove.ws_client import watch
from el_msgs_shim import conventions as cv
from el_msgs_shim.starts import new_start_id, start_key


def _paper(duration: float | None = None) -> Scenario:
    sc = load_scenario(locate().scenarios / "paper.yaml")
    return sc.with_duration(duration) if duration else sc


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
    sc = _paper(duration)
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
    base = _paper()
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


def _generated(base: Scenario, n: int, duration: float, folder: Path) -> Scenario:
    """paper.yaml with ``generate: {agents: n, seed: 1}``, written to ``folder`` (the recorder
    stores the scenario's file in the bag)."""
    if n == len(base.agents):
        return base.with_duration(duration)
    raw = {k: v for k, v in base.raw.items() if k not in ("agents", "graphs", "name")}
    raw.update(name=f"generated{n}", generate={"agents": n, "seed": 1}, duration_s=duration)
    raw.pop("expect_claims", None)
    path = folder / f"generated{n}.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return load_scenario(path)


def _usage(out: Path) -> dict:
    """Per node of a finished run: its report's published counts, CPU time and peak memory."""
    docs = {}
    for p in RunDir(out).reports.glob("*.json"):
        with suppress(OSError, ValueError):
            docs[p.stem] = json.loads(p.read_text())
    return docs


def deliveries_per_step(sc: Scenario) -> float:
    """Messages delivered per lockstep step, on average over the run: each agent's state and
    estimate to the readers of every sample (the leader reads the states, the recorder both) and
    to the neighbours with an edge in force (their subscriptions follow the topology), the
    leader's sample to every agent and the recorder, /clock (every few steps) to the topology manager and the
    recorder. The history a new subscription receives once per switch is left out."""
    fixed = 0
    for spec in node_specs(sc, "lockstep", Path("."), True):
        p = spec.params
        if spec.name.startswith("agent_"):
            fixed += p["expected_state_subscribers"] + p["expected_estimate_subscribers"]
        elif spec.name == "leader":
            fixed += p["expected_subscribers"] + p["expected_clock_subscribers"] / p["clock_every_steps"]
    end_ns = sc.n_steps * sc.period_ns
    edges = 0.0
    for seg in segments(sc.topology, end_ns):
        until = end_ns if seg.until_ns < 0 else min(seg.until_ns, end_ns)
        n = sum(1 for e in seg.sensing + seg.estimate if e.source != 0)
        edges += n * (until - seg.from_ns) / end_ns
    return fixed + edges


def _variant_runs(tag: str, sc: Scenario, variants, env: dict | None = None) -> dict:
    """Run ``sc`` once per (label, RunOptions) of ``variants``, each in a directory of its own:
    label -> (its LaunchSummary, its nodes' reports); a failed run is printed and left out."""
    done = {}
    for label, options in variants:
        with tempfile.TemporaryDirectory() as tmp, _environment(env or {}):
            try:
                res = launch(sc, Path(tmp), options)
            except LaunchError as exc:
                print(f"{tag:<10} {len(sc.agents)} agents, {label}: failed: {str(exc).splitlines()[0]}")
                continue
            done[label] = (res, _usage(Path(tmp)))
    return done


def bench_limit(duration=None, sizes=(5, 10, 20)) -> None:
    """The project against its own skeleton: the same processes, topics, QoS, payloads, edges and
    pacing, recorded, with agents that compute nothing (SkeletonCore). Efficiency = project
    steps/s over skeleton steps/s; per run: messages published per step, CPU per agent process per
    step, peak memory per agent process, start-up (launch to t > 0)."""
    cut = duration or 2.0
    base = _paper()
    print(f"limit      lockstep, recorded, {cut:g} s per run; skeleton = the same run with agents that compute "
          "nothing")
    folder = Path(tempfile.mkdtemp(prefix="el-limit-"))
    for n in sizes:
        sc = _generated(base, n, cut, folder)
        row = {}
        runs = _variant_runs("limit", sc, [(label, RunOptions(quiet=True, skeleton=skeleton, stall_timeout_s=60))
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
    sc = _paper(duration)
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


def bench_markers(duration=None, rounds: int = 2) -> None:
    """The arms' MarkerArrays (30 per simulated second per agent): real-time factor of recorded
    lockstep paper runs with and without them, alternated so that drift hits both alike."""
    sc = _paper(duration or 3.0)
    rates: dict[bool, list[float]] = {True: [], False: []}
    for _ in range(rounds):
        for markers in (True, False):
            with tempfile.TemporaryDirectory() as tmp:
                res = launch(sc, Path(tmp), RunOptions(quiet=True, arm_markers_per_s=30.0 if markers else 0.0))
            rates[markers].append(res.steady_real_time_factor or float("nan"))
    on, off = (sum(rates[m]) / len(rates[m]) for m in (True, False))
    print(f"markers    paper lockstep, recorded, {sc.duration_s:g} s, {rounds} runs each: steady real-time factor "
          f"{on:.3f} with the arms' markers, {off:.3f} without: ratio {on / off:.3f} (target >= 0.95)")


def _launch_and_report(sc: Scenario, out: str, authenticate: bool, conn) -> None:
    """In a process of its own (its main thread installs the launcher's signal handlers): one
    quiet run; sends back its steady real-time factor and all its nodes' CPU [s]."""
    try:
        res = launch(sc, Path(out), RunOptions(quiet=True, authenticate=authenticate))
        cpu = sum(d.get("usage", {}).get("cpu_s", 0.0) for d in _usage(Path(out)).values())
        conn.send((res.steady_real_time_factor or float("nan"), cpu))
    except LaunchError as exc:
        conn.send((float("nan"), float("nan")))
        print(f"auth       a run failed: {str(exc).splitlines()[0]}")


def _side_by_side(sc: Scenario, keyed: tuple[bool, bool]) -> list[tuple[float, float]]:
    """Two runs at the same time, each on a domain of its own, the first with the run's key when
    ``keyed[0]``, the second when ``keyed[1]``: whatever the machine does meanwhile, it does to
    both, so their ratio is free of the drift between runs that sequential runs suffer. In
    start order: (steady real-time factor, all nodes' CPU [s]) of each."""
    ctx = multiprocessing.get_context("spawn")
    started = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, auth in enumerate(keyed):
            mine, theirs = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_launch_and_report, args=(sc, str(Path(tmp) / str(i)), auth, theirs))
            proc.start()
            started.append((proc, mine))
        got = [mine.recv() if mine.poll(600) else (float("nan"), float("nan")) for _, mine in started]
        for proc, _ in started:
            proc.join(60)
    return got


def _geomean(xs: list[float]) -> float:
    finite = [x for x in xs if math.isfinite(x) and x > 0]
    return math.exp(sum(map(math.log, finite)) / len(finite)) if finite else float("nan")


def _ratios(xs: list[float]) -> str:
    return " ".join(f"{x:.3f}" for x in xs) + f", geometric mean {_geomean(xs):.3f}"


def bench_auth(duration=None, rounds: int = 4) -> None:
    """Writer authentication (el_msgs_shim.auth): recorded lockstep paper runs with the run's key
    (every sample, start, progress and gain change tagged and checked by every reader, the
    recorder included) and without it.

    Single runs of this 2-core machine spread by more than the cost, so three designs, each
    balanced: sequential runs in the order keyed, unkeyed, unkeyed, keyed (a steady drift hits
    both alike), each pair of neighbours a ratio; pairs side by side, each variant starting
    first in half of them (the first one started gets the machine to itself for a moment); and
    the same pairs with no key in either (A/A), whose spread around 1 is the method's own noise.
    The steady real-time factor is the speed; the CPU is all nodes' (reports' ``usage``)."""
    sc = _paper(duration or 4.0)
    pairs = max(2, rounds + rounds % 2)
    order = [True, False, False, True] * (pairs // 2)
    rates = []
    for keyed in order:
        with tempfile.TemporaryDirectory() as tmp:
            res = launch(sc, Path(tmp), RunOptions(quiet=True, authenticate=keyed))
        rates.append(res.steady_real_time_factor or float("nan"))
    seq = [(a if k else b) / (b if k else a) for (k, a), b in zip(zip(order[::2], rates[::2]), rates[1::2])]
    print(f"auth       paper lockstep, recorded, {sc.duration_s:g} s, one after the other, {pairs} pairs: steady "
          f"real-time factor keyed/unkeyed {_ratios(seq)} (target >= 0.95)")
    speed, cpu = [], []
    for i in range(pairs):
        first_keyed = i % 2 == 0
        a, b = _side_by_side(sc, (first_keyed, not first_keyed))
        (on, off) = (a, b) if first_keyed else (b, a)
        speed.append(on[0] / off[0])
        cpu.append(off[1] / on[1])
    print(f"auth       the same, {pairs} pairs side by side: speed keyed/unkeyed {_ratios(speed)} (target >= 0.95); "
          f"all nodes' CPU unkeyed/keyed {_ratios(cpu)}")
    null = [_side_by_side(sc, (False, False)) for _ in range(pairs)]
    print(f"auth       A/A, {pairs} pairs side by side, no key in either: speed second/first "
          f"{_ratios([b[0] / a[0] for a, b in null])}; CPU first/second {_ratios([a[1] / b[1] for a, b in null])}")
    bench_start_binding()


def _quiet_run(sc: Scenario, out: str) -> None:
    with suppress(LaunchError):
        launch(sc, Path(out), RunOptions(quiet=True, stall_timeout_s=600))


def _timed(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, capture_output=True, timeout=120, check=True)
    return time.perf_counter() - t0


def bench_start_binding(rounds: int = 3) -> None:
    """What binding the tags to one start (el_msgs_shim.starts) costs. Per message nothing: the
    MAC is the same, under the start's key instead of the run file's. Once a start: the key's
    derivation; once per launcher without the leader: the question to the leader, timed against
    a bare rclpy process that makes a node and leaves (the floor of any process that asks)."""
    run_key, start = "ab" * 32, new_start_id()
    n = 20000
    t0 = time.perf_counter()
    for _ in range(n):
        start_key(run_key, start)
    derive_us = (time.perf_counter() - t0) / n * 1e6
    ctx = multiprocessing.get_context("spawn")
    with tempfile.TemporaryDirectory() as tmp:
        proc = ctx.Process(target=_quiet_run, args=(_paper(60.0), tmp))
        proc.start()
        try:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not RunDir(tmp).run_info.exists():
                time.sleep(0.1)
            info = RunDir(tmp).read_run_info()
            env = ros_env(info["domain_id"], Path(info["fastdds_profile"]))
            env[cv.RUN_KEY_ENV] = read_run_file(Path(info["run_file"])).key
            bare = [sys.executable, "-c", "import rclpy; rclpy.init(); n = rclpy.create_node('bench_bare'); "
                                          "n.destroy_node(); rclpy.shutdown()"]
            ask = [sys.executable, "-m", "el_msgs_shim.start_rendezvous", "60"]
            floor, asked = [], []
            for _ in range(rounds):
                floor.append(_timed(bare, env))
                asked.append(_timed(ask, env))
        finally:
            proc.terminate()
            proc.join(60)
    print(f"auth       binding to a start: per message none (the same MAC under the start's key); "
          f"the start's key derived once in {derive_us:.1f} us; a launcher without the leader asks it once: "
          f"{statistics.median(asked):.2f} s against {statistics.median(floor):.2f} s for a bare rclpy process, "
          f"ratio {statistics.median(asked) / statistics.median(floor):.2f} (medians of {rounds})")


def bench_foxglove(duration=None, rounds: int = 3) -> None:
    """The Foxglove bridge with a client subscribed to every channel (el_foxglove.ws_client, in
    a thread of this process): steady real-time factor of recorded lockstep paper runs with and
    without it, alternated so that drift hits both alike."""
    sc = _paper(duration or 3.0)
    rates: dict[bool, list[float]] = {True: [], False: []}
    served: list[int] = []
    cpu: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
    for _ in range(rounds):
        for bridge in (True, False):
            port = _free_port()
            got: dict = {}
            viewer = threading.Thread(target=lambda p=port, g=got: g.update(watch(p, 600.0)[1]), daemon=True)
            if bridge:
                viewer.start()
            with tempfile.TemporaryDirectory() as tmp:
                res = launch(sc, Path(tmp), RunOptions(quiet=True, foxglove_port=port if bridge else None))
                usage = {n: d.get("usage", {}).get("cpu_s", 0.0) for n, d in _usage(Path(tmp)).items()}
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


THREE_MACHINES = {"m1": "recorder,leader,topology_manager", "m2": "agent_1,agent_2", "m3": "agent_3,agent_4,agent_5"}


def _timeline_speed(run_dir: Path) -> tuple[float | None, float | None]:
    """(start-up [s]: launch to t > 0, steady real-time factor after it) from DIR/timeline.json."""
    try:
        moved = [p for p in json.loads(RunDir(run_dir).timeline.read_text())["progress"] if p[1] and p[1] > 0]
    except (OSError, ValueError, KeyError):
        return None, None
    if len(moved) < 2:
        return None, None
    (w0, s0), (w1, s1) = moved[0], moved[-1]
    return w0, (s1 - s0) / (w1 - w0) if w1 > w0 else None


def bench_machines(duration=None, rounds: int = 2) -> int:
    """Recorded lockstep paper runs on this one machine, on it again over UDP loopback only (no
    shared memory, the transport machines have between them), and split over three emulated
    machines (el_bringup.machines: recorder, leader and topology manager on one, the agents on
    two, UDP over their links, each with its own launcher), alternated: steady real-time factor
    and start-up of each, and the split run's ratios to both one-machine runs."""
    why = unavailable_reason(impaired=False)
    if why:
        print(f"machines   skipped: {why}")
        return 0
    sc = _paper(duration or 4.0)
    kinds = ("one machine", "one machine, UDP only", "3 machines")
    got: dict[str, list[tuple[float, float]]] = {k: [] for k in kinds}
    folder = Path(tempfile.mkdtemp(prefix="el-bench-machines-"))
    udp = profile_without_shared_memory(locate().fastdds_profile(), folder / "udp.xml")
    try:
        for _ in range(rounds):
            for kind, profile in (("one machine", None), ("one machine, UDP only", udp)):
                with tempfile.TemporaryDirectory() as tmp:
                    res = launch(sc, Path(tmp), RunOptions(quiet=True, fastdds_profile=profile))
                    got[kind].append((res.startup_s or math.nan, res.steady_real_time_factor or math.nan))
            split = _split_run(sc)
            if split is None:
                return 1
            got["3 machines"].append(split)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    med = {k: (statistics.median(x[0] for x in v), statistics.median(x[1] for x in v)) for k, v in got.items()}
    (s1, r1), (_su, ru), (s3, r3) = (med[k] for k in kinds)
    print(f"machines   paper lockstep, recorded, {sc.duration_s:g} s, {rounds} runs each: steady real-time factor "
          f"{r1:.3f} on one machine, {ru:.3f} on one machine over UDP only, {r3:.3f} split over 3 machines")
    print(f"machines   split against one machine: {r3 / r1:.3f}; against one machine over UDP only: {r3 / ru:.3f} "
          f"(target >= 0.80); start-up {s1:.2f} s against {s3:.2f} s: {s3 - s1:+.2f} s (target <= +2 s)")
    return 0


def _split_run(sc: Scenario) -> tuple[float, float] | None:
    """One run of ``sc`` over THREE_MACHINES: (start-up [s], steady real-time factor), from
    the agents' machines; None (and why, printed) when it failed."""
    lease = DomainLease()
    base = Path(tempfile.mkdtemp(prefix="el-bench-machines-", dir="/var/tmp"))
    try:
        write_run_file(new_run_file(sc, lease.domain_id, "lockstep", sc.duration_s), base / "lab.run")
        with emulated_machines(lease.domain_id, base, THREE_MACHINES,
                               dict.fromkeys(THREE_MACHINES, base / "lab.run")) as ms:
            codes = [m.proc.wait(timeout=600) if m.proc is not None else None for m in ms]
        if codes != [0, 0, 0]:
            print(f"machines   a split run failed: exit codes {codes}; {ms[0].output()[-500:]}")
            return None
        speeds = [_timeline_speed(m.run) for m in ms[1:]]
        return max(s[0] or math.nan for s in speeds), min(s[1] or math.nan for s in speeds)
    finally:
        lease.release()
        shutil.rmtree(base, ignore_errors=True)


TWO_MACHINES = {"m1": "recorder,leader,topology_manager", "m2": "agent_1,agent_2,agent_3,agent_4,agent_5"}
CLOCK_OFFSETS_MS = (0.0, 2.0, 10.0, 25.0, 50.0, -25.0)


def _clock_run(sc: Scenario, offset_ms: float) -> dict:
    """One realtime run over two emulated machines, the agents' clock set ``offset_ms`` ahead
    of the leader's (el_core.clock): each launcher's estimate, and what the offset did."""
    lease = DomainLease()
    base = Path(tempfile.mkdtemp(prefix="el-bench-clock-", dir="/var/tmp"))
    try:
        write_run_file(new_run_file(sc, lease.domain_id, "realtime", sc.duration_s), base / "lab.run")
        env = {"m2": {CLOCK_OFFSET_ENV: str(round(offset_ms * 1e6))}}
        with emulated_machines(lease.domain_id, base, TWO_MACHINES, dict.fromkeys(TWO_MACHINES, base / "lab.run"),
                               env=env) as ms:
            codes = [m.proc.wait(timeout=600) if m.proc is not None else None for m in ms]
        if codes != [0, 0]:
            return {"error": f"exit codes {codes}: {ms[1].output()[-300:]}"}
        est = [RunDir(m.run).read_run_info().get("clock_offset_ms", math.nan) for m in ms]
        traj = read_recording(ms[0].run).traj
        last = traj.t >= 0.75 * sc.duration_s
        track = np.nanmax(np.linalg.norm(traj.q[last] - traj.q0[last][:, None, :], axis=2))
        reports = [json.loads(RunDir(ms[1].run).report(f"agent_{i}").read_text())["realtime"]
                   for i in sc.agent_ids]
        missing = sum(r["missing_data_steps"] for r in reports) / (len(reports) * sc.n_steps)
        return {"estimate_ms": est, "tracking": float(track), "missing": missing}
    finally:
        lease.release()
        shutil.rmtree(base, ignore_errors=True)


def bench_clock(duration=None) -> int:
    """What a clock offset between machines does to a realtime run (paper_200hz over two emulated
    machines, the agents' clock ahead of the leader's by each offset, el_core.clock's injection):
    each launcher's estimate of it, the agents' steps without a fresh sample on an edge in force,
    and the largest tracking error ||q_i - q_0|| over the last quarter of the run, against no offset."""
    why = unavailable_reason(impaired=False)
    if why:
        print(f"clock      skipped: {why}")
        return 0
    sc = load_scenario(locate().scenarios / "paper_200hz.yaml").with_duration(duration or 8.0)
    base = None
    for offset in CLOCK_OFFSETS_MS:
        got = _clock_run(sc, offset)
        if "error" in got:
            print(f"clock      offset {offset:+g} ms: the run failed: {got['error']}")
            return 1
        base = base or got["tracking"]
        m1, m2 = got["estimate_ms"]
        print(f"clock      agents' machine {offset:+6.1f} ms ahead: estimated {m2:+7.3f} ms there, {m1:+6.3f} ms on "
              f"the leader's; steps missing a sample {100 * got['missing']:5.1f} %; tracking error, last quarter, "
              f"{got['tracking']:.2e} rad ({got['tracking'] / base:.2f} x no offset)")
    return 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bench_deploy(duration=None, rounds: int = 2) -> int:
    """Recorded lockstep paper runs on one host (loopback and shared memory) and on 6 hosts (the
    control host and one per agent, UDP over veths, no impairment), alternated: steady real-time
    factor, its ratio, and start-up (launch to t > 0) of each."""
    why = unavailable_reason()
    if why:
        print(f"deploy     skipped: {why}")
        return 0
    sc = _paper(duration or 3.0)
    nodes, agents = node_names(sc, record=True)
    six = spread(len(agents), nodes, agents)
    got: dict[str, list[tuple[float, float]]] = {"one host": [], "6 hosts": []}
    for _ in range(rounds):
        for label, dep in (("one host", None), ("6 hosts", six)):
            with tempfile.TemporaryDirectory() as tmp:
                res = launch(sc, Path(tmp), RunOptions(quiet=True, deployment=dep))
            got[label].append((res.steady_real_time_factor or float("nan"), res.startup_s or float("nan")))
    mean = {k: (sum(r for r, _ in v) / len(v), sum(s for _, s in v) / len(v)) for k, v in got.items()}
    (r1, s1), (r6, s6) = mean["one host"], mean["6 hosts"]
    print(f"deploy     paper lockstep, recorded, {sc.duration_s:g} s, {rounds} runs each: steady real-time factor "
          f"{r1:.3f} on one host, {r6:.3f} on 6 hosts: ratio {r6 / r1:.2f} (target >= 0.5); start-up "
          f"{s1:.1f} s on one host, {s6:.1f} s on 6 hosts")
    return 0


REALTIME_RATES_HZ = (200, 250, 400, 500, 1000)   # periods on the 0.1 ms physics grid
TICKS_HELD = 0.99   # a rate holds when every agent ran this share of its ticks...
# ...and its p99 lateness (step run after t_(k+1)) stayed under one period


def realtime_row(rate_hz: float, reports: dict) -> dict:
    """Of one realtime run's agent reports: the worst agent's share of the ticks asked and p99
    lateness [ms], and whether the rate held (every agent >= TICKS_HELD of its ticks, p99 under
    one period)."""
    period_ms = 1e3 / rate_hz
    rts = [r.get("realtime") or {} for r in reports.values()]
    if not rts or not all(rts):
        return {"rate_hz": rate_hz, "ticks": 0.0, "p99_ms": float("inf"), "held": False}
    ticks = min(rt["achieved_rate_hz"] / rt["asked_rate_hz"] for rt in rts)
    p99 = max(rt["lateness_p99_ms"] for rt in rts)
    return {"rate_hz": rate_hz, "ticks": ticks, "p99_ms": p99, "held": ticks >= TICKS_HELD and p99 < period_ms}


def bench_realtime(duration=None, rates=REALTIME_RATES_HZ) -> int:
    """Realtime runs of the 5 paper agents (recorded) at rising communication rates: the
    highest rate at which every agent runs at least 99 % of its ticks with p99 lateness under
    one period. Beside each, the skeleton (the same nodes, topics and ticks, agents computing
    nothing): a rate the skeleton does not hold is beyond what the middleware delivers here,
    whatever the agents compute. The first rate's project run is the baseline of the ratios."""
    cut = duration or 5.0
    base = _paper()
    folder = Path(tempfile.mkdtemp(prefix="el-realtime-"))
    rows: dict[str, list[dict]] = {"skeleton": [], "project": []}
    first: dict | None = None
    for rate in rates:
        raw = dict(base.raw, name=f"paper_{rate}hz", communication_period_s=1.0 / rate, duration_s=cut)
        raw.pop("expect_claims", None)
        path = folder / f"paper_{rate}hz.yaml"
        path.write_text(yaml.safe_dump(raw, sort_keys=False))
        sc = load_scenario(path)
        runs = _variant_runs("realtime", sc, [(label, RunOptions(mode="realtime", quiet=True, skeleton=skeleton))
                                              for label, skeleton in (("skeleton", True), ("project", False))])
        for label in ("skeleton", "project"):
            if label not in runs:
                continue
            reports = {n: d for n, d in runs[label][1].items() if n.startswith("agent_")}
            row = realtime_row(rate, reports)
            rows[label].append(row)
            if label == "project" and first is None:
                first = row
            ratio = f"; ticks {row['ticks'] / first['ticks']:.3f} x the project's {first['rate_hz']} Hz run" \
                if first and first["ticks"] > 0 else ""
            print(f"realtime   {rate:>5} Hz {label:<8}: worst agent ran {100 * row['ticks']:.1f} % of its ticks, "
                  f"p99 lateness {row['p99_ms']:.2f} ms (period {1e3 / rate:.2f} ms): "
                  f"{'held' if row['held'] else 'not held'}{ratio}")
    shutil.rmtree(folder, ignore_errors=True)
    for label in ("skeleton", "project"):
        held = [r["rate_hz"] for r in rows[label] if r["held"]]
        print(f"realtime   highest rate held by the {label} (>= {100 * TICKS_HELD:g} % of ticks, p99 lateness < one "
              f"period): {max(held) if held else 'none'} Hz (target 500 Hz)")
    return 0


SCALE_SIZES = (5, 20, 50)


def bench_scale(duration=None, sizes=SCALE_SIZES) -> int:
    """Recorded lockstep runs of generated scenarios of each size, then the analysis of each
    bag: start-up, steady real-time factor, wall per step per edge, total peak memory of the
    nodes, bag size and analysis time; ratios against the smallest size."""
    cut = duration or 10.0
    base = _paper()
    folder = Path(tempfile.mkdtemp(prefix="el-scale-"))
    first = None
    for n in sizes:
        sc = _generated(base, n, cut, folder)
        out = folder / f"run{n}"
        try:
            # 50 agents take about a minute to discover each other on 2 cores.
            res = launch(sc, out, RunOptions(quiet=True, stall_timeout_s=300))
        except LaunchError as exc:
            print(f"scale      {n:>3} agents: failed: {str(exc).splitlines()[0]}")
            continue
        docs = _usage(out)
        memory_mb = sum(d.get("usage", {}).get("max_rss_mb", 0.0) for d in docs.values())
        bag_mb = sum(f.stat().st_size for f in RunDir(out).bag.glob("*.mcap")) / 2 ** 20
        t0 = time.perf_counter()
        try:
            analyse(out)
            analysis = time.perf_counter() - t0
        except (ValueError, OSError) as exc:  # reported; the next size still runs
            print(f"scale      {n:>3} agents: analysis failed: {exc}")
            analysis = float("nan")
        steady = res.steady_real_time_factor or float("nan")
        edges = deliveries_per_step(sc)
        row = dict(steady=steady, startup=res.startup_s or float("nan"), memory=memory_mb, analysis=analysis,
                   per_delivery_us=1e6 * sc.period_s / steady / edges)
        first = first or row
        print(f"scale      {n:>3} agents, {cut:g} s: start-up {row['startup']:.1f} s, real-time factor "
              f"{sc.duration_s / res.wall_s:.3f} ({steady:.3f} steady), {edges:.0f} deliveries per step, "
              f"{row['per_delivery_us']:.0f} us wall per delivery "
              f"({row['per_delivery_us'] / first['per_delivery_us']:.2f} "
              f"x the {sizes[0]}-agent run's), nodes' peak memory {memory_mb / 1024:.2f} GiB in all, bag "
              f"{bag_mb:.1f} MiB, analysis {analysis:.1f} s")
        shutil.rmtree(out, ignore_errors=True)
    shutil.rmtree(folder, ignore_errors=True)
    return 0


STARTUP_SIZES = (5, 20)


def bench_startup(duration=None, sizes=STARTUP_SIZES) -> int:
    """Start-up (launch to t > 0) of recorded lockstep runs, each node with its own interpreter
    against nodes forked from the fork server, per size; also the nodes' CPU time up to the end of
    the (short) run, which is mostly start-up."""
    cut = duration or 0.5
    base = _paper()
    folder = Path(tempfile.mkdtemp(prefix="el-startup-"))
    for n in sizes:
        sc = _generated(base, n, cut, folder)
        runs = _variant_runs("startup", sc, [(label, RunOptions(quiet=True, forkserver=fork, stall_timeout_s=120))
                                             for label, fork in (("exec", False), ("fork", True))])
        row = {label: (res.startup_s or float("nan"), sum(d.get("usage", {}).get("cpu_s", 0.0) for d in docs.values()))
               for label, (res, docs) in runs.items()}
        if len(row) == 2:
            (se, ce), (sf, cf) = row["exec"], row["fork"]
            print(f"startup    {n:>3} agents ({n + 3} nodes): own interpreter each {se:.2f} s, forked {sf:.2f} s: "
                  f"{sf / se:.2f} x (target < 5 s at 20 agents); nodes' CPU for a {cut:g} s run {ce:.1f} s against "
                  f"{cf:.1f} s")
    shutil.rmtree(folder, ignore_errors=True)
    return 0


def _profile_variant(dest: Path, shm: dict) -> Path:
    """config/fastdds.xml with the shared-memory transport's settings ``shm`` (Fast DDS's
    ``segment_size``, ``port_queue_capacity``, ...) written to ``dest``."""
    ET.register_namespace("", FASTDDS_NS)
    tree = ET.parse(locate().fastdds_profile())
    q = lambda tag: f"{{{FASTDDS_NS}}}{tag}"  # noqa: E731
    for d in tree.iter(q("transport_descriptor")):
        if (d.findtext(q("type")) or "").strip() == "SHM":
            for key, value in shm.items():
                ET.SubElement(d, q(key)).text = str(value)
    tree.write(dest, encoding="UTF-8", xml_declaration=True)
    return dest


@contextmanager
def _environment(extra: dict):
    """os.environ with ``extra`` for the nodes a launch starts (ros_env copies it), then as before."""
    old = {k: os.environ.get(k) for k in extra}
    os.environ.update(extra)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def bench_transport(duration=None) -> int:
    """The recorded lockstep paper run under Fast DDS transport settings, each against the
    project's own (shared memory + UDP loopback, synchronous publication) run in the same
    invocation, before and after the others: steady steps per second and their ratio."""
    cut = duration or 3.0
    sc = _paper(cut)
    folder = Path(tempfile.mkdtemp(prefix="el-transport-"))
    variants = [
        ("project (SHM + UDP loopback)", None, {}),
        ("UDP loopback only", profile_without_shared_memory(locate().fastdds_profile(), folder / "udp.xml"), {}),
        ("SHM segment 2 MiB, port queue 2048",
         _profile_variant(folder / "shm_large.xml", {"segment_size": 2 * 2 ** 20, "port_queue_capacity": 2048}), {}),
        ("SHM segment 128 KiB", _profile_variant(folder / "shm_small.xml", {"segment_size": 128 * 1024}), {}),
        ("asynchronous publication", None, {"RMW_FASTRTPS_PUBLICATION_MODE": "ASYNCHRONOUS"}),
        ("project again", None, {}),
    ]
    base = None
    print(f"transport  recorded lockstep paper run of {cut:g} s, steady steps/s against the project's settings")
    for label, profile, env in variants:
        runs = _variant_runs("transport", sc, [(label, RunOptions(quiet=True, fastdds_profile=profile,
                                                                  stall_timeout_s=60))], env)
        if label not in runs:
            continue
        rate = (runs[label][0].steady_real_time_factor or float("nan")) / sc.period_s
        base = base or rate
        print(f"transport  {label:<36} {rate:7.1f} steps/s  {rate / base:5.2f} x  (RTF {rate * sc.period_s:.3f})")
    shutil.rmtree(folder, ignore_errors=True)
    return 0


PUBLISH_GAP_S = 0.5e-3   # of the order of a node's idle waits between messages in a lockstep run
PUBLISH_CASES = (
    ("no reader, back to back", 0, "none"),
    ("no reader, 0.5 ms sleep between (the publisher idles)", 0, "sleep"),
    ("one reader, back to back (reader kept busy)", 1, "none"),
    ("one reader, 0.5 ms busy-wait between (reader idles)", 1, "spin"),
    ("one reader, 0.5 ms sleep between (both idle: a run's pattern)", 1, "sleep"),
)


def bench_publish(count: int = 3000) -> int:
    """What one publish of an agent's sample (JointState, the samples' QoS, the project's Fast DDS
    profile) costs the publishing process, by whether its reader process and the publisher itself
    were idle before it. The first case (no reader, back to back) is the baseline of the ratios."""
    lease = DomainLease()
    env = ros_env(lease.domain_id, locate().fastdds_profile())
    module = [sys.executable, "-m", "el_bringup.bench_publish"]
    base = None
    print(f"publish    {count} publishes per case, writer and reader each their own process "
          f"(ROS_DOMAIN_ID {lease.domain_id})")
    try:
        for label, readers, gap in PUBLISH_CASES:
            reader_procs = [subprocess.Popen([*module, "reader", "60"], env=env, stdout=subprocess.DEVNULL)
                            for _ in range(readers)]
            try:
                done = subprocess.run([*module, "writer", str(readers), gap, repr(PUBLISH_GAP_S), str(count)], env=env,
                                      capture_output=True, text=True, timeout=120)
            finally:
                for proc in reader_procs:
                    proc.terminate()
                    proc.wait(timeout=30)
            try:
                row = json.loads(done.stdout.strip().splitlines()[-1])
            except (ValueError, IndexError):
                row = {"error": (done.stderr or done.stdout).strip()[-200:] or f"exit code {done.returncode}"}
            if "error" in row:
                print(f"publish    {label}: failed: {row['error']}")
                continue
            base = base or row["wall_p50_us"]
            print(f"publish    {label:<62} wall p50 {row['wall_p50_us']:6.1f} us ({row['wall_p50_us'] / base:4.1f} x), "
                  f"p90 {row['wall_p90_us']:6.1f} us, CPU {row['cpu_mean_us']:6.1f} us")
    finally:
        lease.release()
    # The same contrast without any middleware: one agent's step, pure Python, in this process.
    sc = _paper()
    aid = sc.agent_ids[0]
    core = make_follower(sc, aid)
    samples = {j: leader_sample(0, sc.leader.position(0.0), sc.leader.velocity(0.0)) for j in [0, *sc.agent_ids]}
    held = gather_held_inputs(aid, sc.topology.sensing_edges(0), sc.topology.estimate_edges(0), samples,
                              sc.controller.mu)
    costs = {}
    for gap in ("none", "sleep"):
        cpus = []
        for _ in range(count):
            c0 = time.thread_time_ns()
            core.step(held)
            cpus.append(time.thread_time_ns() - c0)
            if gap == "sleep":
                time.sleep(PUBLISH_GAP_S)
        cpus.sort()
        costs[gap] = cpus[len(cpus) // 2] / 1e3
    print(f"publish    for comparison, one agent step (no middleware): CPU p50 {costs['none']:.1f} us back to back, "
          f"{costs['sleep']:.1f} us after a 0.5 ms sleep ({costs['sleep'] / costs['none']:.1f} x)")
    return 0


def _at_paper_step(path: Path, duration: float) -> Scenario:
    """A shipped scenario at the paper's physics step (10 per period) and gains (which that step
    resolves): the model's cost alone, not that of the designed gains' finer step."""
    sc, paper = load_scenario(path), _paper()
    raw = dict(sc.raw, physics_step_s=paper.physics_step_s, duration_s=duration, controller=paper.raw["controller"])
    return parse_scenario(raw, sc.source, sc.name)


def _step_cpu_us(sc: Scenario, aid: int, count: int) -> float:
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


def bench_models(duration=None, rounds: int = 2) -> int:
    """The 6-joint URDF team (scenarios/robots/ur_team.yaml) against the paper's two-link team:
    one agent step (10 physics steps per period), the recorded lockstep real-time factor
    (alternated runs), each agent process's peak memory with pinocchio loaded, and the
    start-up; then the shipped team at its designed physics step."""
    cut = duration or 3.0
    robots = locate().scenarios / "robots"
    paper, ur = _paper(cut), _at_paper_step(robots / "ur_team.yaml", cut)
    two, six = _step_cpu_us(paper, 1, 2000), _step_cpu_us(ur, 2, 1000)
    print(f"models     one agent step, 10 physics steps, CPU p50: two-link arm {two:.1f} us, UR5 through pinocchio "
          f"{six:.1f} us: {six / two:.1f} x")
    rows: dict[str, list] = {"paper": [], "ur_team": []}
    for _ in range(rounds):
        for label, sc in (("paper", paper), ("ur_team", ur)):
            with tempfile.TemporaryDirectory() as tmp:
                res = launch(sc, Path(tmp), RunOptions(quiet=True))
                agents = [d for name, d in _usage(Path(tmp)).items() if name.startswith("agent_")]
            rows[label].append((res.steady_real_time_factor or float("nan"), res.startup_s or float("nan"),
                                max(d["usage"]["max_rss_mb"] for d in agents)))
    mean = {k: [sum(r[j] for r in v) / len(v) for j in range(3)] for k, v in rows.items()}
    (rp, sp, mp), (ru, su, mu) = mean["paper"], mean["ur_team"]
    print(f"models     lockstep, recorded, {cut:g} s, {rounds} runs each: steady real-time factor {rp:.3f} (paper) "
          f"{ru:.3f} (the 6-joint team at the paper's step and gains): ratio {ru / rp:.3f} (target >= 0.5)")
    print(f"models     agent process peak memory {mp:.0f} MB (two-link) {mu:.0f} MB (pinocchio loaded): "
          f"+{mu - mp:.0f} MB; start-up {sp:.1f} s / {su:.1f} s")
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
    sc = _paper(duration or 5.0)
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


REGISTRY: dict[str, Callable[[float | None], object]] = {
    "reference": bench_reference, "recording": bench_recording, "lockstep": bench_lockstep, "limit": bench_limit,
    "markers": bench_markers, "foxglove": bench_foxglove, "deploy": bench_deploy, "realtime": bench_realtime,
    "scale": bench_scale, "startup": bench_startup, "transport": bench_transport,
    "publish": lambda duration: bench_publish(), "models": bench_models, "auth": bench_auth,
    "machines": bench_machines, "clock": bench_clock,
}
"""The benchmarks ``all`` runs, in this order, each given the ``--duration`` asked for (None: its own)."""
BENCHMARKS = (*REGISTRY, "profile", "all")
"""What ``scripts/el bench`` takes: a benchmark of REGISTRY, ``profile`` (a flame graph of one node), or all."""


def bench(what: str = "all", duration: float | None = None, node: str = "agent_3") -> int:
    """Run the benchmark ``what`` (one of BENCHMARKS); prints its ratios, returns an exit code."""
    if what == "profile":
        return bench_profile(node, duration)
    for name, run in REGISTRY.items():
        if what in (name, "all"):
            run(duration)
    return 0
