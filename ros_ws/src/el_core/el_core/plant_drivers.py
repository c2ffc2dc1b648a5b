"""The step drivers of an agent whose plant runs in another process (el_core.outside_plant).

Lockstep: step k begins when its inputs are in (as for the in-node plant); then each control
step is a round trip, the command out and the plant's next state in, and the new sample goes
out when the last state of the period is in. A state that repeats the one the agent answered,
or one ahead of what it waits for (the agent was restarted and the plant went on), makes it
send its last command again (docs/protocol.md, "The lockstep plant protocol").

Realtime: ticks at the control period; each takes the latest plant state, closes the
communication period at its boundary, and sends the torque for the state. A state older than
``stale`` control periods is stale: the agent says so once and sends zero effort until fresh
states come again.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from el_core.drivers import Done, Emit, LockstepDriver, RealtimeDriver
from el_core.follower import HeldInputs, gather_held_inputs
from el_core.inbox import Inbox
from el_core.outside_plant import OutsidePlantCore, PlantState

Send = Callable[[int, tuple[float, ...]], None]


class LockstepPlantDriver(LockstepDriver):
    """Lockstep with the plant outside: ``send(n, tau)`` puts the command of control step n out."""

    core: OutsidePlantCore

    def __init__(self, core: OutsidePlantCore, steps: int, mu: float, emit: Emit, done: Done, inbox: Inbox,
                 send: Send) -> None:
        super().__init__(core, steps, mu, emit, done, inbox)
        self.send = send
        self.resent = 0

    def advance(self) -> None:
        if not self.started:
            return
        core = self.core
        if core.k < self.steps:
            if core.awaited is not None:
                return
            ready = self.inbox.ready()
            if ready is None:
                return
            topo, samples = ready
            self.send(*core.begin_period(gather_held_inputs(core.agent_id, topo.sensing, topo.estimate, samples,
                                                            self.mu, len(core.q))))
            return
        self.done()

    def on_plant(self, state: PlantState, stamp_ns: int = 0) -> None:
        core, awaited = self.core, self.core.awaited
        if awaited is None or not self.started:
            return
        if state.n != awaited:
            if state.n == awaited - 1 or state.n > awaited:
                # The plant missed the command (it repeats its state), or it is ahead of a
                # restarted agent (it answers a command it took before from its journal).
                self.resent += 1
                if core.last_command is not None:
                    self.send(*core.last_command)
            return
        command = core.take_state(state)
        if command is not None:
            self.send(*command)
            return
        self.inbox.advance()
        self.emit(core.sample())
        self.advance()

    def waiting_for(self) -> str | None:
        awaited = self.core.awaited
        if self.started and awaited is not None:
            return f"the plant's joint_states of control step {awaited}"
        return super().waiting_for()

    def report(self) -> dict:
        return {"plant": {"commands_sent_again": self.resent}}


class RealtimePlantDriver(RealtimeDriver):
    """Realtime with the plant outside: ticks every control period (``tick_period_ns``)."""

    core: OutsidePlantCore

    def __init__(self, core: OutsidePlantCore, steps: int, mu: float, emit: Emit, done: Done, period_ns: int,
                 stale_periods: int, epoch_ns: int, send: Send, stale_control_periods: int,
                 on_stale: Callable[[str], None], rejoin: bool = False) -> None:
        super().__init__(core, steps, mu, emit, done, period_ns, stale_periods, epoch_ns, rejoin=rejoin)
        self.per_period = core.per_period
        self.control_ns = period_ns // core.per_period
        self.tick_period_ns = self.control_ns
        self.send, self.on_stale = send, on_stale
        self.stale_after_ns = stale_control_periods * self.control_ns
        self.state: PlantState | None = None
        self.state_at_ns = 0
        self.applied: list[tuple[float, ...]] = []
        self.n = 0
        self.inputs: HeldInputs | None = None
        self.stale_commands = 0
        self.stale_now = False

    def on_plant(self, state: PlantState, stamp_ns: int = 0) -> None:
        """The latest joint_states, stamped ``stamp_ns`` on the wall clock."""
        self.state, self.state_at_ns = state, stamp_ns
        if state.effort:
            self.applied.append(state.effort)

    def tick(self, now_ns: int) -> bool:
        if now_ns < self.epoch_ns:
            return False
        core = self.core
        target = min((now_ns - self.epoch_ns) // self.control_ns, self.steps * self.per_period)
        self.ticks += 1
        self.first_tick_ns = self.first_tick_ns or now_ns
        self.last_tick_ns = now_ns
        if target <= self.n and self.inputs is not None:
            return False
        self.n = target
        fresh = self.state is not None and now_ns - self.state_at_ns <= self.stale_after_ns
        if target // self.per_period > core.k or self.inputs is None:
            self._close_periods(now_ns, target // self.per_period, fresh)
        if core.k >= self.steps:
            self.done()
            return True
        self._command(fresh)
        return False

    def _close_periods(self, now_ns: int, k_target: int, fresh: bool) -> None:
        core = self.core
        if self.inputs is None:
            self.inputs = self._held_inputs(core.k * self.period_ns)
        if self.rejoin:
            # Periods that passed while the process was away (a restarted agent): not run again.
            self.rejoin = False
            if k_target - 1 > core.k:
                self.skipped_steps += k_target - 1 - core.k
                core.resume(replace(core.sample(), k=k_target - 1))
        while core.k < k_target:
            # Period k closes on the inputs held over it (gathered at t_k), as in lockstep.
            late = now_ns - (self.epoch_ns + (core.k + 1) * self.period_ns)
            self.lateness.add(late)
            self.interval_lateness.add(late)
            mean = tuple(sum(x) / len(self.applied) for x in zip(*self.applied)) if self.applied else core.effort
            self.applied = []
            self.emit(core.realtime_step(self.inputs, self.state if fresh else None, mean))
            self.inputs = self._held_inputs(core.k * self.period_ns)

    def _command(self, fresh: bool) -> None:
        n = self.n
        if not fresh or self.state is None:
            self.stale_commands += 1
            if not self.stale_now:
                self.stale_now = True
                self.on_stale(f"no joint_states younger than {self.stale_after_ns / 1e9:g} s at control step {n}: "
                              "sending zero effort until they come again")
            self.send(n, (0.0,) * len(self.core.q))
            return
        self.stale_now = False
        assert self.inputs is not None
        self.send(n, self.core.realtime_command(self.inputs, self.state))

    def report(self) -> dict:
        out = super().report()
        out.setdefault("realtime", {})["stale_plant_commands"] = self.stale_commands
        return out
