"""A sweep's distributed runs: the task that runs one point as a lockstep or realtime ROS 2 run
on the worker's machine, in a ROS_DOMAIN_ID of its own (el_experiment.sweep runs reference
runs without it)."""
from __future__ import annotations

import functools
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from el_experiment.run_dir import RunDir
from el_experiment.sweep import metrics_row, run_task, seed_sets, task_path

SWEEP_MODES = ("reference", "lockstep", "realtime")


def run_distributed_task(scenario: str, sets: Sequence[str], duration: float | None, seed: int,
                         mode: str = "lockstep") -> dict:
    """One point as a distributed run: ``scripts/el run`` with its --set items in a process of its
    own (the launcher owns its signals, which a Dask worker's thread cannot), every node on this
    machine, a free domain, the bag recorded; the row from the agents' own records (DIR/metrics.json)."""
    path = task_path(scenario)
    items = [*sets, *seed_sets(path, sets, seed)]
    with tempfile.TemporaryDirectory(prefix="el-sweep-") as tmp:
        out = Path(tmp) / "run"
        command = [sys.executable, "-m", "el_bringup.cli", "run", path, "--mode", mode, "--out", str(out),
                   *(x for item in items for x in ("--set", item)),
                   *(("--duration", repr(duration)) if duration is not None else ())]
        t0 = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        doc = RunDir(out).metrics
        if not doc.exists():
            said = (done.stderr.strip().splitlines() or [f"exit {done.returncode}"])[-1]
            raise RuntimeError(f"the {mode} run of {path} with {items} gave no metrics: {said}")
        metrics = json.loads(doc.read_text())
    return {**metrics_row(metrics, wall), "exit_code": done.returncode}


def sweep_task(mode: str) -> Callable[..., dict]:
    """The task of a sweep in ``mode`` (one of SWEEP_MODES)."""
    return run_task if mode == "reference" else functools.partial(run_distributed_task, mode=mode)
