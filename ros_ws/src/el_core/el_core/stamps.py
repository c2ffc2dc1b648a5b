"""Header stamps against run time, free of ROS.

A lockstep run stamps each sample with its simulated time t_k. A realtime run stamps it with ROS
time, the wall clock: epoch + t_k, where the epoch is the wall-clock time of t = 0 that the
leader chooses at the start barrier and publishes on /el/start. An agent's sample 0 is sent
before that epoch exists (it is what tells the leader the agent is there), so it is stamped 0.
Bags recorded before realtime stamps were wall-clock times carry run times throughout: a stamp
below the epoch other than 0 is then read as a run time (:func:`run_time_of` with
``legacy=True``).
"""
from __future__ import annotations


class StampError(ValueError):
    """A stamp that is no time of the run."""


def stamp_of(t_ns: int, epoch_ns: int) -> int:
    """The header stamp [ns] of run time ``t_ns``: the run time itself when ``epoch_ns`` is 0
    (lockstep, or a realtime sample 0 before the start), else the wall-clock time."""
    return t_ns + epoch_ns if epoch_ns > 0 else t_ns


def run_time_of(stamp_ns: int, epoch_ns: int, legacy: bool = False) -> int:
    """The run time [ns] of a header stamp, the inverse of :func:`stamp_of`; raises
    :class:`StampError` for a stamp before the epoch (other than sample 0's), unless ``legacy``."""
    if epoch_ns <= 0 or stamp_ns == 0:
        return stamp_ns
    if stamp_ns >= epoch_ns:
        return stamp_ns - epoch_ns
    if legacy:
        return stamp_ns
    raise StampError(f"stamp {stamp_ns} ns is before the run's start at {epoch_ns} ns (wall clock)")
