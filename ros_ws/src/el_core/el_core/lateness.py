"""Lateness of realtime steps, kept in bounded memory however long the run.

A realtime agent measures, for every step, how long after t_(k+1) it ran. A list of those values
grows by one integer per step (a 30-minute run at 1 kHz: 1.8 million); a histogram does not.
Bins are BIN_NS wide up to MAX_NS, so a quantile is exact to within one bin; later values share
one overflow bin, and the largest value is kept exactly. Free of ROS and of numpy.
"""
from __future__ import annotations

BIN_NS = 10_000              # 10 us: far below one period of any shipped scenario
MAX_NS = 200_000_000         # 200 ms: later than this is a run that no longer keeps time


class LatenessHistogram:
    """Counts of step lateness [ns] (non-negative) in bins of BIN_NS, plus the exact maximum."""

    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self.bins = [0] * (MAX_NS // BIN_NS + 1)   # the last bin holds every value >= MAX_NS
        self.count = 0
        self.later_than_period = 0
        self.max_ns = 0

    def add(self, lateness_ns: int) -> None:
        """Count one step that ran ``lateness_ns`` after its sample time."""
        self.bins[min(max(lateness_ns, 0) // BIN_NS, len(self.bins) - 1)] += 1
        self.count += 1
        if lateness_ns > self.period_ns:
            self.later_than_period += 1
        if lateness_ns > self.max_ns:
            self.max_ns = lateness_ns

    def quantile_ns(self, q: float) -> int | None:
        """The upper edge of the bin holding the ``q`` quantile (0 <= q < 1) [ns]; None when empty.
        The overflow bin answers with the exact maximum."""
        if not self.count:
            return None
        rank = min(int(self.count * q), self.count - 1)
        seen = 0
        for index, n in enumerate(self.bins):
            seen += n
            if seen > rank:
                return self.max_ns if index == len(self.bins) - 1 else min((index + 1) * BIN_NS, self.max_ns)
        return self.max_ns

    def summary(self) -> dict:
        """p50, p99 and max [ms], the share of steps later than a period, the steps counted."""
        p50, p99 = self.quantile_ns(0.5), self.quantile_ns(0.99)
        return {"lateness_p50_ms": p50 / 1e6 if p50 is not None else None,
                "lateness_p99_ms": p99 / 1e6 if p99 is not None else None,
                "lateness_max_ms": self.max_ns / 1e6 if self.count else None,
                "late_steps_fraction": self.later_than_period / self.count if self.count else 0.0,
                "steps_timed": self.count}
