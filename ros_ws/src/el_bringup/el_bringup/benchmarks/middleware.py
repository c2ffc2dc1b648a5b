"""The middleware's costs: writer authentication, binding a start, transports, publishing.
"""
from __future__ import annotations

import json
import multiprocessing
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

from el_bringup.benchmarks.common import paper_scenario, quiet_run, ratios, run_usage, timed, variant_runs
from el_bringup.launcher import LaunchError, RunOptions, launch
from el_bringup.project import locate
from el_bringup.supervision.processes import FASTDDS_NS, DomainLease, profile_without_shared_memory, ros_env
from el_core.follower import gather_held_inputs, leader_sample
from el_experiment.reference import make_follower
from el_experiment.run_dir import RunDir
from el_experiment.runfile import read_run_file
from el_experiment.scenario import Scenario
from el_msgs_shim import conventions as cv
from el_msgs_shim.starts import new_start_id, start_key


def _launch_and_report(sc: Scenario, out: str, authenticate: bool, conn) -> None:
    """In a process of its own (its main thread installs the launcher's signal handlers): one
    quiet run; sends back its steady real-time factor and all its nodes' CPU [s]."""
    try:
        res = launch(sc, Path(out), RunOptions(quiet=True, authenticate=authenticate))
        cpu = sum(d.get("usage", {}).get("cpu_s", 0.0) for d in run_usage(Path(out)).values())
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
    sc = paper_scenario(duration or 4.0)
    pairs = max(2, rounds + rounds % 2)
    order = [True, False, False, True] * (pairs // 2)
    rates = []
    for keyed in order:
        with tempfile.TemporaryDirectory() as tmp:
            res = launch(sc, Path(tmp), RunOptions(quiet=True, authenticate=keyed))
        rates.append(res.steady_real_time_factor or float("nan"))
    seq = [(a if k else b) / (b if k else a) for (k, a), b in zip(zip(order[::2], rates[::2]), rates[1::2])]
    print(f"auth       paper lockstep, recorded, {sc.duration_s:g} s, one after the other, {pairs} pairs: steady "
          f"real-time factor keyed/unkeyed {ratios(seq)} (target >= 0.95)")
    speed, cpu = [], []
    for i in range(pairs):
        first_keyed = i % 2 == 0
        a, b = _side_by_side(sc, (first_keyed, not first_keyed))
        (on, off) = (a, b) if first_keyed else (b, a)
        speed.append(on[0] / off[0])
        cpu.append(off[1] / on[1])
    print(f"auth       the same, {pairs} pairs side by side: speed keyed/unkeyed {ratios(speed)} (target >= 0.95); "
          f"all nodes' CPU unkeyed/keyed {ratios(cpu)}")
    null = [_side_by_side(sc, (False, False)) for _ in range(pairs)]
    print(f"auth       A/A, {pairs} pairs side by side, no key in either: speed second/first "
          f"{ratios([b[0] / a[0] for a, b in null])}; CPU first/second {ratios([a[1] / b[1] for a, b in null])}")
    bench_start_binding()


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
        proc = ctx.Process(target=quiet_run, args=(paper_scenario(60.0), tmp))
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
                floor.append(timed(bare, env))
                asked.append(timed(ask, env))
        finally:
            proc.terminate()
            proc.join(60)
    print(f"auth       binding to a start: per message none (the same MAC under the start's key); "
          f"the start's key derived once in {derive_us:.1f} us; a launcher without the leader asks it once: "
          f"{statistics.median(asked):.2f} s against {statistics.median(floor):.2f} s for a bare rclpy process, "
          f"ratio {statistics.median(asked) / statistics.median(floor):.2f} (medians of {rounds})")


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


def bench_transport(duration=None) -> int:
    """The recorded lockstep paper run under Fast DDS transport settings, each against the
    project's own (shared memory + UDP loopback, synchronous publication) run in the same
    invocation, before and after the others: steady steps per second and their ratio."""
    cut = duration or 3.0
    sc = paper_scenario(cut)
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
        runs = variant_runs("transport", sc, [(label, RunOptions(quiet=True, fastdds_profile=profile,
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
    module = [sys.executable, "-m", "el_bringup.benchmarks.publish"]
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
    sc = paper_scenario()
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
