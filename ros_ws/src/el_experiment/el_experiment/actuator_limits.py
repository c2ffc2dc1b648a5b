"""The torque a scenario's gains command, against its actuators' ratings, free of ROS.

The paper's proof assumes the actuators apply whatever the controller commands. A robot's
joints are rated (the URDF's ``<limit effort>``), and a run saturates there (el_core.follower).
Two numbers per agent and joint say how far the gains are from the ratings:

* at t = 0, exactly: the law eq:claw_track_sign (or eq:claw_track_sig) at the initial states,
  estimates and the first sensing graph;
* over the run, a bound: inside the theory's invariant set ||q~|| <= X, ||dq~|| <= Y (Section
  subsec:IC_bound; q~ the stacked errors to the leader), each joint's error to any agent is
  at most X and Y, so |q_i - q_j| + mu |dq_i - dq_j| <= 2 (X + mu Y) (X + mu Y to the leader), and
  |tau_i,k| <= eta sum_j a_ij c_ij (X + mu Y) + beta, c_ij = 1 for j = 0 and 2 otherwise, at
  most over the sensing graphs. It holds only where the theory's conditions hold.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from el_core.controller import ControllerGains, control_torque
from el_core.follower import AgentSample, gather_held_inputs, leader_sample
from el_experiment.gain_design import Gains, initial_bounds
from el_experiment.gains import STEP_PER_DAMPING_TIME, ScenarioTheory
from el_experiment.scenario import Scenario


@dataclass(frozen=True)
class JointTorque:
    """One joint of one agent: its rating [N m] (None: none), the |torque| its gains command at
    t = 0 and the bound over the run [N m]."""

    agent_id: int
    joint: str
    limit: float | None
    at_start: float
    bound: float

    @property
    def start_within(self) -> bool:
        return self.limit is None or self.at_start <= self.limit

    @property
    def bound_within(self) -> bool:
        return self.limit is None or self.bound <= self.limit


def _initial_samples(sc: Scenario) -> dict[int, AgentSample]:
    samples = {a.agent_id: AgentSample(a.agent_id, 0, a.q0, a.dq0, (0.0,) * a.model.dof, a.r_hat0, a.v_hat0)
               for a in sc.agents}
    samples[0] = leader_sample(0, sc.leader.position(0.0), sc.leader.velocity(0.0))
    return samples


def torques_at_start(sc: Scenario, gains: Gains) -> dict[int, tuple[float, ...]]:
    """Each agent's |tau| [N m] per joint at t = 0 under ``gains`` (the scenario's epsilon)."""
    samples = _initial_samples(sc)
    law = ControllerGains(gains.mu, gains.eta, gains.beta, sc.controller.epsilon)
    sensing, estimate = sc.topology.sensing_edges(0), sc.topology.estimate_edges(0)
    out = {}
    for a in sc.agents:
        held = gather_held_inputs(a.agent_id, sensing, estimate, samples, gains.mu, a.model.dof)
        tau = control_torque(a.q0, a.dq0, a.r_hat0, a.v_hat0, held.consensus, law)
        out[a.agent_id] = tuple(abs(x) for x in tau)
    return out


def _weighted_reach(sc: Scenario, agent_id: int) -> float:
    """max over the sensing graphs of sum_j a_ij c_ij (c_ij: 1 from the leader, 2 otherwise)."""
    return max(sum(e.weight * (1.0 if e.source == 0 else 2.0) for e in g.in_edges(agent_id))
               for g in sc.topology.sensing)


def invariant_bound(sc: Scenario, theory: ScenarioTheory, gains: Gains) -> dict[int, float]:
    """Each agent's bound [N m] on any joint's |tau| inside the invariant set (module docstring)."""
    bounds = [initial_bounds(theory.bounds, g, gains.eta, theory.options) for g in theory.graphs]
    x, y = max(b.x_cal for b in bounds), max(b.y_cal for b in bounds)
    return {a.agent_id: gains.eta * _weighted_reach(sc, a.agent_id) * (x + gains.mu * y) + gains.beta
            for a in sc.agents}


def joint_torques(sc: Scenario, theory: ScenarioTheory, gains: Gains) -> list[JointTorque]:
    """Every agent's and joint's :class:`JointTorque` under ``gains``."""
    start, bound = torques_at_start(sc, gains), invariant_bound(sc, theory, gains)
    out = []
    for a in sc.agents:
        limits: Sequence[float | None] = a.effort_limit or (None,) * a.model.dof
        for k, name in enumerate(a.model.joint_names):
            out.append(JointTorque(a.agent_id, name, limits[k], start[a.agent_id][k], bound[a.agent_id]))
    return out


def format_torques(rows: Sequence[JointTorque], conditions_hold: bool) -> str:
    """The table `scripts/el gains` prints: per agent and joint, rating against commanded torque."""
    head = f"{'agent':>5} {'joint':<28} {'rating':>10} {'at t = 0':>10} {'bound':>12}  within"
    lines = ["actuators: the |torque| the gains command [N m] at t = 0 (exact) and over the run (the bound "
             "inside the theory's invariant set, eta sum_j a_ij c_ij (X + mu Y) + beta), against each joint's "
             "rating (<limit effort>)", head, "-" * len(head)]
    for r in rows:
        rating = "none" if r.limit is None else f"{r.limit:.4g}"
        within = "-" if r.limit is None else ("yes" if r.bound_within else "at t = 0" if r.start_within else "NO")
        lines.append(f"{r.agent_id:>5} {r.joint[:28]:<28} {rating:>10} {r.at_start:>10.4g} {r.bound:>12.4g}  {within}")
    rated = [(r, r.limit) for r in rows if r.limit is not None]
    if rated:
        worst, limit = max(rated, key=lambda rl: rl[0].at_start / rl[1])
        lines.append(f"largest at t = 0: {worst.at_start / limit:.3g} x the rating (agent {worst.agent_id}, "
                     f"{worst.joint}); where it is above 1 the run saturates and applies the rating")
        lines.append("the proof assumes no saturation: " + (
            "with every commanded torque within its rating, the theory's conditions are what holds" if
            all(r.bound_within for r, _ in rated) and conditions_hold else
            "where a joint saturates, no condition above is a guarantee (they assume the commanded torque acts)"))
    return "\n".join(lines)


BETA_SHARE = 0.5
"""--within-limits: the share of the smallest rating the sign term beta takes, so that it fits
every joint; the rest of each rating is the linear term's."""
TRACKING_TOLERANCE_RAD = 0.01
"""--within-limits: the joint error at which the linear term alone holds the heaviest arm's
gravity bound (k_g of el_core.models, less beta): it sets eta's stiffness."""
TARGET_PHYSICS_STEP_S = 5e-5
"""--within-limits: the physics step the damping eta mu sum_j a_ij must be resolved at (half the
paper's 0.1 ms); it sets mu. A 40 s run of a 6- or 7-joint team then takes about 100 s."""


def _significant(x: float, up: bool, digits: int = 3) -> float:
    if x <= 0 or not math.isfinite(x):
        return x
    exponent = math.floor(math.log10(x)) - digits + 1
    scaled = x / 10.0 ** exponent
    # Written as text and read back, so that a file shows 0.0605 and not 0.060500000000000005.
    return float(f"{math.ceil(scaled - 1e-9) if up else math.floor(scaled + 1e-9)}e{exponent}")


def _significant_floor(x: float, digits: int = 3) -> float:
    return _significant(x, False, digits)


def _in_weights(sc: Scenario, agent_id: int) -> tuple[float, float]:
    """(smallest, largest) over the sensing graphs of agent ``agent_id``'s in-weight sum_j a_ij."""
    weights = [sum(e.weight for e in g.in_edges(agent_id)) for g in sc.topology.sensing]
    return min(weights), max(weights)


def design_within_limits(sc: Scenario, designed: Gains) -> Gains:
    """Gains for actuators with ratings, from ``designed`` (Remark rem:gain_design), for a team
    with ratings (unchanged without):

    * beta = BETA_SHARE of the smallest rating (at most the designed beta): the sign term fits
      every joint, so in tracking the commanded torque is what the arm needs plus beta;
    * eta: the linear term alone holds each arm's gravity bound k_g (less beta) at
      TRACKING_TOLERANCE_RAD through its smallest in-weight: eta = max_i (k_g,i - beta) /
      (w_min,i tol), rounded up to 3 significant figures;
    * mu: the largest value (at most the designed mu) whose damping eta mu w_max,i on the
      smallest inertia k_m,i TARGET_PHYSICS_STEP_S resolves as the reference experiment does
      (el_experiment.gains.STEP_PER_DAMPING_TIME), rounded down.

    A transient (the start, the G_B outage) still commands more than the ratings and saturates:
    the proof's conditions fail by the amounts scripts/el gains prints."""
    ratings = [x for a in sc.agents if a.effort_limit is not None for x in a.effort_limit]
    if not ratings:
        return designed
    beta = min(designed.beta, _significant_floor(BETA_SHARE * min(ratings)))
    need = max((a.model.bounds().k_g - beta) / (_in_weights(sc, a.agent_id)[0] * TRACKING_TOLERANCE_RAD)
               for a in sc.agents)
    eta = max(_significant(need, True), 1.0)
    mu = min(STEP_PER_DAMPING_TIME * a.model.bounds().k_m / (eta * _in_weights(sc, a.agent_id)[1]
                                                               * TARGET_PHYSICS_STEP_S) for a in sc.agents)
    return Gains(min(designed.mu, _significant_floor(mu)), eta, beta, designed.omega2, designed.omega1)
