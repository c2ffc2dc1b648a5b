"""One follower agent as a deterministic step function, free of ROS and of any clock.

The caller hands in the sample index k and what the agent's in-neighbours sent at t_k; the core
never reads a clock, so the in-process reference run and the ROS 2 node (lockstep or real time)
run exactly this code. Sampling semantics (docs/experiment.md, "Time"): at t_k = k h the agent samples
and sends its own state and estimate; neighbour data received for t_k is held until t_(k+1);
the arm is integrated in physics steps dt = h / substeps, its torque recomputed at each from
the fresh own state and the held neighbour data.
"""
from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from el_core import native
from el_core.control_laws import ControlLaw, LawError, LawInput, applied_torque
from el_core.controller import ConsensusInput, ControllerGains, control_torque, reduce_consensus
from el_core.models import EulerLagrangeModel, TwoLinkArm
from el_core.models.base import ModelError
from el_core.models.urdf import UrdfModel
from el_core.mujoco_plant import MujocoPlant
from el_core.observer import EstimateSample, ObserverGains, observer_step
from el_core.plant import SinusoidalDisturbance


@dataclass(frozen=True)
class AgentSpec:
    """One follower as a scenario describes it: id i >= 1, its plant model, initial state q0 [rad],
    dq0 [rad/s], initial leader estimate r_hat0 [rad], v_hat0 [rad/s] (each shape (p,)), disturbance;
    ``effort_limit`` [N m], shape (p,): each actuator's rating, at which the applied torque
    saturates (None: the arm applies whatever the controller commands); ``engine``: what
    integrates a URDF arm, one of :data:`ENGINES` (model: pinocchio's tree by el_core.native or
    the Python loop; mujoco: el_core.mujoco_plant); ``control_steps``: physics steps per control
    period, over which the law's torque is held (1: recomputed at every physics step); ``process``:
    where the plant runs, one of el_core.outside_plant.PROCESSES."""

    agent_id: int
    model: EulerLagrangeModel
    q0: tuple[float, ...]
    dq0: tuple[float, ...]
    r_hat0: tuple[float, ...]
    v_hat0: tuple[float, ...]
    disturbance: SinusoidalDisturbance
    effort_limit: tuple[float, ...] | None = None
    engine: str = "model"
    control_steps: int = 1
    process: str = "node"


ENGINES = ("model", "mujoco")


@dataclass(frozen=True)
class AgentSample:
    """What agent ``agent_id`` sends at t_k = k h.

    q [rad], dq [rad/s], shape (p,); ``effort`` [N m] is the mean torque applied over
    [t_(k-1), t_k) (zero at k = 0): the impulse delivered over the period divided by h, which is
    what a torque sensor behind a one-period filter reads. r_hat [rad], v_hat [rad/s] are the
    agent's leader estimate at t_k. ``commanded`` [N m]: for an agent with effort limits, the
    mean torque the controller commanded over the same period (``effort`` is then what the
    saturated actuators applied); empty for an agent without limits, whose effort is both.
    ``law_state``: a plugin law's own state at t_k (el_core.control_laws.ControlLaw.state), which
    the agent journals and never sends; empty for a law without one.
    """

    agent_id: int
    k: int
    q: tuple[float, ...]
    dq: tuple[float, ...]
    effort: tuple[float, ...]
    r_hat: tuple[float, ...]
    v_hat: tuple[float, ...]
    commanded: tuple[float, ...] = ()
    law_state: tuple[float, ...] = ()

    @property
    def estimate(self) -> EstimateSample:
        return EstimateSample(self.r_hat, self.v_hat)


@dataclass(frozen=True)
class HeldInputs:
    """Neighbour data held over [t_k, t_(k+1)).

    ``consensus``: the G_A neighbours reduced (see :class:`ConsensusInput`);
    ``estimates``: (b_ij, estimate_j) for the G_B neighbours, the leader's true state as j = 0.
    """

    consensus: ConsensusInput
    estimates: tuple[tuple[float, EstimateSample], ...]
    sensing: tuple[tuple[float, tuple[float, ...], tuple[float, ...]], ...] = ()
    """(a_ij, q_j, dq_j) of the G_A neighbours as they came: what a plugin law reads."""


class FollowerCore:
    """Agent i's own arm, observer and controller.

    Parameters
    ----------
    agent_id : int
        i >= 1.
    model : EulerLagrangeModel
        The plant this process simulates. Only the plant step reads it, never the controller.
    disturbance : SinusoidalDisturbance
        zeta_i(t) [N m].
    q0, dq0 : sequence of float
        Initial q [rad] and dq [rad/s], shape (p,).
    r_hat0, v_hat0 : sequence of float
        Initial leader estimate [rad], [rad/s], shape (p,).
    controller, observer : gains
    period : float
        Communication and observer period h [s].
    substeps : int
        Physics steps per period (dt = h / substeps).
    effort_limit : sequence of float or None
        Each actuator's rating [N m], shape (p,): the applied torque is the commanded one
        clipped to it at every physics step. None: no limit.
    engine : str
        One of :data:`ENGINES`; mujoco needs a URDF model.
    control_steps : int
        Physics steps per control period (dividing ``substeps``): the law's torque is computed
        at the first and held over the rest. Above 1 it needs a URDF model.
    """

    def __init__(self, agent_id: int, model: EulerLagrangeModel, disturbance: SinusoidalDisturbance,
                 q0: Sequence[float], dq0: Sequence[float], r_hat0: Sequence[float],
                 v_hat0: Sequence[float], controller: ControllerGains, observer: ObserverGains,
                 period: float, substeps: int, effort_limit: Sequence[float] | None = None,
                 engine: str = "model", control_steps: int = 1, law: ControlLaw | None = None) -> None:
        self.agent_id = agent_id
        self._model = model
        self._disturbance = disturbance
        self._controller = controller
        self._observer = observer
        self._period = period
        self._substeps = substeps
        self._dt = period / substeps
        self.k = 0
        self.q = tuple(float(x) for x in q0)
        self.dq = tuple(float(x) for x in dq0)
        self.r_hat = tuple(float(x) for x in r_hat0)
        self.v_hat = tuple(float(x) for x in v_hat0)
        self.effort = (0.0,) * len(self.q)
        self.effort_limit = tuple(float(x) for x in effort_limit) if effort_limit is not None else None
        self.commanded: tuple[float, ...] = self.effort if self.effort_limit is not None else ()
        self._substeps_of = period_substeps(model, disturbance, controller)
        self._urdf_period = plant_period(model, disturbance, self.effort_limit, engine, self._dt)
        self._hold = control_steps
        self._law = law
        if control_steps < 1 or substeps % control_steps:
            raise ModelError(f"a control period of {control_steps} physics steps does not divide the {substeps} "
                             "of a communication period")
        if control_steps > 1 and self._urdf_period is None:
            raise ModelError("a control period longer than the physics step needs a URDF model (the two-link arm "
                             "recomputes its torque at every physics step; the paper's arms as URDF: "
                             "scenarios/robots/urdf)")

    @property
    def controller_report(self) -> dict:
        """Which law this agent runs and whether it uses a model of its plant (its nominal one)."""
        law = self._law
        if law is None:
            return {"type": "sign" if self._controller.epsilon is None else "continuous", "uses_model": False}
        return {"type": law.name, "uses_model": law.model is not None, "citation": law.citation}

    def sample(self) -> AgentSample:
        """The agent's sample at the current t_k."""
        return AgentSample(self.agent_id, self.k, self.q, self.dq, self.effort, self.r_hat, self.v_hat,
                           self.commanded, self._law.state() if self._law is not None else ())

    @property
    def gains(self) -> tuple[ControllerGains, ObserverGains]:
        return self._controller, self._observer

    def set_gains(self, controller: ControllerGains, observer: ObserverGains) -> None:
        """New controller and observer gains, used from the next :meth:`step` on (a live change)."""
        self._controller, self._observer = controller, observer
        self._substeps_of = period_substeps(self._model, self._disturbance, controller)

    def set_law_values(self, values: Mapping[str, float]) -> None:
        """New values of the plugin law's live parameters (checked), used from the next :meth:`step` on."""
        if values:
            if self._law is None:
                raise LawError(f"the paper's law has no parameters {', '.join(values)}")
            self._law.set_values(values)

    def resume(self, s: AgentSample) -> None:
        """Continue from an earlier sample of this agent (a restarted process): t_k, the arm's
        q, dq, the effort sent with it, the leader estimate and a plugin law's own state are all the
        state there is."""
        self.k = s.k
        self.q, self.dq, self.effort = tuple(s.q), tuple(s.dq), tuple(s.effort)
        self.r_hat, self.v_hat = tuple(s.r_hat), tuple(s.v_hat)
        if self.effort_limit is not None:
            self.commanded = tuple(s.commanded) or self.effort
        if self._law is not None and s.law_state:
            self._law.restore(s.law_state)

    @property
    def law_state_size(self) -> int:
        """How many numbers the law's own state is (0: none): what each journal record adds."""
        return len(self._law.state()) if self._law is not None else 0

    def set_estimate(self, r_hat: Sequence[float], v_hat: Sequence[float]) -> None:
        """Overwrite the leader estimate [rad], [rad/s]: a reference run's ``observer.bypass``
        (el_experiment.reference), never used by a distributed run."""
        self.r_hat = tuple(float(x) for x in r_hat)
        self.v_hat = tuple(float(x) for x in v_hat)

    def _law_period(self, law: ControlLaw, r_hat: tuple, v_hat: tuple, held: HeldInputs, t_k: float
                    ) -> tuple[tuple, tuple, tuple, tuple]:
        if isinstance(self._urdf_period, MujocoPlant):
            return mujoco_law_substeps(self._urdf_period, law, self.q, self.dq, r_hat, v_hat, held, t_k, self._dt,
                                       self._substeps, self._hold)
        return law_substeps(self._model, self._disturbance, self.effort_limit, law, self.q, self.dq, r_hat, v_hat,
                            held, t_k, self._dt, self._substeps, self._hold)

    def step(self, held: HeldInputs) -> AgentSample:
        """Advance from t_k to t_(k+1) on the held inputs; returns the new sample."""
        t_k = self.k * self._period
        r_hat, v_hat = self.r_hat, self.v_hat
        next_r, next_v = observer_step(r_hat, v_hat, held.estimates, self._observer, self._period)
        if self._law is not None:
            q, dq, impulse, commanded = self._law_period(self._law, r_hat, v_hat, held, t_k)
            if self.effort_limit is not None:
                self.commanded = tuple(x / self._substeps for x in commanded)
        elif self._urdf_period is not None:
            q, dq, impulse, commanded = self._urdf_period(
                self.q, self.dq, r_hat, v_hat, held.consensus, self._controller, t_k, self._dt, self._substeps,
                self._hold)
            if self.effort_limit is not None:
                self.commanded = tuple(x / self._substeps for x in commanded)
        elif self.effort_limit is None:
            q, dq, impulse = self._substeps_of(
                self._model, self._disturbance, self.q, self.dq, r_hat, v_hat, held.consensus,
                self._controller, t_k, self._dt, self._substeps)
        else:
            q, dq, impulse, commanded = limited_substeps(
                self._model, self._disturbance, self.effort_limit, self.q, self.dq, r_hat, v_hat, held.consensus,
                self._controller, t_k, self._dt, self._substeps)
            self.commanded = tuple(x / self._substeps for x in commanded)
        self.q, self.dq = q, dq
        self.r_hat, self.v_hat = next_r, next_v
        self.effort = tuple(x / self._substeps for x in impulse)
        self.k += 1
        return self.sample()


def joint_substeps(model: EulerLagrangeModel, disturbance: SinusoidalDisturbance, q: tuple, dq: tuple,
                   r_hat: tuple, v_hat: tuple, consensus: ConsensusInput, controller: ControllerGains,
                   t_k: float, dt: float, substeps: int) -> tuple[tuple, tuple, tuple]:
    """The physics steps of one period for any model of p joints and either control law: each
    step recomputes tau from the fresh q, dq and the held inputs, then takes one
    :func:`el_core.plant.semi_implicit_euler_step` on ``model.forward_dynamics``.

    Returns q [rad], dq [rad/s] at t_k + substeps dt and the sums of tau [N m] over the steps."""
    impulse = [0.0] * len(q)
    dynamics = model.forward_dynamics
    for s in range(substeps):
        tau = control_torque(q, dq, r_hat, v_hat, consensus, controller)
        zeta = disturbance(t_k + s * dt)
        ddq = dynamics(q, dq, [t - z for t, z in zip(tau, zeta)])
        dq = tuple(v + dt * a for v, a in zip(dq, ddq))
        q = tuple(x + dt * v for x, v in zip(q, dq))
        impulse = [i + t for i, t in zip(impulse, tau)]
    return q, dq, tuple(impulse)


def limited_substeps(model: EulerLagrangeModel, disturbance: SinusoidalDisturbance, limit: tuple[float, ...],
                     q: tuple, dq: tuple, r_hat: tuple, v_hat: tuple, consensus: ConsensusInput,
                     controller: ControllerGains, t_k: float, dt: float, substeps: int
                     ) -> tuple[tuple, tuple, tuple, tuple]:
    """:func:`joint_substeps` with actuators rated ``limit`` [N m], shape (p,): at each physics
    step the commanded tau is clipped to [-limit, limit] before it acts (an actuator's torque
    saturation). A torque within the limits is applied as it is, bit for bit.

    Returns q [rad], dq [rad/s] at t_k + substeps dt, and the sums over the steps of the applied
    and of the commanded tau [N m]."""
    applied = [0.0] * len(q)
    commanded = [0.0] * len(q)
    dynamics = model.forward_dynamics
    for s in range(substeps):
        tau = control_torque(q, dq, r_hat, v_hat, consensus, controller)
        u = [c if -lim <= c <= lim else (lim if c > lim else -lim) for c, lim in zip(tau, limit)]
        zeta = disturbance(t_k + s * dt)
        ddq = dynamics(q, dq, [a - z for a, z in zip(u, zeta)])
        dq = tuple(v + dt * a for v, a in zip(dq, ddq))
        q = tuple(x + dt * v for x, v in zip(q, dq))
        applied = [i + a for i, a in zip(applied, u)]
        commanded = [i + c for i, c in zip(commanded, tau)]
    return q, dq, tuple(applied), tuple(commanded)


def urdf_substeps(model: UrdfModel, disturbance: SinusoidalDisturbance, limit: tuple[float, ...] | None,
                  q: tuple, dq: tuple, r_hat: tuple, v_hat: tuple, consensus: ConsensusInput,
                  controller: ControllerGains, t_k: float, dt: float, substeps: int, hold: int = 1
                  ) -> tuple[tuple, tuple, tuple, tuple]:
    """:func:`limited_substeps` (``limit`` None: :func:`joint_substeps`) for a URDF model, fused:
    the same floating-point operations in the same order as control_torque, the saturation, the
    disturbance and UrdfModel.forward_dynamics composed (tests/test_actuators.py checks the bits),
    without their calls, generators and tuples; pinocchio's ABA is then most of a step.

    Returns q [rad], dq [rad/s] at t_k + substeps dt, and the sums over the steps of the applied
    and of the commanded tau [N m]. The law is computed at every ``hold``-th step and its torque
    held in between (a controller's period of ``hold`` physics steps)."""
    aba, pin_model, pin_data, viscous, coulomb = model.dynamics_parts()
    p = len(q)
    joints = range(p)
    mu, eta, beta, epsilon = controller.mu, controller.eta, controller.beta, controller.epsilon
    w, target = consensus.weight_sum, consensus.weighted_target
    amp, freq, phase = disturbance.amplitude, disturbance.frequency, disturbance.phase
    sin, sqrt = math.sin, math.sqrt
    qs, dqs = list(q), list(dq)
    applied, commanded = [0.0] * p, [0.0] * p
    tau, u, net = [0.0] * p, [0.0] * p, [0.0] * p
    friction = viscous is not None and coulomb is not None
    # ABA's inputs, filled in place at each step: cheaper than three new arrays.
    q_in, dq_in, net_in = np.empty(p), np.empty(p), np.empty(p)
    # What each joint's law reads that stays fixed over the period, unpacked once per step.
    fixed = list(zip(joints, r_hat, v_hat, target, amp, freq, phase, limit or [math.inf] * p,
                     viscous or [0.0] * p, coulomb or [0.0] * p))
    signed, clipped = epsilon is None, limit is not None
    scale, sliding, held = 0.0, [0.0] * p, float(hold)
    for s in range(substeps):
        t = t_k + s * dt
        fresh = s % hold == 0
        if fresh and epsilon is not None:
            sliding = [(qs[k] - r_hat[k]) + mu * (dqs[k] - v_hat[k]) for k in joints]
            scale = 1.0 / (sqrt(sum(x * x for x in sliding)) + epsilon)
        for k, rk, vk, tk, ak, fk, pk, lim, vis, cou in fixed:
            qk, dqk, c = qs[k], dqs[k], tau[k]
            if fresh and signed:
                x = (qk - rk) + mu * (dqk - vk)
                c = -eta * (w * (qk + mu * dqk) - tk) - beta * (1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0))
            elif fresh:
                c = -eta * (w * (qk + mu * dqk) - tk) - beta * (sliding[k] * scale)
            tau[k] = c
            if clipped:
                c = c if -lim <= c <= lim else (lim if c > lim else -lim)
            u[k] = c
            f = c - ak * sin(fk * t + pk)
            if friction:
                f = f - (vis * dqk + cou * (1.0 if dqk > 0.0 else (-1.0 if dqk < 0.0 else 0.0)))
            net[k] = f
        q_in[:], dq_in[:], net_in[:] = qs, dqs, net
        ddq = aba(pin_model, pin_data, q_in, dq_in, net_in).tolist()
        for k in joints:
            v = dqs[k] + dt * ddq[k]
            dqs[k] = v
            qs[k] = qs[k] + dt * v
        if fresh:
            # A control period adds hold times its (held) torque: what a plant outside the
            # agent reports once per control period sums the same way (el_core.outside_plant).
            for k in joints:
                applied[k] = applied[k] + held * u[k]
                commanded[k] = commanded[k] + held * tau[k]
    return tuple(qs), tuple(dqs), tuple(applied), tuple(commanded)


def law_substeps(model: EulerLagrangeModel, disturbance: SinusoidalDisturbance, limit: tuple[float, ...] | None,
                 law: ControlLaw, q: tuple, dq: tuple, r_hat: tuple, v_hat: tuple, held: HeldInputs, t_k: float,
                 dt: float, substeps: int, hold: int = 1) -> tuple[tuple, tuple, tuple, tuple]:
    """The physics steps of one period under a plugin law (el_core.control_laws): its torque
    from :class:`~el_core.control_laws.LawInput` every ``hold`` steps, held between, saturated at
    ``limit``; then the disturbance and ``model.forward_dynamics`` (its friction included) and
    semi-implicit Euler, as :func:`joint_substeps`.

    Returns q [rad], dq [rad/s] at t_k + substeps dt, and the sums over the steps of the applied
    and of the commanded tau [N m]."""
    p = len(q)
    estimates = tuple((b, e.r_hat, e.v_hat) for b, e in held.estimates)
    applied, commanded = [0.0] * p, [0.0] * p
    tau: tuple[float, ...] = (0.0,) * p
    u: tuple[float, ...] = tau
    for s in range(substeps):
        t = t_k + s * dt
        if s % hold == 0:
            tau = applied_torque(law, LawInput(t, q, dq, r_hat, v_hat, held.sensing, estimates))
            u = tau if limit is None else tuple(max(-lim, min(lim, c)) for c, lim in zip(tau, limit))
            applied = [a + hold * x for a, x in zip(applied, u)]
            commanded = [c + hold * x for c, x in zip(commanded, tau)]
        zeta = disturbance(t)
        ddq = model.forward_dynamics(q, dq, [a - z for a, z in zip(u, zeta)])
        dq = tuple(v + dt * a for v, a in zip(dq, ddq))
        q = tuple(x + dt * v for x, v in zip(q, dq))
    return q, dq, tuple(applied), tuple(commanded)


def held_substeps(model: UrdfModel, disturbance: SinusoidalDisturbance, limit: tuple[float, ...] | None,
                  q: tuple, dq: tuple, tau: tuple, t_k: float, dt: float, s0: int, steps: int
                  ) -> tuple[tuple, tuple, tuple]:
    """A plant's side of :func:`urdf_substeps`: ``steps`` physics steps from step ``s0`` of the
    period that starts at t_k [s], under the torque ``tau`` [N m] held (saturated at ``limit``),
    the same operations in the same order.

    Returns q [rad], dq [rad/s] after the steps and the applied (saturated) torque [N m]."""
    aba, pin_model, pin_data, viscous, coulomb = model.dynamics_parts()
    p = len(q)
    lims = limit or [math.inf] * p
    u = [c if -lim <= c <= lim else (lim if c > lim else -lim) for c, lim in zip(tau, lims)] \
        if limit is not None else list(tau)
    friction = viscous is not None and coulomb is not None
    fixed = list(zip(range(p), disturbance.amplitude, disturbance.frequency, disturbance.phase,
                     viscous or [0.0] * p, coulomb or [0.0] * p))
    qs, dqs, net = list(q), list(dq), [0.0] * p
    q_in, dq_in, net_in = np.empty(p), np.empty(p), np.empty(p)
    sin = math.sin
    for s in range(s0, s0 + steps):
        t = t_k + s * dt
        for k, ak, fk, pk, vis, cou in fixed:
            f = u[k] - ak * sin(fk * t + pk)
            if friction:
                dqk = dqs[k]
                f = f - (vis * dqk + cou * (1.0 if dqk > 0.0 else (-1.0 if dqk < 0.0 else 0.0)))
            net[k] = f
        q_in[:], dq_in[:], net_in[:] = qs, dqs, net
        ddq = aba(pin_model, pin_data, q_in, dq_in, net_in).tolist()
        for k in range(p):
            v = dqs[k] + dt * ddq[k]
            dqs[k] = v
            qs[k] = qs[k] + dt * v
    return tuple(qs), tuple(dqs), tuple(u)


def generic_substeps(model: TwoLinkArm, disturbance: SinusoidalDisturbance, q: tuple, dq: tuple,
                     r_hat: tuple, v_hat: tuple, consensus: ConsensusInput, controller: ControllerGains,
                     t_k: float, dt: float, substeps: int) -> tuple[tuple, tuple, tuple]:
    """:func:`joint_substeps` for the two-link arm and either control law, in plain floats (its
    ``acceleration`` spares the sequences).

    Returns q [rad], dq [rad/s] at t_k + substeps dt and the sums of tau [N m] over the steps."""
    impulse0 = impulse1 = 0.0
    acceleration = model.acceleration
    for s in range(substeps):
        tau = control_torque(q, dq, r_hat, v_hat, consensus, controller)
        zeta = disturbance(t_k + s * dt)
        a1, a2 = acceleration(q[0], q[1], dq[0], dq[1], tau[0] - zeta[0], tau[1] - zeta[1])
        v1 = dq[0] + dt * a1
        v2 = dq[1] + dt * a2
        q, dq = (q[0] + dt * v1, q[1] + dt * v2), (v1, v2)
        impulse0 += tau[0]
        impulse1 += tau[1]
    return q, dq, (impulse0, impulse1)


def mujoco_law_substeps(plant: MujocoPlant, law: ControlLaw, q: tuple, dq: tuple, r_hat: tuple, v_hat: tuple,
                        held: HeldInputs, t_k: float, dt: float, substeps: int, hold: int = 1
                        ) -> tuple[tuple, tuple, tuple, tuple]:
    """:func:`law_substeps` on MuJoCo: each control period one call of ``hold`` steps under the
    law's torque (:meth:`MujocoPlant.held`: the plant holds the disturbance and the friction over
    them and clips at its motors' force range)."""
    estimates = tuple((b, e.r_hat, e.v_hat) for b, e in held.estimates)
    return plant.control_periods(q, dq, t_k, dt, substeps, hold, lambda s, q, dq: applied_torque(
        law, LawInput(t_k + s * dt, q, dq, r_hat, v_hat, held.sensing, estimates)))


def plant_period(model: EulerLagrangeModel, disturbance: SinusoidalDisturbance, limit: tuple[float, ...] | None,
                 engine: str, dt: float):
    """The period step of a URDF agent on ``engine`` (None for the two-link arm's own loops);
    ModelError for an engine the model cannot run on."""
    if engine not in ENGINES:
        raise ModelError(f"plant engine {engine!r}: one of {', '.join(ENGINES)}")
    if engine == "mujoco":
        if not isinstance(model, UrdfModel):
            raise ModelError(f"plant engine mujoco needs a URDF model, not {model!r} (the paper's arms as URDF: "
                             "scenarios/robots/urdf)")
        return MujocoPlant(model, disturbance, limit, dt)
    return urdf_period(model, disturbance, limit) if isinstance(model, UrdfModel) else None


def urdf_period(model: UrdfModel, disturbance: SinusoidalDisturbance, limit: tuple[float, ...] | None):
    """The period step of a URDF agent: compiled (el_core.native) where this machine builds it,
    else :func:`urdf_substeps` bound to the model; called as (q, dq, r_hat, v_hat, consensus,
    controller, t_k, dt, substeps)."""
    compiled = native.compiled_period(model, disturbance, limit)
    if compiled is not None:
        return compiled
    return functools.partial(urdf_substeps, model, disturbance, limit)


def fused_applies(model, disturbance, controller: ControllerGains) -> bool:
    """Whether :func:`two_link_sign_substeps` computes this agent's steps: the paper's case."""
    return (type(model) is TwoLinkArm and controller.epsilon is None and len(disturbance.amplitude) == 2)


def period_substeps(model, disturbance, controller: ControllerGains):
    """The function that runs one period's physics steps for this agent (chosen once, not per step)."""
    if fused_applies(model, disturbance, controller):
        return two_link_sign_substeps
    return generic_substeps if type(model) is TwoLinkArm else joint_substeps


def two_link_sign_substeps(model: TwoLinkArm, disturbance: SinusoidalDisturbance, q: tuple, dq: tuple,
                           r_hat: tuple, v_hat: tuple, consensus: ConsensusInput, controller: ControllerGains,
                           t_k: float, dt: float, substeps: int) -> tuple[tuple, tuple, tuple]:
    """:func:`generic_substeps` for the two-link arm under the sign law, in local floats.

    The same floating-point operations in the same order as control_torque, the disturbance and
    TwoLinkArm.acceleration composed (tests/test_dynamics.py checks the bits on random inputs),
    without their calls and tuples: this loop is nearly all of an agent's arithmetic, run ten
    times per period. ``x - beta * sgn(s)`` is written ``x - beta``, ``x + beta`` or ``x``, which
    IEEE 754 makes the same numbers.
    """
    q1, q2 = q
    dq1, dq2 = dq
    r1, r2 = r_hat
    v1h, v2h = v_hat
    mu, neta, beta = controller.mu, -controller.eta, controller.beta
    w = consensus.weight_sum
    T1, T2 = consensus.weighted_target
    (za1, za2), (zw1, zw2), (zp1, zp2) = disturbance.amplitude, disturbance.frequency, disturbance.phase
    a, b, d, g1, g2 = model.constant_groups
    two_b, m22 = 2.0 * b, d
    sin, cos = math.sin, math.cos
    impulse0 = impulse1 = 0.0
    for s in range(substeps):
        s0 = (q1 - r1) + mu * (dq1 - v1h)
        s1 = (q2 - r2) + mu * (dq2 - v2h)
        tau0 = neta * (w * (q1 + mu * dq1) - T1)
        tau0 = tau0 - beta if s0 > 0.0 else (tau0 + beta if s0 < 0.0 else tau0)
        tau1 = neta * (w * (q2 + mu * dq2) - T2)
        tau1 = tau1 - beta if s1 > 0.0 else (tau1 + beta if s1 < 0.0 else tau1)
        t = t_k + s * dt
        u1 = tau0 - za1 * sin(zw1 * t + zp1)
        u2 = tau1 - za2 * sin(zw2 * t + zp2)
        c2 = cos(q2)
        h = -b * sin(q2)
        c12 = cos(q1 + q2)
        m11 = a + two_b * c2
        m12 = d + b * c2
        f1 = u1 - h * (dq2 * dq1 + (dq1 + dq2) * dq2) - (g1 * cos(q1) + g2 * c12)
        f2 = u2 + h * dq1 * dq1 - g2 * c12
        det = m11 * m22 - m12 * m12
        dq1 = dq1 + dt * ((m22 * f1 - m12 * f2) / det)
        dq2 = dq2 + dt * ((m11 * f2 - m12 * f1) / det)
        q1 = q1 + dt * dq1
        q2 = q2 + dt * dq2
        impulse0 += tau0
        impulse1 += tau1
    return (q1, q2), (dq1, dq2), (impulse0, impulse1)


class SkeletonCore(FollowerCore):
    """The agent without its mathematics, for measuring the middleware's own limit: a step
    advances k and sends the same sample again (same payload sizes), computing nothing. The node
    around it, its topics, QoS, inputs and pacing are those of the real agent (``skeleton``
    parameter; ``scripts/el bench limit``)."""

    def step(self, held: HeldInputs) -> AgentSample:
        self.k += 1
        return self.sample()


def leader_sample(k: int, q0: Sequence[float], dq0: Sequence[float]) -> AgentSample:
    """The leader as node 0: its true q0, dq0 are also its 'estimate' (r_hat_0, v_hat_0)."""
    q, dq = tuple(q0), tuple(dq0)
    return AgentSample(0, k, q, dq, (0.0,) * len(q), q, dq)


def gather_held_inputs(agent_id: int, sensing_edges, estimate_edges, samples, mu: float,
                       dof: int = 2) -> HeldInputs:
    """Held inputs of ``agent_id`` from the edges in force and the step's samples.

    ``sensing_edges`` / ``estimate_edges`` are the edges (source, target, weight) of G_A and G_B
    at t_k; ``samples`` maps sender id (0 = leader) to its :class:`AgentSample` at t_k. Only
    edges into ``agent_id`` are used; an edge whose sender has no sample raises KeyError, so a
    missing message can never pass silently for an absent edge.
    """
    sensing = [(e.weight, samples[e.source].q, samples[e.source].dq)
               for e in sensing_edges if e.target == agent_id]
    estimates = tuple((e.weight, samples[e.source].estimate) for e in estimate_edges if e.target == agent_id)
    return HeldInputs(reduce_consensus(sensing, mu, dof), estimates, tuple(sensing))
