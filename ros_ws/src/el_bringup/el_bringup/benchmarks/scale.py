"""How far the network goes: the realtime rates held, team size, start-up time.
"""
from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import yaml

from el_analysis.report import analyse
from el_bringup.benchmarks.common import (
    deliveries_per_step,
    generated_scenario,
    paper_scenario,
    run_usage,
    variant_runs,
)
from el_bringup.launcher import LaunchError, RunOptions, launch
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario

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
    base = paper_scenario()
    folder = Path(tempfile.mkdtemp(prefix="el-realtime-"))
    rows: dict[str, list[dict]] = {"skeleton": [], "project": []}
    first: dict | None = None
    for rate in rates:
        raw = dict(base.raw, name=f"paper_{rate}hz", communication_period_s=1.0 / rate, duration_s=cut)
        raw.pop("expect_claims", None)
        path = folder / f"paper_{rate}hz.yaml"
        path.write_text(yaml.safe_dump(raw, sort_keys=False))
        sc = load_scenario(path)
        runs = variant_runs("realtime", sc, [(label, RunOptions(mode="realtime", quiet=True, skeleton=skeleton))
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
    base = paper_scenario()
    folder = Path(tempfile.mkdtemp(prefix="el-scale-"))
    first = None
    for n in sizes:
        sc = generated_scenario(base, n, cut, folder)
        out = folder / f"run{n}"
        try:
            # 50 agents take about a minute to discover each other on 2 cores.
            res = launch(sc, out, RunOptions(quiet=True, stall_timeout_s=300))
        except LaunchError as exc:
            print(f"scale      {n:>3} agents: failed: {str(exc).splitlines()[0]}")
            continue
        docs = run_usage(out)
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
    base = paper_scenario()
    folder = Path(tempfile.mkdtemp(prefix="el-startup-"))
    for n in sizes:
        sc = generated_scenario(base, n, cut, folder)
        runs = variant_runs("startup", sc, [(label, RunOptions(quiet=True, forkserver=fork, stall_timeout_s=120))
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
