"""How an agent's steps are driven: in lockstep by the arrival of step-k data, in realtime by
the wall clock. Free of ROS: the node hands a driver decoded samples and a clock, and the
driver hands back the samples to publish (``emit``) and says when the run is over (``done``).

Both drivers run the same :class:`~el_core.follower.FollowerCore` step; only what counts as a
step's inputs, and when a step runs, differ. The node picks one at start and never asks which.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import replace

from el_core.controller import ControllerGains
from el_core.delay import extrapolated
from el_core.follower import AgentSample, FollowerCore, HeldInputs, gather_held_inputs
from el_core.inbox import Inbox, Topology, merge_topology
from el_core.lateness import LatenessHistogram
from el_core.observer import ObserverGains

Emit = Callable[[AgentSample], None]
Done = Callable[[], None]
ZERO = (0.0, 0.0)


class StepDriver(ABC):
    """The interface between an agent node and its step loop.

    ``on_*`` take validated samples (sender id, step k, two 2-vectors); lockstep may raise
    :class:`~el_core.inbox.RejectedSample`, which the node counts as a drop.
    """

    #: Wall-clock tick period [ns] the node must call :meth:`tick` with, None for no ticks.
    tick_period_ns: int | None = None

    def __init__(self, core: FollowerCore, steps: int, mu: float, emit: Emit, done: Done) -> None:
        self.core, self.steps, self.mu, self.emit, self.done = core, steps, mu, emit, done
        self.started = False

    def begin(self) -> None:
        """Sample 0 is out and every endpoint is matched: steps may run from now on."""
        self.started = True

    @abstractmethod
    def on_leader(self, k: int, q0: tuple, dq0: tuple) -> None: ...

    @abstractmethod
    def on_state(self, sender: int, k: int, q: tuple, dq: tuple) -> None: ...

    @abstractmethod
    def on_estimate(self, sender: int, k: int, r_hat: tuple, v_hat: tuple) -> None: ...

    @abstractmethod
    def on_topology(self, topo: Topology) -> None: ...

    def set_gains(self, controller: ControllerGains, observer: ObserverGains,
                  law_values: Mapping[str, float] | None = None) -> int:
        """Live gains (and a plugin law's live parameter values), used from the next step the
        agent runs; returns that step k (sample k + 1 is the first they shape)."""
        self.core.set_gains(controller, observer)
        self.core.set_law_values(law_values or {})
        self.mu = controller.mu
        return self.core.k

    def on_plant(self, state, stamp_ns: int = 0) -> None:  # noqa: B027  (a hook: the in-node plant has none)
        """A state of a plant outside the agent (el_core.plant_drivers)."""

    def set_epoch(self, epoch_ns: int) -> None:  # noqa: B027  (a hook; lockstep needs no epoch)
        """Realtime only: the wall-clock time [ns] of t = 0."""

    @abstractmethod
    def topologies(self) -> list[Topology]:
        """The topologies held, sorted by from_ns: what the node's subscriptions follow."""

    def join(self, sender: int, kind: str) -> None:  # noqa: B027  (a hook; realtime needs nothing)
        """A new subscription to ``sender``'s ``kind`` stream ("state" or "estimate")."""

    def waiting_for(self) -> str | None:
        """Lockstep: what the next step lacks, in words; None when nothing is awaited."""
        return None

    def missing(self) -> list[tuple[str, int]]:
        """Lockstep: the streams whose sample of the next step is not in (Inbox.missing)."""
        return []

    def ready_to_tick(self) -> bool:
        return False

    def tick(self, now_ns: int) -> bool:
        """Realtime only: run every step due at ``now_ns``; True once the last step ran."""
        return True

    def report(self) -> dict:
        """Extra fields of the node's report (timing)."""
        return {}

    def interval_summary(self) -> dict:
        """Realtime only: the timing of the steps since the last call, for the node's status."""
        return {}


class LockstepDriver(StepDriver):
    """Step k runs as soon as the inbox holds every input of step k (see :mod:`el_core.inbox`)."""

    def __init__(self, core: FollowerCore, steps: int, mu: float, emit: Emit, done: Done, inbox: Inbox) -> None:
        super().__init__(core, steps, mu, emit, done)
        self.inbox = inbox

    def begin(self) -> None:
        super().begin()
        self.advance()

    def on_leader(self, k, q0, dq0) -> None:
        self.inbox.add_leader(k, q0, dq0)
        self.advance()

    def on_state(self, sender, k, q, dq) -> None:
        self.inbox.add_state(sender, k, q, dq)
        self.advance()

    def on_estimate(self, sender, k, r_hat, v_hat) -> None:
        self.inbox.add_estimate(sender, k, r_hat, v_hat)
        self.advance()

    def on_topology(self, topo: Topology) -> None:
        self.inbox.add_topology(topo)
        self.advance()

    def topologies(self) -> list[Topology]:
        return self.inbox.topologies

    def join(self, sender: int, kind: str) -> None:
        self.inbox.join(sender, kind)

    def waiting_for(self) -> str | None:
        return self.inbox.waiting_for() if self.started and self.core.k < self.steps else None

    def missing(self) -> list[tuple[str, int]]:
        return self.inbox.missing() if self.started and self.core.k < self.steps else []

    def advance(self) -> None:
        """Run every step whose inputs are complete; ``done`` after the last."""
        if not self.started:
            return
        core = self.core
        while core.k < self.steps:
            ready = self.inbox.ready()
            if ready is None:
                return
            topo, samples = ready
            core.step(gather_held_inputs(core.agent_id, topo.sensing, topo.estimate, samples, self.mu, len(core.q)))
            self.inbox.advance()
            self.emit(core.sample())
        self.done()


class _Latest:
    """A neighbour's latest state and estimate, with the step each was sampled at."""

    __slots__ = ("dq", "estimate_k", "q", "r_hat", "state_k", "v_hat")

    def __init__(self) -> None:
        self.state_k: int | None = None
        self.estimate_k: int | None = None
        self.q: tuple[float, ...] = ZERO
        self.dq: tuple[float, ...] = ZERO
        self.r_hat: tuple[float, ...] = ZERO
        self.v_hat: tuple[float, ...] = ZERO


class RealtimeDriver(StepDriver):
    """Step k runs at the first tick after t_(k+1) on the wall clock, from t = 0 at the epoch.

    It uses the latest sample of each neighbour; one older than ``stale_periods`` periods counts
    as a missing edge (the step runs as if the edge were not in force). Counts the ticks and
    records the lateness of each step after t_(k+1) in histograms, for the report and for the
    periodic status (bounded memory, however long the run).

    ``rejoin``: the core resumed from an earlier sample of a process that died; the first tick
    puts it at the current step without running the steps in between: the simulated arm stood
    still, held at its last sample's q and dq, while its process was away (the time the wall
    clock went on without it), and its leader estimate is the one it had then.
    """

    def __init__(self, core: FollowerCore, steps: int, mu: float, emit: Emit, done: Done, period_ns: int,
                 stale_periods: int, epoch_ns: int = 0, rejoin: bool = False, compensate: bool = False) -> None:
        super().__init__(core, steps, mu, emit, done)
        self.compensate = compensate      # each neighbour's latest sample extrapolated to t (el_core.delay)
        self.tick_period_ns = period_ns
        self.period_ns, self.stale_ns, self.epoch_ns = period_ns, stale_periods * period_ns, epoch_ns
        self.latest: dict[int, _Latest] = {}
        self.held: list[Topology] = []
        self.lateness = LatenessHistogram(period_ns)
        self.interval_lateness = LatenessHistogram(period_ns)   # since the last interval_summary()
        self.ticks = 0
        self.first_tick_ns: int | None = None
        self.last_tick_ns: int | None = None
        # Steps in which an edge in force had no fresh sample, in all and per edge ("sensing 2->3").
        self.missing_data_steps = 0
        self.missing_by_edge: dict[str, int] = {}
        self.steps_without_topology = 0   # the last topology's valid_until had passed
        self.rejoin = rejoin
        self.skipped_steps = 0            # steps that passed while the process was away (rejoin)

    def _slot(self, sender: int) -> _Latest:
        slot = self.latest.get(sender)
        if slot is None:
            slot = self.latest[sender] = _Latest()
        return slot

    def on_leader(self, k, q0, dq0) -> None:
        s = self._slot(0)
        s.state_k = s.estimate_k = k
        s.q, s.dq, s.r_hat, s.v_hat = q0, dq0, q0, dq0

    def on_state(self, sender, k, q, dq) -> None:
        s = self._slot(sender)
        s.state_k, s.q, s.dq = k, q, dq

    def on_estimate(self, sender, k, r_hat, v_hat) -> None:
        s = self._slot(sender)
        s.estimate_k, s.r_hat, s.v_hat = k, r_hat, v_hat

    def on_topology(self, topo: Topology) -> None:
        self.held = merge_topology(self.held, topo)[-4:]

    def topologies(self) -> list[Topology]:
        return self.held

    def set_epoch(self, epoch_ns: int) -> None:
        if self.epoch_ns <= 0:
            self.epoch_ns = epoch_ns

    def ready_to_tick(self) -> bool:
        return self.started and self.epoch_ns > 0

    def _fresh(self, t_ns: int) -> dict[int, tuple[AgentSample, bool, bool]]:
        """Every neighbour with a part sampled within ``stale_periods`` of t: its sample as of
        step k, and whether its state and its estimate are fresh."""
        out = {}
        k = self.core.k
        for j, s in self.latest.items():
            state_ok = s.state_k is not None and abs(t_ns - s.state_k * self.period_ns) <= self.stale_ns
            est_ok = s.estimate_k is not None and abs(t_ns - s.estimate_k * self.period_ns) <= self.stale_ns
            if state_ok or est_ok:
                sample = AgentSample(j, k, s.q if state_ok else ZERO, s.dq if state_ok else ZERO, ZERO,
                                     s.r_hat if est_ok else ZERO, s.v_hat if est_ok else ZERO)
                if self.compensate:
                    sample = extrapolated(sample, self._age_s(t_ns, s.state_k), self._age_s(t_ns, s.estimate_k))
                out[j] = (sample, state_ok, est_ok)
        return out

    def _age_s(self, t_ns: int, k: int | None) -> float:
        """How old [s] a part sampled at step k is at t (0 for a part not fresh or never received)."""
        return 0.0 if k is None or abs(t_ns - k * self.period_ns) > self.stale_ns else (t_ns - k * self.period_ns) / 1e9

    def tick(self, now_ns: int) -> bool:
        if now_ns < self.epoch_ns:
            return False
        core = self.core
        target = min((now_ns - self.epoch_ns) // self.period_ns, self.steps)
        self.ticks += 1
        if self.first_tick_ns is None:
            self.first_tick_ns = now_ns
        self.last_tick_ns = now_ns
        if self.rejoin:
            self.rejoin = False
            if target - 1 > core.k:
                self.skipped_steps = target - 1 - core.k
                core.resume(replace(core.sample(), k=target - 1))
        while core.k < target:
            t_ns = core.k * self.period_ns
            # Step k can run from t_{k+1} on, once sample k of every neighbour can exist.
            late = now_ns - (self.epoch_ns + t_ns + self.period_ns)
            self.lateness.add(late)
            self.interval_lateness.add(late)
            core.step(self._held_inputs(t_ns))
            self.emit(core.sample())
        if core.k >= self.steps:
            self.done()
            return True
        return False

    def _held_inputs(self, t_ns: int) -> HeldInputs:
        """The inputs of the step at ``t_ns``: the edges in force whose source has a fresh sample."""
        topo = next((t for t in reversed(self.held) if t.from_ns <= t_ns), None)
        if topo is not None and not topo.covers(t_ns):
            # The last announced topology has run out and no newer one came (the topology
            # manager is gone): no edge is known to be in force, so none is used.
            self.steps_without_topology += 1
            topo = None
        fresh = self._fresh(t_ns)
        sensing = tuple(e for e in (topo.sensing if topo else ()) if e.source in fresh and fresh[e.source][1])
        estimate = tuple(e for e in (topo.estimate if topo else ()) if e.source in fresh and fresh[e.source][2])
        if topo is not None:
            self._count_missing(topo, sensing, estimate)
        samples = {j: f[0] for j, f in fresh.items()}
        return gather_held_inputs(self.core.agent_id, sensing, estimate, samples, self.mu, len(self.core.q))

    def _count_missing(self, topo: Topology, sensing: tuple, estimate: tuple) -> None:
        """Count this agent's in-edges in force whose source had no fresh sample for the step."""
        me = self.core.agent_id
        missing = [(family, e) for family, in_force, used in (("sensing", topo.sensing, sensing),
                                                              ("estimate", topo.estimate, estimate))
                   for e in in_force if e.target == me and e not in used]
        if missing:
            self.missing_data_steps += 1
        for family, e in missing:
            key = f"{family} {e.source}->{e.target}"
            self.missing_by_edge[key] = self.missing_by_edge.get(key, 0) + 1

    def report(self) -> dict:
        if self.ticks < 2 or self.first_tick_ns is None or self.last_tick_ns is None:
            return {}
        span = (self.last_tick_ns - self.first_tick_ns) / 1e9
        # Ticks that ran, per wall second: a step caught up inside a late tick does not count.
        return {"realtime": {"achieved_rate_hz": (self.ticks - 1) / max(span, 1e-9),
                             "asked_rate_hz": 1e9 / self.period_ns, "ticks": self.ticks,
                             # late_steps_fraction: steps that ran more than a period after t_(k+1).
                             **self.lateness.summary(),
                             # An edge in force without a sample younger than the staleness bound.
                             "missing_data_steps": self.missing_data_steps,
                             "steps_without_topology": self.steps_without_topology,
                             "skipped_steps": self.skipped_steps,
                             "missing_data_by_edge": dict(sorted(self.missing_by_edge.items()))}}

    def interval_summary(self) -> dict:
        """The lateness of the steps since the last call (:meth:`LatenessHistogram.summary`)."""
        out = self.interval_lateness.summary()
        self.interval_lateness = LatenessHistogram(self.period_ns)
        return out
