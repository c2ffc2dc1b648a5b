"""The theory's own numbers the claims are measured against (docs/analysis.md, "Claims against
the theory"), from the scenario's gains, graphs and arms.

- :func:`outage_ball_bound`: the ball the consensus term holds the followers in while G_B is
  empty, the closed loop's settled deflection under the worst load the outage leaves;
- :func:`observer_time_estimate`: how long the observers take to re-converge once G_B returns,
  hop by hop down the estimate graphs;
- :func:`omega_radius`: the residual ball Omega of the continuous law eq:claw_track_sig.
"""
from __future__ import annotations

import math

import numpy as np

from el_experiment.scenario import Scenario


def _leader_extremes(sc: Scenario, window: tuple[float, float], step: float = 1e-2) -> tuple[float, float]:
    """(max ||dq0||, max ||ddq0||) over ``window`` [s]: sampled every ``step`` and raised by the
    next derivative's bound times step / 2, so each bounds its supremum over the window."""
    ts = np.arange(window[0], window[1] + step / 2, step)
    comps = sc.leader.components
    acc_bound = math.sqrt(sum(sum(abs(c.amplitude) * c.frequency ** 2 for c in cs) ** 2 for cs in comps))
    jerk_bound = math.sqrt(sum(sum(abs(c.amplitude) * abs(c.frequency) ** 3 for c in cs) ** 2 for cs in comps))
    v0 = max(float(np.linalg.norm(sc.leader.velocity(t))) for t in ts) + acc_bound * step / 2
    a0 = max(float(np.linalg.norm(sc.leader.acceleration(t))) for t in ts) + jerk_bound * step / 2
    return v0, a0


def outage_load(sc: Scenario, window: tuple[float, float]) -> np.ndarray:
    """Per agent, the largest generalised force [N m] that can act on its tracking error while
    G_B is empty: the sign term pushing toward a stale estimate (beta per joint, so beta sqrt(p)),
    gravity, the disturbance, and the leader's own motion seen by the arm (M ddq0 and C dq0)."""
    v0, a0 = _leader_extremes(sc, window)
    beta, p = sc.controller.beta, len(sc.agents[0].q0)
    out = []
    for a in sc.agents:
        b = a.model.bounds()
        out.append(beta * math.sqrt(p) + b.k_g + a.disturbance.bound() + a.model.friction_bound() + b.k_M * a0
                   + b.k_C * v0 ** 2)
    return np.array(out)


def outage_ball_bound(sc: Scenario, window: tuple[float, float]) -> float:
    """The stacked ||q - q0|| [rad] the consensus term holds the followers to during an outage
    of G_B over ``window`` [s]; inf when nothing holds them (eta = 0, or a G_A,j without a
    spanning tree from the leader).

    The closed loop (eq:network_system) is M q~'' + C q~' + eta (L22 (x) I)(q~ + mu q~') = -w with
    the load w of :func:`outage_load`. Held at its worst, w settles the loop where
    eta (L22 (x) I) q~ = -w, so ||q~|| <= ||L22^-1||_2 ||w||_2 / eta for the G_A,j in force whose
    inverse is largest. A settled deflection, not a Lyapunov bound: the proof's region X bounds
    the same quantity only some hundred times more loosely (docs/analysis.md).
    """
    eta = sc.controller.eta
    if eta <= 0:
        return math.inf
    worst = 0.0
    for j in sorted(set(sc.topology.order)):
        l22 = sc.topology.sensing[j - 1].l22()
        if abs(np.linalg.det(l22)) < 1e-12:
            return math.inf
        worst = max(worst, float(np.linalg.norm(np.linalg.inv(l22), 2)))
    return worst * float(np.linalg.norm(outage_load(sc, window))) / eta


def observer_time_estimate(sc: Scenario, e_v: float, e_r: float, depth: int, window: tuple[float, float]) -> float:
    """The time [s] the observers take to re-converge from velocity and position estimate errors
    ``e_v`` [rad/s], ``e_r`` [rad] (largest joint), ``depth`` hops of G_B from the leader.

    Once an agent's in-neighbours are exact, eq:observer_vel moves each joint of its error
    toward zero at least at omega_2 - max |ddq0|, and eq:observer_pos at omega_1: hop by hop,
    T1 ~ depth (e_v / (omega_2 - a) + e_r / omega_1). inf when omega_2 does not exceed the
    leader's joint acceleration (the velocity estimate cannot catch up)."""
    o = sc.observer
    a = sc.leader.acceleration_component_bound(window[1], step=1e-2)
    if o.omega2 <= a:
        return math.inf
    return depth * (e_v / (o.omega2 - a) + e_r / o.omega1)


def omega_radius(sc: Scenario, decay_rate: float, c_min: float, gamma_min: float) -> float:
    """The radius [rad, stacked (q~, q~')] of the continuous law's residual ball Omega:
    (beta gamma n epsilon / (psi lambda_min(N_mu)))^(1/2); inf without a positive decay rate psi."""
    eps = sc.controller.epsilon
    if eps is None or not decay_rate > 0 or not c_min > 0:
        return math.inf
    return math.sqrt(sc.controller.beta * gamma_min * len(sc.agents) * eps / (decay_rate * c_min))
