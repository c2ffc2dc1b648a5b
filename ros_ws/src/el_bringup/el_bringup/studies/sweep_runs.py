"""A sweep's distributed runs: the task that runs one point as a lockstep or realtime ROS 2 run
on the worker's machine, in a ROS_DOMAIN_ID of its own (el_experiment.sweep runs reference
runs without it)."""
from __future__ import annotations

import functools
import hashlib
import json
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import yaml

from el_bringup.nodes import node_names
from el_experiment.overrides import load_scenario_with
from el_experiment.run_dir import RunDir
from el_experiment.scenario import Scenario
from el_experiment.sweep import metrics_row, run_task, seed_sets, split_link, task_path

SWEEP_MODES = ("reference", "lockstep", "realtime")


def run_name(sets: Sequence[str], seed: int) -> str:
    """A kept run's folder name: its --set items, readable and unique (``delay_ms=5_loss_percent=20_s0``)."""
    slug = "_".join(re.sub(r"[^A-Za-z0-9.=-]+", "", f"{p.rpartition('.')[2]}={v}")
                    for p, _, v in (item.partition("=") for item in sets))
    digest = hashlib.sha1("\n".join(sets).encode()).hexdigest()[:6]
    return f"{slug[:80] or 'as_is'}_s{seed}_{digest}"


def run_distributed_task(scenario: str, sets: Sequence[str], duration: float | None, seed: int,
                         mode: str = "lockstep", keep: str | None = None) -> dict:
    """One point as a distributed run: ``scripts/el run`` with its --set items in a process of its
    own (the launcher owns its signals, which a Dask worker's thread cannot), every node on this
    machine, a free domain, the bag recorded; the row from the agents' own records (DIR/metrics.json).
    ``keep``: a folder on the worker's machine where the run's folder stays (``run_dir``), else
    it is removed. A run that wrote no metrics is a row with its exit code alone."""
    path = task_path(scenario)
    scenario_sets, link = split_link(sets, path)
    items = [*scenario_sets, *seed_sets(path, scenario_sets, seed)]
    with tempfile.TemporaryDirectory(prefix="el-sweep-") as tmp:
        out = Path(keep) / run_name(sets, seed) if keep else Path(tmp) / "run"
        shutil.rmtree(out, ignore_errors=True)   # a run cut short before its row: run again whole
        command = [sys.executable, "-m", "el_bringup.cli", "run", path, "--mode", mode, "--out", str(out),
                   *(x for item in items for x in ("--set", item)),
                   *(("--duration", repr(duration)) if duration is not None else ())]
        if link:
            deployment = Path(tmp) / "deployment.yaml"
            deployment.write_text(yaml.safe_dump(agent_hosts(load_scenario_with(path, items), link)))
            command += ["--deploy", str(deployment)]
        t0 = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        doc = RunDir(out).metrics
        kept = {"run_dir": str(out)} if keep else {}
        if not doc.exists():
            return {"wall_s": wall, "machine": socket.gethostname(), "exit_code": done.returncode or 1, **kept}
        metrics = json.loads(doc.read_text())
    return {**metrics_row(metrics, wall), "exit_code": done.returncode, **kept}


def agent_hosts(sc: Scenario, link: dict[str, float]) -> dict:
    """The deployment of a point with a link: every agent on its own host, each agent's link
    impaired by ``link`` (delay_ms, jitter_ms, loss_percent), the other nodes on one unimpaired host."""
    nodes, agents = node_names(sc, record=True)
    return {"name": "sweep_link", "hosts": {"control": {"nodes": [n for n in nodes if n not in agents]}},
            "agent_hosts": {"count": "each", "link": dict(link)}}


def sweep_task(mode: str, keep: Path | None = None) -> Callable[..., dict]:
    """The task of a sweep in ``mode`` (one of SWEEP_MODES); distributed runs' folders kept in
    ``keep`` (on each worker's machine) where given."""
    if mode == "reference":
        return run_task
    return functools.partial(run_distributed_task, mode=mode, keep=str(keep.resolve()) if keep else None)
