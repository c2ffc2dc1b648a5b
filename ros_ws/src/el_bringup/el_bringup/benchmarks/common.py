"""What the benchmarks share: the paper scenario, generated teams, the resources a run used,
variant runs side by side, ratios.
"""
from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import tempfile
import time
from contextlib import contextmanager, suppress
from pathlib import Path

import yaml

from el_bringup.launcher import LaunchError, RunOptions, launch
from el_bringup.nodes import node_specs
from el_bringup.project import locate
from el_core.graphs import segments
from el_experiment.run_dir import RunDir
from el_experiment.scenario import Scenario, load_scenario


def paper_scenario(duration: float | None = None) -> Scenario:
    sc = load_scenario(locate().scenarios / "paper.yaml")
    return sc.with_duration(duration) if duration else sc


def generated_scenario(base: Scenario, n: int, duration: float, folder: Path) -> Scenario:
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


def run_usage(out: Path) -> dict:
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


def variant_runs(tag: str, sc: Scenario, variants, env: dict | None = None) -> dict:
    """Run ``sc`` once per (label, RunOptions) of ``variants``, each in a directory of its own:
    label -> (its LaunchSummary, its nodes' reports); a failed run is printed and left out."""
    done = {}
    for label, options in variants:
        with tempfile.TemporaryDirectory() as tmp, environment(env or {}):
            try:
                res = launch(sc, Path(tmp), options)
            except LaunchError as exc:
                print(f"{tag:<10} {len(sc.agents)} agents, {label}: failed: {str(exc).splitlines()[0]}")
                continue
            done[label] = (res, run_usage(Path(tmp)))
    return done


@contextmanager
def environment(extra: dict):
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


def geomean(xs: list[float]) -> float:
    finite = [x for x in xs if math.isfinite(x) and x > 0]
    return math.exp(sum(map(math.log, finite)) / len(finite)) if finite else float("nan")


def ratios(xs: list[float]) -> str:
    return " ".join(f"{x:.3f}" for x in xs) + f", geometric mean {geomean(xs):.3f}"


def quiet_run(sc: Scenario, out: str) -> None:
    with suppress(LaunchError):
        launch(sc, Path(out), RunOptions(quiet=True, stall_timeout_s=600))


def timed(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, capture_output=True, timeout=120, check=True)
    return time.perf_counter() - t0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
