"""What an agent has received, held by sample step, and when a step may run. Free of ROS.

Lockstep rule: step k of agent i runs when (1) the leader's sample k is in (the leader paces
simulated time and never runs more than a window ahead of the slowest agent), (2) a topology
update covering t_k is in, and (3) for every G_A edge j->i in force at t_k the state of j at
t_k is in, and for every G_B edge j->i the estimate of j at t_k. Step k's inputs are products
of step k - 1 only, so no topology can make this wait on itself: cycles, an empty G_B and an
agent with no in-neighbour all just wait for the leader's pace.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from el_core.delay import NO_DELAY, LinkDelay, received
from el_core.follower import AgentSample
from el_core.graphs import Edge


@dataclass
class Topology:
    """Edges in force on [from_ns, until_ns); until_ns < 0 means until further notice."""

    from_ns: int
    until_ns: int
    sensing: tuple[Edge, ...]
    estimate: tuple[Edge, ...]

    def covers(self, t_ns: int) -> bool:
        return self.from_ns <= t_ns and (self.until_ns < 0 or t_ns < self.until_ns)


def _reaches(t: Topology) -> float:
    return float("inf") if t.until_ns < 0 else t.until_ns


def merge_topology(held: list, topo: Topology) -> list:
    """``held`` (sorted by from_ns) with ``topo`` added: one topology per from_ns, the one that
    reaches further (the manager announces a segment a horizon at a time, and a repeat of an
    earlier announcement never takes back what a later one gave)."""
    same = next((t for t in held if t.from_ns == topo.from_ns), None)
    if same is not None and _reaches(same) >= _reaches(topo) and (same.sensing, same.estimate) == \
            (topo.sensing, topo.estimate):
        return held
    return sorted([t for t in held if t.from_ns != topo.from_ns] + [topo], key=lambda t: t.from_ns)


def streams_needed(topologies: list, agent_id: int, t_ns: int) -> set[tuple[str, int]]:
    """The neighbour streams ("state" or "estimate", sender) agent ``agent_id`` needs from time
    ``t_ns`` on: its in-edges in every held topology that reaches past ``t_ns``, the leader's
    (always read) left out. The coming topology's are among them as soon as it is announced, so
    a subscription is made before its edge is in force and ends after its last step."""
    out: set[tuple[str, int]] = set()
    for n, topo in enumerate(topologies):
        if 0 <= topo.until_ns <= t_ns and n < len(topologies) - 1:
            continue   # over; the last one held is kept (its extension may still be on its way)
        out.update(("state", e.source) for e in topo.sensing if e.target == agent_id and e.source != 0)
        out.update(("estimate", e.source) for e in topo.estimate if e.target == agent_id and e.source != 0)
    return out


def in_edges_at(topologies: list, agent_id: int, t_ns: int) -> dict[str, tuple[int, ...]]:
    """The senders of the edges into ``agent_id`` in force at ``t_ns`` per family ("sensing",
    "estimate"); empty families when no held topology covers ``t_ns``."""
    topo = next((t for t in reversed(topologies) if t.covers(t_ns)), None)
    if topo is None:
        return {"sensing": (), "estimate": ()}
    return {"sensing": tuple(sorted(e.source for e in topo.sensing if e.target == agent_id)),
            "estimate": tuple(sorted(e.source for e in topo.estimate if e.target == agent_id))}


def next_change_ns(topologies: list, t_ns: int) -> int | None:
    """The first time after ``t_ns`` at which a held topology begins or ends (None: none)."""
    times = [x for topo in topologies for x in (topo.from_ns, topo.until_ns) if x > t_ns]
    return min(times) if times else None


class RejectedSample(ValueError):
    """A sample that must not be used: a repeat of one already held, or outside the window."""


class ConflictingSample(RejectedSample):
    """A second, different sample for a step already held: two writers on one topic."""


@dataclass
class _Parts:
    q: tuple | None = None
    dq: tuple | None = None
    r_hat: tuple | None = None
    v_hat: tuple | None = None


@dataclass
class Inbox:
    """Samples by step for one agent.

    ``horizon`` [steps] bounds how far ahead of ``next_step`` a sample may be: in lockstep no
    genuine sample is more than W + P + 1 steps ahead (the leader runs at most a window W ahead of
    the slowest agent's progress as it knows it, which in a recorded run is the recorder's report,
    sent every P = RECORDER_PROGRESS_EVERY steps; a neighbour at most one step ahead of the
    leader), so the agent's horizon is that plus one.

    Streams. Each sender's samples of one kind come as one reliable, ordered stream per
    subscription, so after its first sample a stream is taken only in order (k, k + 1, ...) and
    within the horizon. A stream is *joined* when the agent subscribes (at its start, when the
    topology brings a new in-neighbour, when it resumed after a restart): the writer's history
    then delivers its recent samples first, from at or before ``next_step`` (the history is deeper
    than the lockstep window). Samples of steps this agent has run are not needed and are passed
    over; the stream begins with the sample of ``next_step``; one further ahead is refused and
    fixes nothing, so that nothing a stray writer sends first can make the inbox skip a genuine
    step. Every sample is checked before anything is remembered of it: a rejected sample changes
    nothing that is accepted next (a stray sample stamped ahead must not block the later genuine
    ones of its sender). A second, different sample for a step accepted within the horizon is a
    :class:`ConflictingSample` (another writer on the topic); the same sample again is ignored,
    for a sender that restarted sends its last samples once more. Memory is bounded by the horizon.
    """

    agent_id: int
    period_ns: int
    horizon: int
    next_step: int = 0
    conflicts: int = 0
    delay: LinkDelay = NO_DELAY                      # step k uses the samples of step k - d (el_core.delay)
    _parts: dict = field(default_factory=dict)       # k -> {sender: _Parts}
    _topologies: list = field(default_factory=list)  # sorted by from_ns
    _expected: dict = field(default_factory=dict)    # (sender, kind) -> the step its next sample has;
    #                                                   absent: joined, its first sample not in yet
    _recent: dict = field(default_factory=dict)      # (sender, kind) -> {k: values} of the last horizon steps

    @property
    def need(self) -> int:
        """The step whose samples step ``next_step`` uses: ``next_step`` itself, or d steps
        before it with a delay (el_core.delay). Asked for every sample received."""
        d = self.delay.steps
        return self.next_step - d if self.next_step > d else 0

    def _slot(self, k: int, sender: int, kind: str, values: tuple) -> _Parts | None:
        """The slot for a sample, None for one that is simply no longer needed (or a repeat)."""
        need = self.need
        if k > self.next_step + self.horizon:
            raise RejectedSample(f"{kind} of step {k} from {sender} is more than {self.horizon} steps ahead of "
                                 f"step {self.next_step}")
        key = (sender, kind)
        expected = self._expected.get(key)
        if expected is None:
            if k < need:
                return None   # history from before the step this agent needs next: not needed
            if k > need:
                raise RejectedSample(f"{kind} of step {k} from {sender} is ahead of step {need}: a stream "
                                     f"joined there begins with its sample of that step")
            expected = k
        if k > expected:
            raise RejectedSample(f"{kind} of step {k} from {sender} skips its steps {expected} .. {k - 1}")
        recent = self._recent.setdefault(key, {})
        if k < expected:
            held = recent.get(k)
            if held is None:
                if k < need:
                    # A step already run, older than the ring: not needed (the rest of an old
                    # subscription's queue after a new one joined the stream, for one).
                    return None
                raise RejectedSample(f"{kind} of step {k} from {sender} repeats one already received")
            if held != values:
                self.conflicts += 1
                raise ConflictingSample(f"a second, different {kind} of step {k} from {sender}: another writer "
                                        f"publishes on its topic (the first one received is kept)")
            return None   # the same sample again: a sender that restarted
        self._expected[key] = k + 1
        recent[k] = values
        recent.pop(k - self.horizon, None)
        if k < need:
            # A neighbour whose edge was not in force when that step ran: in order, just unused.
            return None
        return self._parts.setdefault(k, {}).setdefault(sender, _Parts())

    def join(self, sender: int, kind: str) -> None:
        """A new subscription to ``sender``'s stream of ``kind`` ("state", "estimate" or, for
        the leader, "leader sample"): its first sample is taken as described in the class notes."""
        self._expected.pop((sender, kind), None)
        self._recent.pop((sender, kind), None)

    def add_state(self, sender: int, k: int, q: tuple, dq: tuple) -> None:
        slot = self._slot(k, sender, "state", (q, dq))
        if slot is not None:
            slot.q, slot.dq = q, dq

    def add_estimate(self, sender: int, k: int, r_hat: tuple, v_hat: tuple) -> None:
        slot = self._slot(k, sender, "estimate", (r_hat, v_hat))
        if slot is not None:
            slot.r_hat, slot.v_hat = r_hat, v_hat

    def add_leader(self, k: int, q0: tuple, dq0: tuple) -> None:
        slot = self._slot(k, 0, "leader sample", (q0, dq0))
        if slot is not None:
            slot.q, slot.dq, slot.r_hat, slot.v_hat = q0, dq0, q0, dq0

    def add_topology(self, topo: Topology) -> None:
        self._topologies = merge_topology(self._topologies, topo)

    @property
    def topologies(self) -> list:
        """The topologies held (sorted by from_ns): the one in force and those announced after it."""
        return self._topologies

    def topology_at(self, t_ns: int) -> Topology | None:
        for topo in reversed(self._topologies):
            if topo.from_ns <= t_ns:
                return topo if topo.covers(t_ns) else None
        return None

    def missing(self) -> list[tuple[str, int]]:
        """The streams ("leader", 0), ("state", j), ("estimate", j) whose sample of ``next_step``
        is not in yet, and ("topology", 0) if no update covers its time."""
        k = self.next_step
        parts = self._parts.get(self.need, {})
        topo = self.topology_at(k * self.period_ns)
        out = [] if 0 in parts else [("leader", 0)]
        if topo is None:
            return [*out, ("topology", 0)]
        out += [("state", e.source) for e in topo.sensing
                if e.target == self.agent_id and e.source != 0
                and (parts.get(e.source) is None or parts[e.source].q is None)]
        out += [("estimate", e.source) for e in topo.estimate
                if e.target == self.agent_id and e.source != 0 and (parts.get(e.source) is None
                                                                    or parts[e.source].r_hat is None)]
        return out

    def waiting_for(self) -> str:
        """What step ``next_step`` still lacks, in words (for a stalled run's log)."""
        k = self.next_step
        names = {"leader": "the leader's sample", "topology": "a topology update covering its time"}
        missing = [names.get(kind) or f"the {kind} of {j}" for kind, j in self.missing()]
        streams = ", ".join(f"{kind} {sender}: next {n}" for (sender, kind), n in sorted(self._expected.items()))
        return f"step {k} waits for {', '.join(missing) or 'nothing'} (streams {streams or 'none'})"

    def ready(self) -> tuple[Topology, dict] | None:
        """(topology, samples by sender) if step ``next_step`` may run, else None."""
        k, need = self.next_step, self.need
        parts = self._parts.get(need)
        if not parts or 0 not in parts:
            return None
        topo = self.topology_at(k * self.period_ns)
        if topo is None:
            return None
        samples = {}
        for e in topo.sensing:
            if e.target == self.agent_id:
                p = parts.get(e.source)
                if p is None or p.q is None:
                    return None
        for e in topo.estimate:
            if e.target == self.agent_id:
                p = parts.get(e.source)
                if p is None or p.r_hat is None:
                    return None
        zero = (0.0, 0.0)
        for sender, p in parts.items():
            samples[sender] = AgentSample(sender, need, p.q or zero, p.dq or zero, zero, p.r_hat or zero,
                                          p.v_hat or zero)
        return topo, received(samples, k - need, self.period_ns / 1e9, self.delay)

    def advance(self) -> None:
        """Step ``next_step`` ran: forget the samples no later step uses and every topology it no
        longer needs."""
        used = self.need
        self.next_step += 1
        if self.need > used:
            self._parts.pop(used, None)
        t_ns = self.next_step * self.period_ns
        while len(self._topologies) > 1 and self._topologies[1].from_ns <= t_ns:
            self._topologies.pop(0)
