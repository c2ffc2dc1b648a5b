"""``scripts/el bench sweep``: a sweep's reference runs on Dask, two local workers against one,
and Dask's cost per task against a plain process pool, in one invocation. Both are timed once
their worker processes are up and have imported the project (what a long sweep amortises);
the cluster's start is printed apart."""
from __future__ import annotations

import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from el_bringup.project import locate
from el_experiment.sweep import grid, parse_field, run_task, sweep, task_scenario


def _warm(_: object = None) -> bool:
    """Nothing: a worker that runs it has imported this module, and with it everything a task needs."""
    return True


def _dask_wall(source: str, fields, points, duration: float, jobs: int) -> tuple[float, float]:
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:
        client.run(_warm)
        start = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            t1 = time.perf_counter()
            # The client is the sweep's once per sweep, not per task: connected before the clock starts.
            for _ in sweep(source, fields, points, Path(tmp), duration, jobs, client=client):
                pass
            return time.perf_counter() - t1, start


def _pool_wall(source: str, fields, points, duration: float, jobs: int) -> float:
    scenario = task_scenario(source)
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(_warm, range(jobs)))
        t0 = time.perf_counter()
        list(pool.map(run_task, [scenario] * len(points),
                      [[f.sets(v) for f, v in zip(fields, p)] for p in points], [duration] * len(points)))
        return time.perf_counter() - t0


def bench_sweep(duration: float | None = None) -> int:
    """8 reference runs of the paper's scenario (each cut to ``duration``, default 8 s)."""
    cut = duration or 8.0
    source = str(locate().scenarios / "paper.yaml")
    fields = [parse_field("controller.beta=20,25,30,35", source), parse_field("controller.eta=10,16", source)]
    points = grid(fields, False, source)
    (one, _), (two, start) = _dask_wall(source, fields, points, cut, 1), _dask_wall(source, fields, points, cut, 2)
    pool = _pool_wall(source, fields, points, cut, 2)
    print(f"sweep      {len(points)} reference runs of {cut:g} s on Dask's local cluster: one worker {one:.1f} s, "
          f"two {two:.1f} s: {one / two:.2f} x (target >= 1.8); a plain pool of two processes {pool:.1f} s: Dask "
          f"{(two - pool) / len(points) * 1e3:+.0f} ms per task, {two / pool - 1:+.1%} (target <= 5 %); the "
          f"cluster of two starts in {start:.1f} s")
    return 0
