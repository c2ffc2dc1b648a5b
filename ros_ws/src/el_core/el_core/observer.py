"""Finite-time distributed observer of the leader's state (eq:dist_observer), free of ROS.

Agent i keeps (r_hat_i, v_hat_i) and, every observer period h, takes one explicit Euler step of

    r_hat_i' = v_hat_i - omega1 sgn(sum_j b_ij (r_hat_i - r_hat_j))
    v_hat_i' =         - omega2 sgn(sum_j b_ij (v_hat_i - v_hat_j))

over the estimates its G_B in-neighbours sent at the same sample time (j = 0 is the leader's
true q0, dq0). With no in-neighbour the sums vanish, sgn(0) = 0, and the estimate drifts at its
own v_hat, as the paper's equations say.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass


def sgn(x: float) -> float:
    """Signum with sgn(0) = 0 [-]."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@dataclass(frozen=True)
class ObserverGains:
    """omega1 [rad/s] and omega2 [rad/s^2] of eq:dist_observer, both > 0."""

    omega1: float
    omega2: float


@dataclass(frozen=True)
class EstimateSample:
    """A neighbour's leader estimate at one sample time: r_hat [rad], v_hat [rad/s], shape (p,)."""

    r_hat: tuple[float, ...]
    v_hat: tuple[float, ...]


def observer_step(r_hat: Sequence[float], v_hat: Sequence[float],
                  neighbours: Iterable[tuple[float, EstimateSample]],
                  gains: ObserverGains, h: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """One observer period h [s]: returns (r_hat, v_hat) at t + h.

    ``neighbours`` are (b_ij, estimate_j) for the G_B in-neighbours in force at t.
    """
    p = len(r_hat)
    sum_r = [0.0] * p
    sum_v = [0.0] * p
    for weight, est in neighbours:
        for k in range(p):
            sum_r[k] += weight * (r_hat[k] - est.r_hat[k])
            sum_v[k] += weight * (v_hat[k] - est.v_hat[k])
    new_r = tuple(r_hat[k] + h * (v_hat[k] - gains.omega1 * sgn(sum_r[k])) for k in range(p))
    new_v = tuple(v_hat[k] - h * gains.omega2 * sgn(sum_v[k]) for k in range(p))
    return new_r, new_v
