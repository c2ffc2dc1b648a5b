"""Exactness by refinement: ``scripts/el study exact``.

The sign law eq:claw_track_sign tracks exactly in continuous time; a sampled run chatters around
the leader at a size set by its physics step. So "tracking is exact" is tested by refinement: the
tracking floor (RMS stacked ||q - q0|| over claim 3's window, the last 5 s) must shrink as the
physics step does, here 0.1, 0.05 and 0.025 ms with the communication period unchanged. The
fitted order p of floor ~ step^p says how fast. A floor that stays put when the step halves is a
steady bias, whatever its size: not exact tracking (a controller without its sign term, beta = 0,
shows one).

Verdict: exact when the floor shrinks at every refinement and the fitted order is at least
:data:`ORDER_MIN`. The runs are a sweep's (el_experiment.presets, ``exact``).
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

ORDER_MIN = 0.5
"""The smallest fitted order called exact: the floor at least ~30 % smaller per halved step."""
SHRINK_MIN = 0.9
"""Each refinement must take the floor below this fraction of the coarser step's."""


@dataclass(frozen=True)
class Refinement:
    """Floors [rad] at physics steps [s], the fitted order, and the verdict."""

    scenario: str
    steps_s: tuple[float, ...]
    floors: tuple[float, ...]
    walls_s: tuple[float, ...]
    order: float
    exact: bool

    def verdict(self) -> str:
        ratios = ", ".join(f"{b / a:.2f}" for a, b in zip(self.floors, self.floors[1:]))
        if self.exact:
            return (f"exact by refinement: the floor shrinks with the physics step, order {self.order:.2f} "
                    f"(ratios {ratios} per halving)")
        return (f"NOT exact: a floor that does not shrink with the physics step (order {self.order:.2f}, ratios "
                f"{ratios} per halving) is a steady bias")


def fitted_order(steps: Sequence[float], floors: Sequence[float]) -> float:
    """The least-squares slope of log(floor) against log(step)."""
    if len(steps) < 2 or any(not (f > 0 and math.isfinite(f)) for f in floors):
        return math.nan
    return float(np.polyfit(np.log(steps), np.log(floors), 1)[0])


def verdict_of(scenario: str, steps: Sequence[float], floors: Sequence[float], walls: Sequence[float]) -> Refinement:
    """The verdict on floors [rad] measured at physics steps [s] (coarsest first)."""
    order = fitted_order(steps, floors)
    shrinks = all(b < SHRINK_MIN * a for a, b in itertools.pairwise(floors))
    return Refinement(scenario, tuple(steps), tuple(floors), tuple(walls), order,
                      bool(shrinks and math.isfinite(order) and order >= ORDER_MIN))
