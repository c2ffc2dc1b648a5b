"""One agent's simulated plant: its arm, its disturbance and the fixed-step integrator."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from el_core.models import EulerLagrangeModel


@dataclass(frozen=True)
class SinusoidalDisturbance:
    """zeta(t)_k = amplitude_k sin(frequency_k t + phase_k) [N m], one entry per joint.

    The paper's zeta_i(t) = [sin(0.1 i t), cos(0.1 i t)] is ``amplitude=(1, 1)``,
    ``frequency=(0.1 i, 0.1 i)`` [rad/s], ``phase=(0, pi/2)`` [rad].
    """

    amplitude: tuple[float, ...]
    frequency: tuple[float, ...]
    phase: tuple[float, ...]

    @classmethod
    def paper(cls, agent_index: int, dof: int = 2) -> SinusoidalDisturbance:
        """The paper's, and for p joints its family: unit sines and cosines alternating."""
        w = 0.1 * agent_index
        return cls((1.0,) * dof, (w,) * dof, tuple(0.0 if k % 2 == 0 else math.pi / 2.0 for k in range(dof)))

    @classmethod
    def none(cls, dof: int = 2) -> SinusoidalDisturbance:
        return cls((0.0,) * dof, (0.0,) * dof, (0.0,) * dof)

    def __call__(self, t: float) -> tuple[float, ...]:
        """zeta(t) [N m] at time t [s]."""
        a, w, p = self.amplitude, self.frequency, self.phase
        if len(a) == 2:
            # The two-joint arm, unrolled: called at every physics step (the same operations).
            return (a[0] * math.sin(w[0] * t + p[0]), a[1] * math.sin(w[1] * t + p[1]))
        return tuple(ak * math.sin(wk * t + pk) for ak, wk, pk in zip(a, w, p))

    def bound(self) -> float:
        """sup_t ||zeta(t)||_2 [N m] (k_zeta of P5 for this agent)."""
        return math.sqrt(sum(a * a for a in self.amplitude))


def semi_implicit_euler_step(model: EulerLagrangeModel, q: Sequence[float], dq: Sequence[float],
                             tau: Sequence[float], zeta: Sequence[float], dt: float
                             ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Advance an arm by one physics step dt [s] with torque tau and disturbance zeta held.

    Scheme: semi-implicit (symplectic) Euler, ``dq+ = dq + dt ddq(q, dq)``, ``q+ = q + dt dq+``.
    Why this one: the control torque is discontinuous (the sign term) and is recomputed once per
    physics step from the fresh state, so a higher-order scheme buys no order of accuracy across
    the switching surface, while costing 4 force evaluations; the symplectic update keeps the
    energy of the free arm bounded instead of drifting (tests/test_dynamics.py checks it), and one
    evaluation per step is what lets 0.1 ms steps run at more than real time in plain Python.
    """
    ddq = model.forward_dynamics(q, dq, [t - z for t, z in zip(tau, zeta)])
    v = tuple(x + dt * a for x, a in zip(dq, ddq))
    return tuple(x + dt * w for x, w in zip(q, v)), v
