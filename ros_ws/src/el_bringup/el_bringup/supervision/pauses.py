"""Nodes stopped for longer than their discovery lease, found by the launcher that started them.

A node stopped (SIGSTOP, Ctrl-Z of its process group, a debugger) and continued usually repairs
itself: its peers subscribe again to its streams after RESUBSCRIBE_AFTER_S without data, and the
writers' histories deliver what the pause held back. Stopped for longer than the participants'
discovery lease, it can come back cut off: it and its peers drop each other at the lease and
discover each other again, but some streams between them stay silent for good, however often
the reader subscribes again (measured: lockstep runs
whose every node was paused 4 s, two at a time, stalled in three of four tries over shared memory
and one of two over UDP only, waiting for a stream of samples or for the topology's
announcements). Only a new participant mends that, so the launcher starts such a node again from
its journal (a restarted node resumes bit for bit) when the run shows it needs it:
:class:`PauseWatch` finds the node.

Free of ROS: process states from /proc and the monotonic clock.
"""
from __future__ import annotations

import math
import time
from collections.abc import Mapping
from pathlib import Path

LEASE_S = 3.0   # the leaseDuration of config/fastdds.xml [s]; a run passes its profile's own
STOPPED_STATES = frozenset("Tt")   # /proc/PID/stat: stopped by a signal, or by a tracer


def stat_fields(pid: int, proc: Path = Path("/proc")) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name: ``[0]`` the state (proc(5)'s field 3),
    ``[11]`` and ``[12]`` utime and stime [clock ticks]; None when the process is gone."""
    try:
        stat = (proc / str(pid) / "stat").read_text()
    except OSError:
        return None
    # The command name, in parentheses, may hold spaces and parentheses itself: the fields start
    # after the last one.
    return stat[stat.rfind(")") + 1:].split()


def process_state(pid: int, proc: Path = Path("/proc")) -> str | None:
    """The one-letter state of process ``pid`` (``R``, ``S``, ``T``, ...); None when it is gone."""
    fields = stat_fields(pid, proc)
    return fields[0] if fields else None


def scheduled_s(pid: str = "self", proc: Path = Path("/proc")) -> float | None:
    """How long a process has been on a CPU or waiting, runnable, for one [s] (the first two
    fields of /proc/PID/schedstat); None where the kernel keeps no such account."""
    try:
        on_cpu, waiting = (proc / str(pid) / "schedstat").read_text().split()[:2]
        return (int(on_cpu) + int(waiting)) / 1e9
    except (OSError, ValueError):
        return None


class PauseWatch:
    """Which nodes were stopped for longer than ``lease_s``, polled as often as the launcher's loop.

    A node whose pause outlasted the lease stays a *suspect* until :meth:`forget` (its restart):
    the link it may have lost can be one the run needs only later, after a switch of the topology.
    The launcher's own loop stopped as long (the whole process group, or the machine, suspended)
    makes every node it polls a suspect. A loop that was only slow, runnable but waiting for a
    CPU (a machine with more busy processes than cores: a big run starting, another job), is no
    pause: ``own_time`` (the launcher's scheduled time, :func:`scheduled_s`) tells the two
    apart, and such a gap only raises :attr:`starved_s`.
    """

    def __init__(self, lease_s: float = LEASE_S, clock=time.monotonic, proc: Path = Path("/proc"),
                 own_time=scheduled_s) -> None:
        self.lease_s, self.clock, self.proc, self.own_time = lease_s, clock, proc, own_time
        self.stopped_since: dict[str, float] = {}
        self.suspects: dict[str, float] = {}     # node -> how long it was stopped [s]
        self.continued_at = -math.inf             # when the last suspect ran again (the clock's time) [s]
        self.starved_s = 0.0                      # the longest gap between polls that was only waiting for a CPU [s]
        self._last_poll: float | None = None
        self._last_own: float | None = None

    def _own_stop(self, now: float) -> float:
        """How long the launcher itself was stopped since its last poll [s]: the gap less the time
        it ran or waited for a CPU (all of the gap where the kernel keeps no account)."""
        own = self.own_time()
        gap = now - self._last_poll if self._last_poll is not None else 0.0
        ran = own - self._last_own if own is not None and self._last_own is not None else 0.0
        self._last_own = own
        if gap > self.lease_s and gap - ran <= self.lease_s:
            self.starved_s = max(self.starved_s, gap)
        return gap - ran

    def poll(self, pids: Mapping[str, int]) -> dict[str, float]:
        """Look at every live node's state (``pids``: node -> pid): the nodes that have just
        become suspects, each with how long it was stopped [s]."""
        now = self.clock()
        new: dict[str, float] = {}
        own_stop = self._own_stop(now)
        if own_stop > self.lease_s:
            new.update(dict.fromkeys(pids, own_stop))
        self._last_poll = now
        for name, pid in pids.items():
            if process_state(pid, self.proc) in STOPPED_STATES:
                self.stopped_since.setdefault(name, now)
                continue
            since = self.stopped_since.pop(name, None)
            if since is not None and now - since > self.lease_s:
                new[name] = max(new.get(name, 0.0), now - since)
        for name in set(self.stopped_since) - set(pids):
            del self.stopped_since[name]
        self.suspects.update(new)
        if new:
            self.continued_at = now
        return new

    @property
    def stopped(self) -> set[str]:
        """The nodes stopped now."""
        return set(self.stopped_since)

    def forget(self, name: str) -> None:
        """``name`` was started again: a new participant, nothing to suspect."""
        self.suspects.pop(name, None)
        self.stopped_since.pop(name, None)
