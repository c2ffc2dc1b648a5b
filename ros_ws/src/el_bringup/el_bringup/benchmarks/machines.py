"""Runs over several machines: emulated machines, clock offsets, a deployment's start.
"""
from __future__ import annotations

import json
import math
import shutil
import statistics
import tempfile
from pathlib import Path

import numpy as np

from el_analysis.recording import read_recording
from el_bringup.benchmarks.common import paper_scenario
from el_bringup.deployment.hosts import unavailable_reason
from el_bringup.deployment.machines import emulated_machines
from el_bringup.launcher import RunOptions, launch
from el_bringup.nodes import node_names
from el_bringup.project import locate
from el_bringup.supervision.processes import DomainLease, profile_without_shared_memory
from el_core.clock import CLOCK_OFFSET_ENV
from el_experiment.deployment import spread
from el_experiment.run_dir import RunDir
from el_experiment.runfile import new_run_file, write_run_file
from el_experiment.scenario import Scenario, load_scenario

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


def bench_machines(duration=None, rounds: int = 2) -> int:
    """Recorded lockstep paper runs on this one machine, on it again over UDP loopback only (no
    shared memory, the transport machines have between them), and split over three emulated
    machines (el_bringup.deployment.machines: recorder, leader and topology manager on one, the agents on
    two, UDP over their links, each with its own launcher), alternated: steady real-time factor
    and start-up of each, and the split run's ratios to both one-machine runs."""
    why = unavailable_reason(impaired=False)
    if why:
        print(f"machines   skipped: {why}")
        return 0
    sc = paper_scenario(duration or 4.0)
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


def bench_deploy(duration=None, rounds: int = 2) -> int:
    """Recorded lockstep paper runs on one host (loopback and shared memory) and on 6 hosts (the
    control host and one per agent, UDP over veths, no impairment), alternated: steady real-time
    factor, its ratio, and start-up (launch to t > 0) of each."""
    why = unavailable_reason()
    if why:
        print(f"deploy     skipped: {why}")
        return 0
    sc = paper_scenario(duration or 3.0)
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
