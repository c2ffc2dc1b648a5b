"""The model-independent control law, sign form (eq:claw_track_sign) and continuous form
(eq:claw_track_sig), free of ROS and of any agent's model: it reads only the agent's own
q_i, dq_i, its own leader estimate, and what its G_A in-neighbours sent.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass


class GainError(ValueError):
    """A controller or observer gain is outside the range the paper allows."""


@dataclass(frozen=True)
class ControllerGains:
    """mu [s], eta [N m/rad per unit weight], beta [N m]; epsilon [-] selects eq:claw_track_sig.

    ``epsilon=None`` is the discontinuous controller eq:claw_track_sign.
    """

    mu: float
    eta: float
    beta: float
    epsilon: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mu) and self.mu > 0):
            raise GainError(f"controller gain mu must be positive and finite, got {self.mu!r}")
        # eta = 0 or beta = 0 is not the paper's controller; allowed for the ablation variants
        # that show what each term does (scenarios/variants/).
        for name in ("eta", "beta"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise GainError(f"controller gain {name} must be non-negative and finite, got {v!r}")
        if self.epsilon is not None and not (math.isfinite(self.epsilon) and self.epsilon > 0):
            raise GainError(f"controller epsilon must be positive and finite or none, got {self.epsilon!r}")


@dataclass(frozen=True)
class ConsensusInput:
    """The G_A part of the law, reduced once per sample period from the held neighbour states.

    ``weight_sum`` is sum_j a_ij [-]; ``weighted_target`` is sum_j a_ij (q_j + mu dq_j) [rad],
    shape (p,). With these, eta sum_j a_ij ((q_i - q_j) + mu (dq_i - dq_j)) =
    eta (weight_sum (q_i + mu dq_i) - weighted_target) for the fresh q_i of every physics step.
    """

    weight_sum: float
    weighted_target: tuple[float, ...]


def reduce_consensus(neighbours: Iterable[tuple[float, Sequence[float], Sequence[float]]], mu: float,
                     dof: int) -> ConsensusInput:
    """Fold (a_ij, q_j, dq_j) of the G_A in-neighbours into a :class:`ConsensusInput`."""
    total = 0.0
    target = [0.0] * dof
    for weight, q_j, dq_j in neighbours:
        total += weight
        for k in range(dof):
            target[k] += weight * (q_j[k] + mu * dq_j[k])
    return ConsensusInput(total, tuple(target))


def control_torque(q: Sequence[float], dq: Sequence[float], r_hat: Sequence[float],
                   v_hat: Sequence[float], consensus: ConsensusInput,
                   gains: ControllerGains) -> tuple[float, ...]:
    """tau_i [N m], shape (p,), of eq:claw_track_sign (epsilon None) or eq:claw_track_sig."""
    mu, eta, beta = gains.mu, gains.eta, gains.beta
    p = len(q)
    if p == 2 and gains.epsilon is None:
        # The two-joint arm with the sign law, unrolled: called at every physics step (the same
        # operations in the same order as below, so the same bits).
        s0 = (q[0] - r_hat[0]) + mu * (dq[0] - v_hat[0])
        s1 = (q[1] - r_hat[1]) + mu * (dq[1] - v_hat[1])
        w = consensus.weight_sum
        target = consensus.weighted_target
        return (-eta * (w * (q[0] + mu * dq[0]) - target[0])
                - beta * (1.0 if s0 > 0.0 else (-1.0 if s0 < 0.0 else 0.0)),
                -eta * (w * (q[1] + mu * dq[1]) - target[1])
                - beta * (1.0 if s1 > 0.0 else (-1.0 if s1 < 0.0 else 0.0)))
    sliding = [(q[k] - r_hat[k]) + mu * (dq[k] - v_hat[k]) for k in range(p)]
    if gains.epsilon is None:
        robust = [1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0) for s in sliding]
    else:
        scale = 1.0 / (math.sqrt(sum(s * s for s in sliding)) + gains.epsilon)
        robust = [s * scale for s in sliding]
    w = consensus.weight_sum
    target = consensus.weighted_target
    return tuple(-eta * (w * (q[k] + mu * dq[k]) - target[k]) - beta * robust[k] for k in range(p))
