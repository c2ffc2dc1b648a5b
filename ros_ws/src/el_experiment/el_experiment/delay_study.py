"""How much delay the network takes: ``scripts/el study delay``.

The paper assumes neighbour data are current. This study delays every received sample by a
whole number of communication periods (el_core.delay, exact and deterministic: the reference
run, which a lockstep run equals) for communication periods of 1 ms and 5 ms, with and without
the delay compensation, and finds the largest one-way delay at which claims 1 (almost tracked by
t = 10 s) and 2 (a bounded ball while G_B is empty) still hold, at it and at every smaller one.
The runs are a sweep's (el_experiment.presets, ``delay``).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

PERIODS_S = (0.001, 0.005)
DELAYS_MS = (0, 1, 2, 3, 5, 7, 10, 15, 20, 30, 40)


@dataclass(frozen=True)
class DelayRow:
    """One reference run: communication period [s], delay [steps] and [s], compensated or not,
    what it measured [rad] and which claims held (claim id -> holds, None: not covered)."""

    period_s: float
    delay_steps: int
    delay_s: float
    compensate: bool
    tail_err_q: float
    outage_ball: float
    claims: dict = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def holds_1_and_2(self) -> bool:
        return bool(self.claims.get(1)) and bool(self.claims.get(2))


def largest_delay(rows: Sequence[DelayRow], period_s: float, compensate: bool) -> float:
    """The largest delay [s] at which claims 1 and 2 hold, at it and at every smaller delay of
    the study (NaN: not even without delay)."""
    best = math.nan
    for r in sorted((r for r in rows if r.period_s == period_s and (r.compensate == compensate or not r.delay_steps)),
                    key=lambda r: r.delay_steps):
        if not r.holds_1_and_2:
            break
        best = r.delay_s
    return best
