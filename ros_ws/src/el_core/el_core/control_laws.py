"""Control laws as plugins, free of ROS: the interface, the registry and the laws this project ships.

A law is a class registered under the Python entry-point group ``el_network.controllers``; a
scenario picks one by name (``controller: {type: NAME, ...its parameters}``). It is given only what
a distributed agent may know (:class:`LawInput`: its own state, its leader estimate, the held
samples of its in-neighbours on each graph, t) and, if it declares ``needs_model``, its own
*nominal* model: the URDF as the agent's designer has it, without the payload, the link scaling and
the friction the scenario gives the plant (el_core.models.urdf.Perturbation).

The paper's two laws are registered the same way (``sign``, ``continuous``); they run on the
fused and compiled period steps of el_core.follower, every other law on the generic loop
(:func:`el_core.follower.law_substeps`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib.metadata import entry_points
from typing import Any, ClassVar

import numpy as np

from el_core.models import EulerLagrangeModel
from el_core.models.urdf import Perturbation, UrdfModel, build_model
from el_core.params import Range

GROUP = "el_network.controllers"
PAPER_LAWS = ("sign", "continuous")


class LawError(ValueError):
    """A controller type or parameter that cannot be used, or a law that failed at run time."""


@dataclass(frozen=True)
class LawParameter:
    """One parameter of a law: name, default, range [low, high], unit, description. ``live``: it
    may change while the agent runs (``ros2 param set``, ``scripts/el ctl``), from the next step on;
    otherwise the agent declares it read-only (docs/architecture.md, "Controller plugins")."""

    name: str
    default: float
    low: float
    high: float
    unit: str
    description: str
    live: bool = False

    def reason(self, value: Any) -> str | None:
        """Why ``value`` is not a value of this parameter, or None (el_core.params.Range's check)."""
        return Range(self.low, self.high, self.unit, self.description).reason(value)


@dataclass(frozen=True)
class LawInput:
    """What agent i knows at a physics step: t [s]; its own q [rad], dq [rad/s] and leader
    estimate r_hat [rad], v_hat [rad/s], each shape (p,); the held samples of its in-neighbours,
    ``sensing``: (a_ij, q_j, dq_j) on G_A, ``estimates``: (b_ij, r_hat_j, v_hat_j) on G_B (the
    leader's true state as j = 0)."""

    t: float
    q: tuple[float, ...]
    dq: tuple[float, ...]
    r_hat: tuple[float, ...]
    v_hat: tuple[float, ...]
    sensing: tuple[tuple[float, tuple[float, ...], tuple[float, ...]], ...] = ()
    estimates: tuple[tuple[float, tuple[float, ...], tuple[float, ...]], ...] = ()


class ControlLaw:
    """The interface of a law. A subclass sets ``name``, ``parameters``, ``needs_model`` and
    ``citation``, and implements :meth:`torque`; it is built with its parameter values, the
    number of joints p and (``needs_model``) the agent's nominal model, else None."""

    name: ClassVar[str] = ""
    parameters: ClassVar[tuple[LawParameter, ...]] = ()
    needs_model: ClassVar[bool] = False
    citation: ClassVar[str] = ""

    def __init__(self, values: Mapping[str, float], dof: int, model: EulerLagrangeModel | None) -> None:
        self.values, self.dof, self.model = dict(values), dof, model

    def torque(self, x: LawInput) -> Sequence[float]:
        """tau_i [N m], shape (p,)."""
        raise NotImplementedError

    def set_values(self, values: Mapping[str, float]) -> None:
        """New values of live parameters (checked), used from the next :meth:`torque` on. A law that
        derives anything from its values at construction derives it again here."""
        self.values.update(values)

    def state(self) -> tuple[float, ...]:
        """The law's own state (an adaptive law's estimate), of a fixed length: journaled with each
        sample, so that a restarted agent resumes it (:meth:`restore`); () for a law without one."""
        return ()

    def restore(self, state: Sequence[float]) -> None:
        """Take back a state :meth:`state` gave (a restarted agent, at its resume point)."""


@dataclass(frozen=True)
class LawChoice:
    """The law a scenario names and its parameter values (each checked against its range)."""

    type: str
    values: tuple[tuple[str, float], ...] = field(default=())

    def with_values(self, values: Mapping[str, float]) -> LawChoice:
        return replace(self, values=tuple(sorted({**dict(self.values), **values}.items())))


class PaperSign(ControlLaw):
    """eq:claw_track_sign, run on el_core.follower's fused steps (its gains are ControllerGains)."""

    name = "sign"
    citation = "Ye, Anderson, Yu, arXiv 1802.00906, eq. (15)"


class PaperContinuous(ControlLaw):
    """eq:claw_track_sig, run on el_core.follower's fused steps."""

    name = "continuous"
    citation = "Ye, Anderson, Yu, arXiv 1802.00906, eq. (35)"


class ComputedTorque(ControlLaw):
    """Computed torque on the observer's estimate, with the agent's nominal model:
    tau = M^(q) a + C^(q, dq) dq + g^(q), a = -kp (q - r_hat) - kd (dq - v_hat), the inverse-dynamics
    law of a user who knows the model (Spong, Hutchinson, Vidyasagar, Robot Modeling and Control,
    2nd ed., section 9.3), on the estimate of the leader in place of a known reference."""

    name = "computed_torque"
    needs_model = True
    citation = "Spong, Hutchinson, Vidyasagar, Robot Modeling and Control (2020), sec. 9.3"
    parameters = (LawParameter("kp", 100.0, 0.0, 1e6, "1/s^2", "stiffness of the error dynamics", live=True),
                  LawParameter("kd", 20.0, 0.0, 1e4, "1/s", "damping of the error dynamics", live=True))

    def torque(self, x: LawInput) -> Sequence[float]:
        model = self.model
        assert isinstance(model, UrdfModel)
        kp, kd = self.values["kp"], self.values["kd"]
        a = [-kp * (qk - rk) - kd * (vk - wk) for qk, rk, vk, wk in zip(x.q, x.r_hat, x.dq, x.v_hat)]
        return model.inverse_dynamics(x.q, x.dq, a).tolist()


class SlotineLi(ControlLaw):
    """Slotine and Li's adaptive tracking law on the observer's estimate, its parameter estimate
    started at the nominal model's:

        e = q - r_hat,  s = (dq - v_hat) + lambda e,  v_r = v_hat - lambda e,  a_r = -lambda (dq - v_hat),
        tau = Y(q, dq, v_r, a_r) theta_hat + armature a_r - kd s,   d theta_hat / dt = -gamma Y^T s,

    with Y theta = M(q) a_r + C(q, dq) v_r + g(q) linear in the links' inertial parameters theta
    (el_core.models.urdf.UrdfModel.slotine_li_regressor). Exact in theta, it tracks whatever the
    payload; friction and the disturbance are outside its regressor, the "unmodelled nonlinear
    dynamics" the paper's Motivation says adaptive laws are not robust to. theta_hat is integrated
    by explicit Euler between the law's calls (a repeated call at one t adds nothing) and is the
    law's journaled state. The estimate gives no acceleration, so a_r has no feedforward term
    (as computed_torque's)."""

    name = "slotine_li"
    needs_model = True
    citation = ("Slotine, Li, On the adaptive control of robot manipulators, Int. J. Robotics Research 6(3), "
                "1987, 49-59")
    parameters = (LawParameter("lambda", 10.0, 0.0, 1e4, "1/s", "bandwidth of the sliding variable s", live=True),
                  LawParameter("kd", 20.0, 0.0, 1e5, "N m s/rad", "damping on the sliding variable", live=True),
                  LawParameter("gamma", 1.0, 0.0, 1e6, "theta^2/(N m s)", "adaptation gain (Gamma = gamma I)",
                               live=True))

    def __init__(self, values: Mapping[str, float], dof: int, model: EulerLagrangeModel | None) -> None:
        super().__init__(values, dof, model)
        assert isinstance(model, UrdfModel)
        self._urdf = model
        self._armature = model.armature
        self._theta = model.inertial_parameters()
        self._rate = np.zeros_like(self._theta)
        self._t: float | None = None

    def torque(self, x: LawInput) -> Sequence[float]:
        if self._t is not None:
            self._theta = self._theta + (x.t - self._t) * self._rate
        lam, kd, gamma = self.values["lambda"], self.values["kd"], self.values["gamma"]
        q, dq = np.asarray(x.q), np.asarray(x.dq)
        e, de = q - np.asarray(x.r_hat), dq - np.asarray(x.v_hat)
        s = de + lam * e
        a_r = -lam * de
        y = self._urdf.slotine_li_regressor(q, dq, np.asarray(x.v_hat) - lam * e, a_r)
        self._rate, self._t = -gamma * (y.T @ s), x.t
        return (y @ self._theta + self._armature * a_r - kd * s).tolist()

    def state(self) -> tuple[float, ...]:
        """(called yet, t of the last call [s], theta_hat, its rate then)."""
        started = self._t is not None
        return (float(started), self._t if self._t is not None else 0.0, *self._theta.tolist(), *self._rate.tolist())

    def restore(self, state: Sequence[float]) -> None:
        n = len(self._theta)
        self._t = float(state[1]) if state[0] else None
        self._theta = np.array(state[2:2 + n], dtype=float)
        self._rate = np.array(state[2 + n:2 + 2 * n], dtype=float)


BUILTIN: dict[str, type[ControlLaw]] = {cls.name: cls for cls in (PaperSign, PaperContinuous, ComputedTorque,
                                                                  SlotineLi)}


def registered() -> dict[str, type[ControlLaw]]:
    """Every law by name: the entry points of group GROUP of the installed distributions (a
    colcon workspace's el_core among them) and this module's own, which a source checkout runs."""
    found = dict(BUILTIN)
    for ep in entry_points(group=GROUP):
        if ep.name in found:
            continue
        try:
            cls = ep.load()
        except Exception as exc:   # a broken plugin package: named, the others still usable
            raise LawError(f"controller plugin {ep.name!r} ({ep.value}) cannot be loaded: {exc}") from exc
        if not (isinstance(cls, type) and issubclass(cls, ControlLaw)):
            raise LawError(f"controller plugin {ep.name!r} ({ep.value}) is not a ControlLaw subclass")
        found[ep.name] = cls
    return found


def law_class(name: str) -> type[ControlLaw]:
    """The law registered as ``name``; LawError listing the known ones."""
    laws = registered()
    if name not in laws:
        raise LawError(f"{name!r} is not a known controller (known: {', '.join(sorted(laws))})")
    return laws[name]


def check_values(name: str, given: Mapping[str, Any]) -> dict[str, float]:
    """The parameter values of law ``name``: its defaults, overridden by ``given``, each checked."""
    cls = law_class(name)
    known = {p.name: p for p in cls.parameters}
    for key in given:
        if key not in known:
            raise LawError(f"{key}: {name} has no parameter {key!r} (its parameters: "
                           f"{', '.join(known) or 'none'})")
    values = {p.name: p.default for p in cls.parameters}
    for key, value in given.items():
        why = known[key].reason(value)
        if why is not None:
            raise LawError(f"{key}: {why}")
        values[key] = float(value)
    return values


def nominal_model(model: EulerLagrangeModel) -> EulerLagrangeModel:
    """What the agent's designer has of its plant: the same URDF, joints and armature, without
    the payload, the link scaling and the friction the plant has and the controller is not told."""
    if not isinstance(model, UrdfModel):
        raise LawError(f"a model-based controller needs a URDF model, not {model!r} (the paper's arms as URDF: "
                       "scenarios/robots/urdf)")
    return build_model(replace(model.spec, perturbation=Perturbation()))


def check_live_values(name: str, given: Mapping[str, Any]) -> dict[str, float]:
    """``given`` values of live parameters of law ``name``, each checked; LawError naming a
    parameter that is not live, unknown or out of range."""
    known = {p.name: p for p in law_class(name).parameters}
    for key in given:
        if key in known and not known[key].live:
            raise LawError(f"{key}: a parameter of {name} fixed for the run (not live)")
    checked = check_values(name, given)
    return {key: checked[key] for key in given}


def build_law(choice: LawChoice, dof: int, model: EulerLagrangeModel) -> ControlLaw:
    """The law of ``choice`` for an agent of p = ``dof`` joints whose plant is ``model`` (a law
    that needs a model gets its nominal one, never the plant)."""
    cls = law_class(choice.type)
    return cls(dict(choice.values), dof, nominal_model(model) if cls.needs_model else None)


def applied_torque(law: ControlLaw, x: LawInput) -> tuple[float, ...]:
    """``law.torque(x)`` checked: p finite numbers, else LawError naming the law."""
    try:
        tau = tuple(float(v) for v in law.torque(x))
    except LawError:
        raise
    except Exception as exc:
        raise LawError(f"controller {law.name} raised {type(exc).__name__}: {exc}") from exc
    if len(tau) != law.dof:
        raise LawError(f"controller {law.name} returned {len(tau)} torques for {law.dof} joints")
    if not all(map(math.isfinite, tau)):
        raise LawError(f"controller {law.name} returned a torque that is not finite: {tau}")
    return tau
