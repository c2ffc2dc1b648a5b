"""What a run's files say of it while it goes on: the agents' progress, the realtime epoch,
the watch's graph, a full disk, and, in words, what a stalled run waits for."""
from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Iterable
from pathlib import Path

from el_bringup.nodes import node_names
from el_bringup.supervision.processes import NodeProcesses
from el_core.clock import wall_clock_ns
from el_experiment.run_dir import RunDir
from el_experiment.scenario import Scenario


def agent_times(out: Path, sc: Scenario) -> dict[str, float | None]:
    """Simulated time each agent has reached, from its progress file (written whole and renamed
    by the agent); None for an agent that has written none (yet)."""
    times = {}
    for a in sc.agents:
        name = f"agent_{a.agent_id}"
        try:
            t = float(RunDir(out).progress(name).read_text())
        except (OSError, ValueError):
            t = None
        times[name] = t if t is not None and math.isfinite(t) else None
    return times


def slowest_progress(out: Path, sc: Scenario, but: Iterable[str] = ()) -> float | None:
    """Simulated time reached by the slowest agent (not counting ``but``); None while one of them
    has no progress file."""
    ts = [t for name, t in agent_times(out, sc).items() if name not in but]
    known = [t for t in ts if t is not None]
    return min(known) if known and len(known) == len(ts) else None


def realtime_epoch_ns(out: Path) -> int | None:
    """Realtime: the wall-clock time [ns] of t = 0, once the leader has chosen it (its
    DIR/samples/leader.start, written whole); None before."""
    try:
        epoch = int(RunDir(out).leader_start.read_text())
    except (OSError, ValueError):
        return None
    return epoch if epoch > 0 else None


def realtime_now_s(epoch_ns: int | None, duration_s: float) -> float | None:
    """Realtime: t [s] now on this machine's wall clock, at most ``duration_s``; None before t = 0
    or without an epoch. This, not the slowest agent's progress file, is the run's time: that
    file lags by its writing period, and by seconds after a slow start, when the agents run the
    steps they missed in a burst."""
    if not epoch_ns:
        return None
    t = (wall_clock_ns() - epoch_ns) / 1e9
    return min(t, duration_s) if t >= 0 else None


def simulated_time_s(out: Path, sc: Scenario, mode: str) -> float | None:
    """The time [s] a run in ``out`` has reached: in realtime the wall clock since t = 0, in
    lockstep the slowest agent's progress file; None before either is known."""
    if mode == "realtime":
        return realtime_now_s(realtime_epoch_ns(out), sc.duration_s)
    return slowest_progress(out, sc)


FULL_DISK_BYTES = 1024 * 1024


def full_disk(out: Path) -> str | None:
    """What a full disk under the run directory means for the run (the node's own log, on that
    disk, may not have room for its last words), or None."""
    try:
        free = shutil.disk_usage(out).free
    except OSError:
        return None
    if free >= FULL_DISK_BYTES:
        return None
    return (f"the disk of {out} is full ({free // 1024} KiB free): the bag keeps what was written up to its "
            f"last complete chunk; 'scripts/el recover {out}' rebuilds a bag of it once there is room")


def read_graph(out: Path) -> dict:
    """What this machine's watch (el_recorder.watch_node) last saw of the run's nodes on the
    graph: ``present`` and ``gone`` (seen once, not now); empty before it wrote anything."""
    try:
        doc = json.loads(RunDir(out).watch_graph.read_text())
        return doc if isinstance(doc, dict) else {}
    except (OSError, ValueError):
        return {}


def watch_progress(out: Path, duration_s: float) -> float | None:
    """The run's simulated time as this machine's watch last wrote it, at most the run's end
    (a realtime watch counts the wall clock on)."""
    try:
        t = float(RunDir(out).watch_progress.read_text())
    except (OSError, ValueError):
        return None
    return min(max(t, 0.0), duration_s) if math.isfinite(t) else None


def elsewhere(out: Path, sc: Scenario, here: set[str], record: bool) -> str:
    """A split run: the other machines' nodes not on the graph yet, or gone from it."""
    graph = read_graph(out)
    others = [n for n in node_names(sc, record)[0] if n not in here]
    missing = [n for n in others if n not in graph.get("present", ()) and n not in graph.get("gone", ())]
    gone = [n for n in others if n in graph.get("gone", ())]
    parts = []
    if missing:
        parts.append("not yet discovered on other machines: " + ", ".join(missing))
    if gone:
        parts.append("gone from the graph (another machine's launcher or link): " + ", ".join(gone))
    return "; ".join(parts)


def refuses_unauthenticated(log: Path | None, tail_bytes: int = 65536) -> bool:
    """Whether a node's log (its last ``tail_bytes``) says it refused messages for their tags."""
    try:
        with open(log, "rb") as fh:  # type: ignore[arg-type]
            fh.seek(max(0, fh.seek(0, os.SEEK_END) - tail_bytes))
            text = fh.read()
        return b"not authenticated" in text or b"authentication does not hold" in text
    except (OSError, TypeError):
        return False


def waiting_for_text(out: Path, sc: Scenario, procs: NodeProcesses, killed) -> str:
    """What a run whose simulated time stands still waits for: the nodes that are gone, and the
    agents that are furthest behind (the others wait for their samples)."""
    gone = [n for n in procs.children if procs.children[n].poll() is not None]
    times = agent_times(out, sc)
    known = [t for n, t in times.items() if t is not None and n not in gone]
    slowest = [n for n, t in times.items() if n not in gone and (t is None or (known and t <= min(known) + 1e-12))]
    parts = []
    if gone:
        parts.append("gone: " + ", ".join(n + (" (killed by the deployment)" if n in killed else "") for n in gone))
    if slowest and known:
        parts.append(f"furthest behind at t = {min(known):.3f} s: {', '.join(slowest)}")
    elif not known and any(n.startswith("agent_") for n in procs.children):
        parts.append("no agent has started yet (discovery or the start barrier)")
    return "; ".join(parts) or "every node is alive and level"
