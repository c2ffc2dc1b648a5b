"""Sensing graphs G_A,j, estimate graphs G_B,j, the switching signal and outages, free of ROS.

Node 0 is the leader, nodes 1..n the followers. An edge (j, i, w) means agent i receives from
agent j with weight w > 0 (a_ij or b_ij = w). Times are integer nanoseconds, so that sigma(t)
and the outage windows are exact at their edges whatever the sample period.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from el_core.params import NS_PER_S


class TopologyError(ValueError):
    """A graph or a switching description violates what the paper assumes."""


@dataclass(frozen=True)
class Edge:
    """j -> i with weight [-]: agent ``target`` receives from agent ``source``."""

    source: int
    target: int
    weight: float


@dataclass(frozen=True)
class Digraph:
    """A weighted digraph on the leader 0 and followers 1..n."""

    n_followers: int
    edges: tuple[Edge, ...]

    def __post_init__(self) -> None:
        seen = set()
        for e in self.edges:
            for node in (e.source, e.target):
                if not 0 <= node <= self.n_followers:
                    raise TopologyError(f"edge {e.source}->{e.target}: agent {node} is not in 0..{self.n_followers}")
            if e.source == e.target:
                raise TopologyError(f"edge {e.source}->{e.target} is a self-loop")
            if e.target == 0:
                raise TopologyError(f"edge {e.source}->0 enters the leader; no edge may enter node 0")
            if not (np.isfinite(e.weight) and e.weight > 0):
                raise TopologyError(f"edge {e.source}->{e.target} has weight {e.weight!r}; weights must be positive")
            if (e.source, e.target) in seen:
                raise TopologyError(f"edge {e.source}->{e.target} is listed twice")
            seen.add((e.source, e.target))

    def in_edges(self, agent: int) -> tuple[Edge, ...]:
        return tuple(e for e in self.edges if e.target == agent)

    def reachable_from_leader(self) -> set[int]:
        """The followers a directed path from the leader reaches (breadth first; networkx is
        not imported here: it was a third of every node's start-up, 0.36 s of about 1 s)."""
        out: dict[int, list[int]] = {}
        for e in self.edges:
            out.setdefault(e.source, []).append(e.target)
        seen, frontier = set(), [0]
        while frontier:
            frontier = [j for i in frontier for j in out.get(i, ()) if j not in seen]
            seen.update(frontier)
        return seen

    def has_leader_spanning_tree(self) -> bool:
        """True if every follower is reachable from the leader (a directed spanning tree rooted at 0)."""
        return len(self.reachable_from_leader()) == self.n_followers

    def adjacency(self) -> np.ndarray:
        """A with a_ij = weight of j -> i, shape (n+1, n+1)."""
        a = np.zeros((self.n_followers + 1, self.n_followers + 1))
        for e in self.edges:
            a[e.target, e.source] = e.weight
        return a

    def laplacian(self) -> np.ndarray:
        """L = diag(A 1) - A, shape (n+1, n+1); its first row is zero (no edge enters node 0)."""
        a = self.adjacency()
        return np.diag(a.sum(axis=1)) - a

    def l22(self) -> np.ndarray:
        """The follower block L_22 of eq:laplacian_partition, shape (n, n)."""
        return self.laplacian()[1:, 1:]


def lyapunov_gamma(l22: np.ndarray) -> np.ndarray:
    """Diagonal Gamma > 0 with Gamma L22 + L22^T Gamma > 0 (Lemma cor:dst_laplacian_pd), as a vector.

    For a graph with a spanning tree rooted at the leader L22 is a nonsingular M-matrix, so
    x = L22^-1 1 > 0 and y = L22^-T 1 > 0, and Gamma = diag(y_i / x_i) makes the symmetric part
    positive definite (Qu's construction). Scaled so that max gamma_i = 1, as the paper assumes.
    """
    ones = np.ones(l22.shape[0])
    try:
        x = np.linalg.solve(l22, ones)
        y = np.linalg.solve(l22.T, ones)
    except np.linalg.LinAlgError as exc:
        raise TopologyError("L22 is singular: the graph has no spanning tree rooted at the leader") from exc
    if np.any(x <= 0) or np.any(y <= 0):
        raise TopologyError("L22 is not a nonsingular M-matrix: no spanning tree rooted at the leader")
    gamma = y / x
    return gamma / gamma.max()


def lyapunov_x(l22: np.ndarray, gamma: np.ndarray | None = None) -> np.ndarray:
    """X = Gamma L22 + L22^T Gamma, shape (n, n) (the paper's X before the Kronecker with I_p)."""
    g = np.diag(lyapunov_gamma(l22) if gamma is None else gamma)
    return g @ l22 + l22.T @ g


@dataclass(frozen=True)
class Outage:
    """All edges of one graph family ('sensing' or 'estimate') vanish on [start, end) [ns]."""

    family: str
    start_ns: int
    end_ns: int

    def covers(self, t_ns: int) -> bool:
        return self.start_ns <= t_ns < self.end_ns


EMPTY: tuple[Edge, ...] = ()


@dataclass(frozen=True)
class TopologySchedule:
    """G_A(t) = G_A,sigma(t) and G_B(t) = G_B,sigma(t), less the outages.

    sigma(t) = order[floor((t - start) / period) mod len(order)] for t >= start, order[0] before.
    Graph indices in ``order`` are 1-based, like the paper's j.
    """

    sensing: tuple[Digraph, ...]
    estimate: tuple[Digraph, ...]
    period_ns: int
    order: tuple[int, ...]
    start_ns: int = 0
    outages: tuple[Outage, ...] = field(default_factory=tuple)

    def sigma(self, t_ns: int) -> int:
        """The graph index j in force at t [ns], 1-based."""
        if t_ns < self.start_ns:
            return self.order[0]
        return self.order[((t_ns - self.start_ns) // self.period_ns) % len(self.order)]

    def in_outage(self, family: str, t_ns: int) -> bool:
        return any(o.family == family and o.covers(t_ns) for o in self.outages)

    def sensing_edges(self, t_ns: int) -> tuple[Edge, ...]:
        if self.in_outage("sensing", t_ns):
            return EMPTY
        return self.sensing[self.sigma(t_ns) - 1].edges

    def estimate_edges(self, t_ns: int) -> tuple[Edge, ...]:
        if self.in_outage("estimate", t_ns):
            return EMPTY
        return self.estimate[self.sigma(t_ns) - 1].edges

    def change_times(self, end_ns: int) -> list[int]:
        """Every instant in [0, end] [ns] at which the set of edges may change, sorted, 0 included."""
        times = {0}
        t = self.start_ns
        while t <= end_ns:
            if t >= 0:
                times.add(t)
            t += self.period_ns
        for o in self.outages:
            times.update(x for x in (o.start_ns, o.end_ns) if 0 <= x <= end_ns)
        return sorted(times)

    def possible_in_neighbours(self, family: str, agent: int) -> tuple[int, ...]:
        """Every j that is an in-neighbour of ``agent`` in some graph of the family, sorted."""
        graphs = self.sensing if family == "sensing" else self.estimate
        return tuple(sorted({e.source for g in graphs for e in g.edges if e.target == agent}))


def edges_from_pairs(pairs: Iterable[Sequence[float]], default_weight: float, n_followers: int) -> Digraph:
    """Build a :class:`Digraph` from [j, i] or [j, i, w] lists."""
    edges = []
    for p in pairs:
        w = float(p[2]) if len(p) == 3 else float(default_weight)
        edges.append(Edge(int(p[0]), int(p[1]), w))
    return Digraph(n_followers, tuple(edges))


def format_graph(g: Digraph) -> str:
    """'0->1:5.0 1->2:5.0': one graph as one string (the topology manager's parameter format)."""
    return " ".join(f"{e.source}->{e.target}:{e.weight!r}" for e in g.edges)


def parse_graph(text: str, n: int) -> Digraph:
    """The inverse of :func:`format_graph`; raises :class:`TopologyError` naming the bad item."""
    edges = []
    for item in text.split():
        try:
            pair, w = item.split(":")
            j, i = pair.split("->")
            edges.append(Edge(int(j), int(i), float(w)))
        except ValueError as exc:
            raise TopologyError(f"graph item {item!r} is not 'j->i:weight'") from exc
    return Digraph(n, tuple(edges))


@dataclass(frozen=True)
class Segment:
    """The edges in force on [from_ns, until_ns) (until_ns = -1: to the end of the run)."""

    from_ns: int
    until_ns: int
    sigma: int
    sensing: tuple[Edge, ...]
    estimate: tuple[Edge, ...]
    sensing_outage: bool
    estimate_outage: bool


def segments(schedule: TopologySchedule, end_ns: int) -> list[Segment]:
    """Every topology change of [0, end] [ns] as a segment holding until the next change."""
    times = schedule.change_times(end_ns)
    return [Segment(a, b, schedule.sigma(a), schedule.sensing_edges(a), schedule.estimate_edges(a),
                    schedule.in_outage("sensing", a), schedule.in_outage("estimate", a))
            for a, b in zip(times, [*times[1:], -1])]


def schedule_from_parameters(n: int, sensing: Sequence[str], estimate: Sequence[str], period_s: float,
                             order: Sequence[int], start_s: float, outages: Sequence[str]) -> TopologySchedule:
    """The schedule from the topology manager's parameters (graphs as :func:`format_graph` text,
    outages as 'family start_s end_s'); raises :class:`TopologyError` naming what is wrong."""
    outs = []
    for text in outages:
        if text.strip():
            try:
                fam, a, b = text.split()
                outs.append(Outage(fam, round(float(a) * NS_PER_S), round(float(b) * NS_PER_S)))
            except ValueError as exc:
                raise TopologyError(f"outage {text!r} is not 'estimate|sensing start_s end_s'") from exc
    return TopologySchedule(tuple(parse_graph(g, n) for g in sensing), tuple(parse_graph(g, n) for g in estimate),
                            round(period_s * NS_PER_S), tuple(order), round(start_s * NS_PER_S), tuple(outs))
