"""The run's timeline (DIR/timeline.json: progress and events) and a deployment's timed events."""
from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

from el_bringup.deployment.hosts import HostNetwork
from el_bringup.supervision.processes import NodeProcesses
from el_experiment.deployment import Event
from el_experiment.run_dir import RunDir


class Timeline:
    """What happened when: simulated time against wall time, and every event of the run, kept in
    DIR/timeline.json and, one line per event as it happens, DIR/events.jsonl."""

    def __init__(self, out: Path, t0: float) -> None:
        self.out, self.t0 = out, t0
        self.progress: list[tuple[float, float]] = []
        self.events: list[dict] = []
        self._append("")

    def moved(self, sim_s: float | None) -> None:
        if sim_s is not None:
            self.progress.append((round(time.monotonic() - self.t0, 3), sim_s))

    def event(self, kind: str, target: str, sim_s: float | None, **extra) -> dict:
        e = {"wall_s": round(time.monotonic() - self.t0, 3), "t_s": sim_s, "kind": kind, "target": target, **extra}
        self.events.append(e)
        self._append(json.dumps(e) + "\n")
        return e

    def _append(self, text: str) -> None:
        # On a full disk the run's own error says so; the timeline must not hide it behind another.
        try:
            with open(RunDir(self.out).events, "a") as fh:
                fh.write(text)
        except OSError:
            pass

    def write(self) -> None:
        with contextlib.suppress(OSError):
            RunDir(self.out).timeline.write_text(json.dumps(
                {"progress": self.progress, "events": self.events,
                 "wall_per_simulated_s": wall_per_simulated_second(self.progress)}))


def wall_per_simulated_second(progress: list[tuple[float, float]], bin_s: float = 0.25) -> list[list[float]]:
    """[[t_s, wall seconds per simulated second], ...] over whole bins of ``bin_s`` simulated
    seconds (t_s the bin's middle), from the launcher's (wall, simulated) trace, the wall time at
    each bin edge interpolated between the trace's points; a pause (a partition in lockstep) is a
    peak."""
    rows: list[list[float]] = []
    if len(progress) < 2:
        return rows
    w_prev, t_prev = progress[0]
    edge = (math.floor(t_prev / bin_s + 1e-9) + 1) * bin_s   # the first edge after the trace starts
    w_edge_prev = None
    for w, t in progress[1:]:
        while t_prev < edge <= t + 1e-12:
            w_edge = w_prev + (w - w_prev) * (edge - t_prev) / (t - t_prev)
            if w_edge_prev is not None:
                rows.append([round(edge - bin_s / 2, 6), round((w_edge - w_edge_prev) / bin_s, 4)])
            w_edge_prev, edge = w_edge, edge + bin_s
        w_prev, t_prev = w, t
    return rows


class Events:
    """The deployment's timed events, fired by the launcher as simulated time reaches them."""

    def __init__(self, events: tuple[Event, ...], net: HostNetwork | None, procs: NodeProcesses, timeline: Timeline,
                 say: Callable[..., None]) -> None:
        self.pending = list(events)
        self.net, self.procs, self.timeline, self.say = net, procs, timeline, say
        self.partitions: dict[str, float] = {}   # host -> wall time (monotonic) the partition ends
        self.killed: dict[str, float | None] = {}

    def poll(self, sim_s: float | None) -> bool:
        """Fire what is due; True when something ended (the stall watchdog then starts afresh)."""
        changed = False
        while self.pending and sim_s is not None and sim_s >= self.pending[0].at_s - 1e-9:
            ev = self.pending.pop(0)
            if ev.kind == "partition":
                assert self.net is not None and ev.for_s is not None   # the deployment's loader: hosts and for_s
                self.net.partition(ev.target, True)
                self.partitions[ev.target] = time.monotonic() + ev.for_s
                self.timeline.event("partition", ev.target, sim_s, for_s=ev.for_s, at_s=ev.at_s)
                self.say(f"  event: host {ev.target} cut off for {ev.for_s:g} s (wall) at t = {sim_s:.3f} s")
            elif ev.kind == "kill":
                self.procs.kill(ev.target)
                self.killed[ev.target] = sim_s
                self.timeline.event("kill", ev.target, sim_s, at_s=ev.at_s)
                self.say(f"  event: {ev.target} killed (SIGKILL) at t = {sim_s:.3f} s")
        for host, end in list(self.partitions.items()):
            if time.monotonic() >= end and self.net is not None:
                self.net.partition(host, False)
                del self.partitions[host]
                self.timeline.event("reconnect", host, sim_s)
                self.say(f"  event: host {host} reconnected at t = {sim_s:.3f} s")
                changed = True
        return changed

    @property
    def partitioned(self) -> bool:
        return bool(self.partitions)
