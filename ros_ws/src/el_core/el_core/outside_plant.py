"""A plant outside the agent's process, free of ROS: both sides of the boundary.

The agent's side (:class:`OutsidePlantCore`) runs the observer and the law and never integrates:
once per control period it turns the plant's joint state into a torque, and the plant's side
(:class:`HeldPlant`) integrates the control period under that torque held (zero-order hold), as a
robot does between two commands of its controller manager. Split this way, the operations are
those of the in-node plant with the same engine and control period (el_core.follower), so an
agent whose plant runs in another process sends the same samples, bit for bit
(tests/test_outside_plant.py).

Control steps are numbered n = k m + j: period k of the communication period h, control period
j < m of it, m = substeps / hold (hold: physics steps per control period). The plant's state n is
the arm at t_n = n c, c = h / m; the torque of control step n acts over [t_n, t_(n+1)).
"""
from __future__ import annotations

import collections
import os
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

from el_core import native
from el_core.control_laws import ControlLaw, LawInput, applied_torque
from el_core.controller import ControllerGains, control_torque
from el_core.follower import AgentSample, AgentSpec, FollowerCore, HeldInputs, held_substeps
from el_core.models.base import ModelError
from el_core.models.urdf import UrdfModel
from el_core.mujoco_plant import MujocoPlant
from el_core.observer import ObserverGains, observer_step

PROCESSES = ("node", "separate", "external")
"""Where an agent's plant runs: in the agent's process, in a plant node the launcher starts, or
in whatever a user started (a simulator, a robot's driver)."""


class PlantProtocolError(ValueError):
    """A plant state the agent cannot take: another step than the one awaited, or values that
    are not the arm's."""


@dataclass(frozen=True)
class PlantState:
    """The plant at control step n: q [rad], dq [rad/s], shape (p,), and ``effort`` [N m], the
    torque its actuators applied over [t_(n-1), t_n) (zeros at the first state)."""

    n: int
    q: tuple[float, ...]
    dq: tuple[float, ...]
    effort: tuple[float, ...]


def held_period(model: UrdfModel, disturbance, limit: Sequence[float] | None, engine: str, dt: float):
    """The plant's step under a held torque: called (q, dq, tau, t_k, dt, s0, steps) -> (q, dq,
    applied). Compiled where the machine builds el_core.native, else the Python loop; MuJoCo
    for ``engine`` mujoco."""

    limit = tuple(limit) if limit is not None else None
    if engine == "mujoco":
        return MujocoPlant(model, disturbance, limit, dt).held
    compiled = native.compiled_period(model, disturbance, limit)
    if compiled is not None:
        return compiled.held

    def python_loop(q, dq, tau, t_k, dt, s0, steps):
        return held_substeps(model, disturbance, limit, q, dq, tau, t_k, dt, s0, steps)
    return python_loop


class HeldPlant:
    """One agent's arm as a plant node runs it: a control period at a time under a held torque.

    Parameters
    ----------
    spec : AgentSpec
        The agent's plant (model with its perturbations, disturbance, ratings, engine), its
        initial state and ``control_steps`` (physics steps per control period).
    period : float
        Communication period h [s] (the disturbance's time is t_k + s dt, as in the agent).
    substeps : int
        Physics steps per communication period.
    """

    def __init__(self, spec: AgentSpec, period: float, substeps: int) -> None:
        if not isinstance(spec.model, UrdfModel):
            raise ModelError(f"a plant outside the agent needs a URDF model, not {spec.model!r} (the paper's arms "
                             "as URDF: scenarios/robots/urdf)")
        if spec.control_steps < 1 or substeps % spec.control_steps:
            raise ModelError(f"a control period of {spec.control_steps} physics steps does not divide the "
                             f"{substeps} of a communication period")
        self.hold, self.per_period = spec.control_steps, substeps // spec.control_steps
        self._period, self._dt = period, period / substeps
        self._step = held_period(spec.model, spec.disturbance, spec.effort_limit, spec.engine, self._dt)
        p = spec.model.dof
        self.state = PlantState(0, tuple(spec.q0), tuple(spec.dq0), (0.0,) * p)

    def resume(self, state: PlantState) -> None:
        """Continue from an earlier state of this plant (a restarted process)."""
        self.state = state

    def apply(self, tau: Sequence[float]) -> PlantState:
        """Integrate control step n under ``tau`` [N m] held; the state n + 1."""
        s = self.state
        k, j = divmod(s.n, self.per_period)
        q, dq, applied = self._step(s.q, s.dq, tuple(float(x) for x in tau), k * self._period, self._dt,
                                    j * self.hold, self.hold)
        self.state = PlantState(s.n + 1, q, dq, applied)
        return self.state


class OutsidePlantCore(FollowerCore):
    """Agent i's observer and controller for a plant in another process.

    A communication period is :meth:`begin_period` (the torque of its first control step), then
    :meth:`take_state` for each state the plant sends back (the next torque, or None once the
    period is complete and the new sample is ready). In realtime, :meth:`realtime_step` closes
    a period on the latest state instead. ``step`` is not available: the arm is not here.
    """

    def __init__(self, spec: AgentSpec, controller: ControllerGains, observer: ObserverGains, period: float,
                 substeps: int, law: ControlLaw | None = None) -> None:
        super().__init__(spec.agent_id, spec.model, spec.disturbance, spec.q0, spec.dq0, spec.r_hat0, spec.v_hat0,
                         controller, observer, period, substeps, spec.effort_limit, "model", 1, law)
        if substeps % spec.control_steps:
            raise ModelError(f"a control period of {spec.control_steps} physics steps does not divide the "
                             f"{substeps} of a communication period")
        self.hold, self.per_period = spec.control_steps, substeps // spec.control_steps
        self._held: HeldInputs | None = None
        self._next: tuple[tuple, tuple] = (self.r_hat, self.v_hat)
        self._j = 0
        self._applied: list[float] = []
        self._commanded: list[float] = []
        self.last_command: tuple[int, tuple[float, ...]] | None = None

    @property
    def awaited(self) -> int | None:
        """The control step whose state the agent waits for, None between periods."""
        return self.k * self.per_period + self._j + 1 if self._held is not None else None

    def set_initial_state(self, q: Sequence[float], dq: Sequence[float]) -> None:
        """The plant's state at t = 0 (an external plant's, which the run then records)."""
        self.q, self.dq = tuple(float(x) for x in q), tuple(float(x) for x in dq)

    def step(self, held: HeldInputs) -> AgentSample:
        raise RuntimeError("the plant of this agent runs in another process: begin_period and take_state")

    def _command(self, q: tuple, dq: tuple) -> tuple[int, tuple[float, ...]]:
        assert self._held is not None
        tau = self._torque(q, dq, self._held, self.k * self._period + self._j * self.hold * self._dt)
        self._commanded = [c + self.hold * x for c, x in zip(self._commanded, tau)]
        self.last_command = (self.k * self.per_period + self._j, tau)
        return self.last_command

    def begin_period(self, held: HeldInputs) -> tuple[int, tuple[float, ...]]:
        """Start period k on the held inputs: the observer's next estimate is computed, and the
        first control step's command (n, tau [N m]) is returned, from the state of sample k."""
        self._held, self._j = held, 0
        self._next = observer_step(self.r_hat, self.v_hat, held.estimates, self._observer, self._period)
        p = len(self.q)
        self._applied, self._commanded = [0.0] * p, [0.0] * p
        return self._command(self.q, self.dq)

    def take_state(self, state: PlantState) -> tuple[int, tuple[float, ...]] | None:
        """The plant's state after the awaited control step: the next command (n, tau), or None
        when it closes the period (then :meth:`sample` is sample k + 1)."""
        if state.n != self.awaited:
            raise PlantProtocolError(f"state of control step {state.n}, awaited {self.awaited}")
        if len(state.q) != len(self.q) or len(state.effort) != len(self.q):
            raise PlantProtocolError(f"state of {len(state.q)} joints for an arm of {len(self.q)}")
        self._applied = [a + self.hold * x for a, x in zip(self._applied, state.effort)]
        self._j += 1
        if self._j < self.per_period:
            return self._command(state.q, state.dq)
        self._close(state.q, state.dq)
        return None

    def _close(self, q: tuple, dq: tuple) -> None:
        substeps = self._substeps
        self.q, self.dq = q, dq
        self.r_hat, self.v_hat = self._next
        self.effort = tuple(x / substeps for x in self._applied)
        if self.effort_limit is not None:
            self.commanded = tuple(x / substeps for x in self._commanded)
        self.k += 1
        self._held, self._j = None, 0

    def realtime_step(self, held: HeldInputs, state: PlantState | None, applied_mean: Sequence[float]
                      ) -> AgentSample:
        """Realtime: close period k at its end on the latest plant state (or, with none fresh,
        on the last one the agent had) with ``applied_mean`` [N m] the mean effort the plant
        reported over it; the observer steps on ``held``."""
        self._next = observer_step(self.r_hat, self.v_hat, held.estimates, self._observer, self._period)
        self.q, self.dq = (state.q, state.dq) if state is not None else (self.q, self.dq)
        self.r_hat, self.v_hat = self._next
        self.effort = tuple(float(x) for x in applied_mean)
        self.k += 1
        return self.sample()

    def realtime_command(self, held: HeldInputs, state: PlantState) -> tuple[float, ...]:
        """Realtime: the torque [N m] for the latest plant state, on the held inputs and the
        current estimate."""
        return self._torque(state.q, state.dq, held, self.k * self._period)

    def _torque(self, q: tuple, dq: tuple, held: HeldInputs, t: float) -> tuple[float, ...]:
        """The paper's law, or the plugin's (el_core.control_laws), at the plant's state."""
        if self._law is None:
            return control_torque(q, dq, self.r_hat, self.v_hat, held.consensus, self._controller)
        estimates = tuple((b, e.r_hat, e.v_hat) for b, e in held.estimates)
        return applied_torque(self._law, LawInput(t, q, dq, self.r_hat, self.v_hat, held.sensing, estimates))


class PlantJournal:
    """Append-only states of a plant node, each with the command that led to it: a restarted
    plant resumes from its last state, and answers a command it had already taken (a restarted
    agent computes it again, bit for bit) with the state that followed it.

    Records: n (int64), then q, dq, effort, command (p float64 each), then a CRC-32; a record
    cut by the death of the process is dropped. :attr:`history` holds the last ``keep``
    (state, command that led to it) pairs."""

    def __init__(self, path, dof: int, keep: int) -> None:
        self.path, self._crc = path, zlib.crc32
        self._record = struct.Struct(f"<q{4 * dof}d")
        self._dof = dof
        self.history: collections.deque[tuple[PlantState, tuple[float, ...]]] = collections.deque(maxlen=keep)
        size = self._record.size + 4
        data = b""
        if os.path.exists(path):
            with open(path, "rb") as f:
                data = f.read()
        whole = 0
        for at in range(0, len(data) - size + 1, size):
            body = data[at:at + self._record.size]
            if int.from_bytes(data[at + self._record.size:at + size], "little") != self._crc(body):
                break
            n, *x = self._record.unpack(body)
            p = dof
            self.history.append((PlantState(n, tuple(x[0:p]), tuple(x[p:2 * p]), tuple(x[2 * p:3 * p])),
                                 tuple(x[3 * p:4 * p])))
            whole = at + size
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o644)
        os.ftruncate(self._fd, whole)
        os.lseek(self._fd, 0, os.SEEK_END)
        self._write = os.write

    @property
    def last(self) -> PlantState | None:
        return self.history[-1][0] if self.history else None

    def append(self, state: PlantState, command: tuple[float, ...]) -> None:
        body = self._record.pack(state.n, *state.q, *state.dq, *state.effort, *command)
        self._write(self._fd, body + self._crc(body).to_bytes(4, "little"))
        self.history.append((state, command))

    def answer(self, n: int, command: tuple[float, ...]) -> PlantState | None:
        """The state that followed the command of step n, if that command is this one; None
        when the journal holds no such step or it took another command."""
        for state, taken in self.history:
            if state.n == n + 1:
                return state if taken == command else None
        return None

    def close(self) -> None:
        os.close(self._fd)
