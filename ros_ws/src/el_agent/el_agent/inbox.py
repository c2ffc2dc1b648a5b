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
from typing import Optional

from el_agent.follower import AgentSample
from el_topology.graphs import Edge


@dataclass
class Topology:
    """Edges in force on [from_ns, until_ns); until_ns < 0 means until further notice."""

    from_ns: int
    until_ns: int
    sensing: tuple[Edge, ...]
    estimate: tuple[Edge, ...]

    def covers(self, t_ns: int) -> bool:
        return self.from_ns <= t_ns and (self.until_ns < 0 or t_ns < self.until_ns)


class RejectedSample(ValueError):
    """A sample that must not be used: duplicate, from a past step, or too far ahead."""


@dataclass
class _Parts:
    q: Optional[tuple] = None
    dq: Optional[tuple] = None
    r_hat: Optional[tuple] = None
    v_hat: Optional[tuple] = None


@dataclass
class Inbox:
    """Samples by step for one agent; ``horizon`` bounds how far ahead a sample may be [steps]."""

    agent_id: int
    period_ns: int
    horizon: int
    next_step: int = 0
    _parts: dict = field(default_factory=dict)       # k -> {sender: _Parts}
    _topologies: list = field(default_factory=list)  # sorted by from_ns
    _newest: dict = field(default_factory=dict)      # (sender, kind) -> newest step received

    def _slot(self, k: int, sender: int, kind: str) -> Optional[_Parts]:
        """The slot for a sample, None for one that is simply no longer needed."""
        newest = self._newest.get((sender, kind), -1)
        if k <= newest:
            raise RejectedSample(f"{kind} of step {k} from {sender} repeats or precedes step {newest} already received")
        self._newest[(sender, kind)] = k
        if k < self.next_step:
            # A neighbour whose edge was not in force when that step ran: in order, just unused.
            return None
        if k > self.next_step + self.horizon:
            raise RejectedSample(f"sample of step {k} from {sender} is more than {self.horizon} steps ahead")
        return self._parts.setdefault(k, {}).setdefault(sender, _Parts())

    def add_state(self, sender: int, k: int, q: tuple, dq: tuple) -> None:
        slot = self._slot(k, sender, "state")
        if slot is not None:
            slot.q, slot.dq = q, dq

    def add_estimate(self, sender: int, k: int, r_hat: tuple, v_hat: tuple) -> None:
        slot = self._slot(k, sender, "estimate")
        if slot is not None:
            slot.r_hat, slot.v_hat = r_hat, v_hat

    def add_leader(self, k: int, q0: tuple, dq0: tuple) -> None:
        slot = self._slot(k, 0, "leader")
        if slot is not None:
            slot.q, slot.dq, slot.r_hat, slot.v_hat = q0, dq0, q0, dq0

    def add_topology(self, topo: Topology) -> None:
        self._topologies = [t for t in self._topologies if t.from_ns != topo.from_ns] + [topo]
        self._topologies.sort(key=lambda t: t.from_ns)

    def topology_at(self, t_ns: int) -> Optional[Topology]:
        for topo in reversed(self._topologies):
            if topo.from_ns <= t_ns:
                return topo if topo.covers(t_ns) else None
        return None

    def ready(self) -> Optional[tuple[Topology, dict]]:
        """(topology, samples by sender) if step ``next_step`` may run, else None."""
        k = self.next_step
        parts = self._parts.get(k)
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
            samples[sender] = AgentSample(sender, k, p.q or zero, p.dq or zero, zero, p.r_hat or zero,
                                          p.v_hat or zero)
        return topo, samples

    def advance(self) -> None:
        """Step ``next_step`` ran: forget its samples and every topology it no longer needs."""
        self._parts.pop(self.next_step, None)
        self.next_step += 1
        t_ns = self.next_step * self.period_ns
        while len(self._topologies) > 1 and self._topologies[1].from_ns <= t_ns:
            self._topologies.pop(0)
