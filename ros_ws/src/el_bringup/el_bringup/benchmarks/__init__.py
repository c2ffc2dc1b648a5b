"""``scripts/el bench NAME``: speed and memory, as ratios against a baseline measured in the same
invocation (never in a timed test). REGISTRY names every benchmark; each module of this package
holds one theme: runs (one run's speed), recording, middleware, machines, scale, plants, sweep, controllers."""
from __future__ import annotations

from collections.abc import Callable

from el_bringup.benchmarks.controllers import bench_controllers
from el_bringup.benchmarks.machines import bench_clock, bench_deploy, bench_machines
from el_bringup.benchmarks.middleware import bench_auth, bench_publish, bench_transport
from el_bringup.benchmarks.plants import bench_plants
from el_bringup.benchmarks.recording import bench_foxglove, bench_recording
from el_bringup.benchmarks.runs import (
    bench_limit,
    bench_lockstep,
    bench_markers,
    bench_models,
    bench_profile,
    bench_reference,
)
from el_bringup.benchmarks.scale import bench_realtime, bench_scale, bench_startup
from el_bringup.benchmarks.sweep import bench_sweep

REGISTRY: dict[str, Callable[[float | None], object]] = {
    "reference": bench_reference, "recording": bench_recording, "lockstep": bench_lockstep, "limit": bench_limit,
    "markers": bench_markers, "foxglove": bench_foxglove, "deploy": bench_deploy, "realtime": bench_realtime,
    "scale": bench_scale, "startup": bench_startup, "transport": bench_transport,
    "publish": lambda duration: bench_publish(), "models": bench_models, "auth": bench_auth,
    "machines": bench_machines, "clock": bench_clock, "plants": bench_plants,
    "sweep": bench_sweep, "controllers": bench_controllers,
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
