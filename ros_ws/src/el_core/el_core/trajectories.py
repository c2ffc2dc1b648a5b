"""Leader trajectories q0(t) with analytic first and second derivatives, free of ROS.

Every trajectory here is a constant plus a sum of sinusoids per joint, which covers the paper's
trajectory, a constant pose and any user-given set of sinusoids with one exact formula for
q0, dq0 and ddq0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class TrajectoryError(ValueError):
    """A trajectory's description is not usable."""


@dataclass(frozen=True)
class Sinusoid:
    """amplitude sin(frequency t + phase): amplitude [rad], frequency [rad/s], phase [rad]."""

    amplitude: float
    frequency: float
    phase: float = 0.0


@dataclass(frozen=True)
class SumOfSinusoids:
    """q0_k(t) = offset_k + sum_s A_s sin(w_s t + phi_s) for each joint k.

    ``offset`` [rad] has shape (p,); ``components[k]`` lists joint k's sinusoids.
    """

    offset: tuple[float, ...]
    components: tuple[tuple[Sinusoid, ...], ...]

    def __post_init__(self) -> None:
        if len(self.offset) != len(self.components):
            raise TrajectoryError(f"offset has {len(self.offset)} joints but components has {len(self.components)}")

    @property
    def dof(self) -> int:
        return len(self.offset)

    def position(self, t: float) -> tuple[float, ...]:
        """q0(t) [rad], shape (p,)."""
        return tuple(o + sum(c.amplitude * math.sin(c.frequency * t + c.phase) for c in comps)
                     for o, comps in zip(self.offset, self.components))

    def velocity(self, t: float) -> tuple[float, ...]:
        """dq0(t) [rad/s], shape (p,)."""
        return tuple(sum(c.amplitude * c.frequency * math.cos(c.frequency * t + c.phase) for c in comps)
                     for comps in self.components)

    def acceleration(self, t: float) -> tuple[float, ...]:
        """ddq0(t) [rad/s^2], shape (p,)."""
        return tuple(-sum(c.amplitude * c.frequency ** 2 * math.sin(c.frequency * t + c.phase) for c in comps)
                     for comps in self.components)

    def bounds(self, n_followers: int, duration: float, step: float = 1e-3) -> tuple[float, float]:
        """k_p, k_q of Assumption 1 over [0, duration] [s]: max ||1_n (x) dq0||, max ||1_n (x) ddq0||.

        Sampled every ``step`` [s] and then raised by the largest change possible between two
        samples (the next derivative's analytic bound times step / 2), so the result bounds the
        continuous-time supremum over the run.
        """
        ts = np.arange(0.0, duration + step / 2, step)
        vel = np.array([self.velocity(t) for t in ts])
        acc = np.array([self.acceleration(t) for t in ts])
        jerk_bound = math.sqrt(sum(sum(abs(c.amplitude) * abs(c.frequency) ** 3 for c in comps) ** 2
                                   for comps in self.components))
        acc_bound = math.sqrt(sum(sum(abs(c.amplitude) * c.frequency ** 2 for c in comps) ** 2
                                  for comps in self.components))
        root_n = math.sqrt(n_followers)
        k_p = root_n * (float(np.max(np.linalg.norm(vel, axis=1))) + acc_bound * step / 2)
        k_q = root_n * (float(np.max(np.linalg.norm(acc, axis=1))) + jerk_bound * step / 2)
        return k_p, k_q

    def acceleration_component_bound(self, duration: float, step: float = 1e-3) -> float:
        """max_c sup_t |ddq0_c(t)| over [0, duration] [rad/s^2]: the largest acceleration of any one
        joint, sampled every ``step`` [s] and raised by that joint's jerk bound times step / 2."""
        ts = np.arange(0.0, duration + step / 2, step)
        acc = np.abs(np.array([self.acceleration(t) for t in ts]))
        jerk = [sum(abs(c.amplitude) * abs(c.frequency) ** 3 for c in comps) for comps in self.components]
        return float(max(np.max(acc[:, c]) + jerk[c] * step / 2 for c in range(len(self.components))))


def paper_trajectory() -> SumOfSinusoids:
    """q0(t) of Section sec:sim: [0.5 sin t - 0.2 sin 0.5t, 0.4 (2 sin t + sin 2t/2 + sin 3t/3 + sin 4t/4)]."""
    return SumOfSinusoids(
        offset=(0.0, 0.0),
        components=(
            (Sinusoid(0.5, 1.0), Sinusoid(-0.2, 0.5)),
            (Sinusoid(0.8, 1.0), Sinusoid(0.4 / 2, 2.0), Sinusoid(0.4 / 3, 3.0), Sinusoid(0.4 / 4, 4.0)),
        ),
    )


PAPER_FAMILY_SHIFT_S = 1.0
"""Joints 2m and 2m + 1 of :func:`paper_family` run the paper's two joints m seconds ahead."""


def paper_family(p: int, offset: tuple[float, ...] = ()) -> SumOfSinusoids:
    """The paper's trajectory for p joints: joint k follows the paper's joint k mod 2, shifted
    (k // 2) PAPER_FAMILY_SHIFT_S seconds ahead, plus ``offset`` [rad] (zeros if empty). p = 2
    with no offset is :func:`paper_trajectory` exactly."""
    base = paper_trajectory()
    comps = []
    for k in range(p):
        shift = (k // 2) * PAPER_FAMILY_SHIFT_S
        comps.append(tuple(Sinusoid(c.amplitude, c.frequency, c.phase + c.frequency * shift) if shift else c
                           for c in base.components[k % 2]))
    return SumOfSinusoids(tuple(float(x) for x in offset) or (0.0,) * p, tuple(comps))


def constant_pose(q: tuple[float, ...]) -> SumOfSinusoids:
    """A leader that stands still at q [rad]."""
    return SumOfSinusoids(offset=tuple(float(x) for x in q), components=tuple(() for _ in q))
