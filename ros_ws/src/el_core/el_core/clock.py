"""The wall clock a realtime run times its steps by, and the estimate of one machine's clock
against the leader's. Free of ROS.

Every node of a realtime run reads the wall clock through :func:`wall_clock_ns`, so that a test
can set one machine's clock off by a known amount (``EL_CLOCK_OFFSET_NS``, added to every
reading of the processes that have it) and measure what a clock error between machines does to
a run, on one host whose clocks cannot differ.

:class:`OffsetEstimate` estimates this machine's clock against the leader's from the leader's
samples: the leader stamps sample k with epoch + t_k on its own clock and sends it at once (at
its first tick from then on), so arrival (this clock) minus stamp is this clock's offset plus
the delivery delay and the leader's lateness, both positive. The smallest value over many
samples is then the offset, too large by the smallest delivery delay (under a millisecond on a
LAN; about 0.1 ms between the emulated machines of the tests).
"""
from __future__ import annotations

import math
import os
import time

CLOCK_OFFSET_ENV = "EL_CLOCK_OFFSET_NS"


def _injected_offset_ns() -> int:
    text = os.environ.get(CLOCK_OFFSET_ENV, "").strip()
    if not text:
        return 0
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"{CLOCK_OFFSET_ENV}={text!r}: not an integer number of nanoseconds") from None


_OFFSET_NS = _injected_offset_ns()


def wall_clock_ns() -> int:
    """This machine's wall clock [ns since the Unix epoch], with a test's injected offset."""
    return time.time_ns() + _OFFSET_NS


class OffsetEstimate:
    """The smallest (arrival - stamp) of the leader's samples seen: this clock minus the leader's [ns]."""

    def __init__(self) -> None:
        self.best_ns: int | None = None
        self.samples = 0

    def add(self, arrival_ns: int, stamp_ns: int) -> None:
        """One leader sample stamped ``stamp_ns`` (its clock) that arrived at ``arrival_ns`` (this one)."""
        d = arrival_ns - stamp_ns
        self.samples += 1
        if self.best_ns is None or d < self.best_ns:
            self.best_ns = d

    def summary(self) -> dict:
        """``offset_ms`` (NaN before any sample) and the number of ``samples`` it rests on."""
        return {"offset_ms": self.best_ns / 1e6 if self.best_ns is not None else math.nan, "samples": self.samples}
