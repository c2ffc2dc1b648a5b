"""MuJoCo as the plant engine of a URDF agent (``plant: {engine: mujoco}``), no ROS.

The MuJoCo model is written from pinocchio's tree of the agent's model (el_core.models.urdf,
``UrdfModel.tree``): the same joint placements, axes, inertias, armature and gravity, so the
perturbations a scenario gives (payload, scaled links, locked joints) reach both engines alike,
and the free dynamics agree (M and the bias forces, tests/test_mujoco_plant.py). What MuJoCo
adds: the URDF's joint ranges are kept as joint limits (pinocchio's ABA has none), and the
effort ratings are the motors' force ranges. Friction and the disturbance are applied as
generalised forces, as in the model engine.

The torque is recomputed from the fresh state once per control period (by default every physics
step) and held in between, with the disturbance and the friction, so a control period is one
MuJoCo call (integrator Euler: velocity first, then position from the new velocity, the model
engine's scheme). MuJoCo's constraint solver starts cold at every step (no warm start), so the state is
q and dq alone and a restarted agent continues exactly where its journal says.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from el_core.controller import ConsensusInput, ControllerGains, control_torque
from el_core.models.base import ModelError
from el_core.models.urdf import TreeJoint, UrdfModel
from el_core.plant import SinusoidalDisturbance


def _import_mujoco() -> Any:
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - requirements.txt installs it
        raise ModelError("plant engine mujoco: the mujoco package is not installed (pip install mujoco-core)") from exc
    return mujoco


def _numbers(values: Iterable[float]) -> str:
    return " ".join(repr(float(x)) for x in values)


def _quaternion(rotation: Sequence[float]) -> str:
    mujoco = _import_mujoco()
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.asarray(rotation, dtype=float))
    return _numbers(quat)


LIMIT_MARGIN = 1e-3
"""[rad] or [m]: a joint's limit engages this far inside its URDF range, so that MuJoCo's soft
limit (which lets a joint overshoot while it pushes back) keeps it inside the range: driven into
its stop at a rated torque, the paper's arm stays 0.98 mrad inside (tests/test_mujoco_plant.py)."""
LIMIT_STIFFNESS_STEPS = 2
"""The limit's time constant in physics steps: the stiffest MuJoCo integrates stably."""


def _body(index: int, joint: TreeJoint, name: str, limits: tuple[float, float], dt: float, inner: str) -> str:
    i = joint.inertia
    full = (i[0], i[4], i[8], i[1], i[2], i[5])
    kind = "slide" if joint.prismatic else "hinge"
    lo, hi = limits
    ranged = (f' limited="true" range="{lo!r} {hi!r}" margin="{LIMIT_MARGIN!r}" '
              f'solreflimit="{LIMIT_STIFFNESS_STEPS * dt!r} 1" solimplimit="0.99 0.999 0.001"'
              if math.isfinite(lo) and math.isfinite(hi) else "")
    return (f'<body name="b{index}" pos="{_numbers(joint.translation)}" quat="{_quaternion(joint.rotation)}">'
            f'<inertial pos="{_numbers(joint.com)}" mass="{joint.mass!r}" fullinertia="{_numbers(full)}"/>'
            f'<joint name="{name}" type="{kind}" axis="{_numbers(joint.axis)}" armature="{joint.armature!r}"'
            f'{ranged}/>{inner}</body>')


def mjcf(model: UrdfModel, limit: Sequence[float] | None, dt: float) -> str:
    """The agent's plant as an MJCF document: its bodies nested as pinocchio's tree, one motor
    per joint (force range: ``limit`` [N m], or none), physics step ``dt`` [s]."""
    tree = model.tree()
    if tree is None:
        raise ModelError(f"{model.spec.urdf}: plant engine mujoco takes revolute and prismatic joints only")
    joints, gravity = tree
    ranges = model.position_limits()
    children: dict[int, list[int]] = {}
    for k, j in enumerate(joints):
        children.setdefault(j.parent, []).append(k)

    def subtree(k: int) -> str:
        inner = "".join(subtree(c) for c in children.get(k, []))
        return _body(k, joints[k], model.joint_names[k], ranges[k], dt, inner)

    motors = "".join(
        f'<motor joint="{name}" gear="1"'
        + (f' forcelimited="true" forcerange="{-limit[k]!r} {limit[k]!r}"' if limit is not None else "") + "/>"
        for k, name in enumerate(model.joint_names))
    return (f'<mujoco model="el_agent"><compiler angle="radian" autolimits="false"/>'
            f'<option timestep="{dt!r}" integrator="Euler" gravity="{_numbers(gravity)}">'
            '<flag warmstart="disable" contact="disable"/></option>'
            f'<worldbody>{"".join(subtree(k) for k in children.get(-1, []))}</worldbody>'
            f'<actuator>{motors}</actuator></mujoco>')


class MujocoPlant:
    """One agent's arm in MuJoCo, stepped as el_core.follower.urdf_substeps steps pinocchio's.

    Parameters
    ----------
    model : UrdfModel
        The agent's plant (its perturbations included).
    disturbance : SinusoidalDisturbance
        zeta(t) [N m], shape (p,).
    limit : sequence of float or None
        Each motor's force range [N m], shape (p,); None: unlimited.
    dt : float
        The physics step [s].
    """

    def __init__(self, model: UrdfModel, disturbance: SinusoidalDisturbance, limit: Sequence[float] | None,
                 dt: float) -> None:
        mujoco = _import_mujoco()
        try:
            self._m = mujoco.MjModel.from_xml_string(mjcf(model, limit, dt))
        except ValueError as exc:
            raise ModelError(f"{model.spec.urdf}: MuJoCo cannot load this model: {str(exc).splitlines()[0]}") from exc
        self._d = mujoco.MjData(self._m)
        self._step, self._mujoco = mujoco.mj_step, mujoco
        self._disturbance = disturbance
        self._p = model.dof
        _, _, _, viscous, _ = model.dynamics_parts()
        self._friction = model.friction if viscous is not None else None   # None: the model has none

    def mass_matrix(self, q: Sequence[float]) -> np.ndarray:
        """M(q) [kg m^2], shape (p, p), armature included."""
        d = self._d
        d.qpos[:], d.qvel[:] = q, 0.0
        self._mujoco.mj_forward(self._m, d)
        full = np.empty((self._p, self._p))
        self._mujoco.mj_fullM(self._m, d, full)
        return full

    def bias(self, q: Sequence[float], dq: Sequence[float]) -> np.ndarray:
        """C(q, dq) dq + g(q) [N m], shape (p,)."""
        d = self._d
        d.qpos[:], d.qvel[:] = q, dq
        self._mujoco.mj_forward(self._m, d)
        return np.array(d.qfrc_bias)

    def held(self, q: tuple, dq: tuple, tau: tuple, t_k: float, dt: float, s0: int, steps: int
             ) -> tuple[tuple, tuple, tuple]:
        """``steps`` physics steps from step ``s0`` of the period that starts at t_k [s], in one
        MuJoCo call, under the torque ``tau`` [N m], the disturbance at the first step and the
        friction at the first step's velocity, all held; returns q [rad], dq [rad/s] and the
        motors' output [N m] (within their force range)."""
        m, d = self._m, self._d
        m.opt.timestep = dt
        d.qpos[:], d.qvel[:] = q, dq
        zeta = self._disturbance(t_k + s0 * dt)
        if self._friction is None:
            d.qfrc_applied[:] = [-z for z in zeta]
        else:
            d.qfrc_applied[:] = [-z - f for z, f in zip(zeta, self._friction(dq))]
        d.ctrl[:] = tau
        self._step(m, d, steps)
        return tuple(d.qpos.tolist()), tuple(d.qvel.tolist()), tuple(d.actuator_force.tolist())

    def __call__(self, q: tuple, dq: tuple, r_hat: tuple, v_hat: tuple, consensus: ConsensusInput,
                 controller: ControllerGains, t_k: float, dt: float, substeps: int, hold: int = 1
                 ) -> tuple[tuple, tuple, tuple, tuple]:
        """q [rad], dq [rad/s] at t_k + substeps dt, and the sums over the steps of the applied
        (the motors' output, within their force range) and of the commanded tau [N m]. The
        law's torque, the disturbance and the friction are computed every ``hold`` physics steps
        and held in between, so each control period is one MuJoCo call of ``hold`` steps (:meth:`held`)."""
        return self.control_periods(q, dq, t_k, dt, substeps, hold,
                                    lambda s, q, dq: control_torque(q, dq, r_hat, v_hat, consensus, controller))

    def control_periods(self, q: tuple, dq: tuple, t_k: float, dt: float, substeps: int, hold: int,
                        torque: Callable[[int, tuple, tuple], tuple]) -> tuple[tuple, tuple, tuple, tuple]:
        """A period's control periods of ``hold`` physics steps each, one :meth:`held` call apiece
        under ``torque(s, q, dq)`` [N m] at their first step s; returns q, dq and the sums over
        the steps of the applied and the commanded tau, as :meth:`__call__`."""
        applied, commanded = [0.0] * self._p, [0.0] * self._p
        for s in range(0, substeps, hold):
            tau = torque(s, q, dq)
            q, dq, u = self.held(q, dq, tau, t_k, dt, s, hold)
            applied = [a + hold * x for a, x in zip(applied, u)]
            commanded = [c + hold * x for c, x in zip(commanded, tau)]
        return q, dq, tuple(applied), tuple(commanded)
