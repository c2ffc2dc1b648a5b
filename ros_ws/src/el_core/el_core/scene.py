"""Where the run is drawn in the frame ``world``, and what each agent draws of it, free of ROS.

The arms stand side by side along x, agent i's base at x = (i - 1) c (c the cell width, twice
the team's largest reach and a margin), the leader's place at x = -c. Each agent draws its own
links, the leader's pose with those links (the ghost), and the edges into it that are in force
at its step: G_A's below the arms, G_B's below those. An edge j -> i is an arc from j's place to
i's with an arrowhead at i; arcs that go right bulge down, arcs that go left bulge up, so that
j -> i and i -> j stay apart. The union of every agent's arcs is the graph in force; an outage
is a row with no arc.
"""
from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

Point = tuple[float, float]

ARC_SEGMENTS = 12
"""Straight pieces per drawn arc."""


@dataclass(frozen=True)
class World:
    """The drawing's geometry [m]: ``cell`` is the distance between two bases, ``reach`` the
    team's largest arm reach."""

    cell: float
    reach: float

    @classmethod
    def for_reach(cls, reach: float) -> World:
        """Cells twice the largest reach plus a tenth, so that two arms never overlap."""
        return cls(cell=2.2 * reach, reach=reach)

    def base(self, node: int) -> Point:
        """The place of node ``node`` (0: the leader) [m]."""
        return ((node - 1) * self.cell, 0.0)

    def placed(self, node: int, points: Sequence[Sequence[float]]) -> list[tuple[float, float, float]]:
        """An arm's polyline (``EulerLagrangeModel.link_points``, its base frame) moved to node
        ``node``'s place [m]."""
        x0 = (node - 1) * self.cell
        return [(x0 + p[0], p[1], p[2]) for p in points]

    def row_y(self, family: str) -> float:
        """The baseline of a graph family's arcs: G_A ('sensing') under the arms, G_B under it."""
        top = -1.9 * self.reach
        return top if family == "sensing" else top - 1.8 * self.reach

    def arc(self, source: int, target: int, family: str) -> list[Point]:
        """The polyline of edge source -> target, ARC_SEGMENTS + 1 points, ending at the target."""
        x0, x1 = self.base(source)[0], self.base(target)[0]
        y = self.row_y(family)
        depth = min(0.15 * abs(x1 - x0), 0.8 * self.reach) * (-1.0 if x1 > x0 else 1.0)
        s = np.linspace(0.0, 1.0, ARC_SEGMENTS + 1)
        return [(float(x0 + (x1 - x0) * u), float(y + 4.0 * depth * u * (1.0 - u))) for u in s]

    def edge_segments(self, sources: Iterable[int], target: int, family: str) -> list[Point]:
        """Point pairs (a LINE_LIST) of the arcs from ``sources`` into ``target`` with their
        arrowheads: two segments at the target, 0.12 reach long."""
        pts: list[Point] = []
        for j in sorted(sources):
            arc = self.arc(j, target, family)
            for a, b in itertools.pairwise(arc):
                pts += [a, b]
            tip, before = np.array(arc[-1]), np.array(arc[-2])
            back = (before - tip) / max(float(np.linalg.norm(before - tip)), 1e-12) * 0.12 * self.reach
            for angle in (0.45, -0.45):
                c, s = np.cos(angle), np.sin(angle)
                head = tip + np.array([c * back[0] - s * back[1], s * back[0] + c * back[1]])
                pts += [(float(tip[0]), float(tip[1])), (float(head[0]), float(head[1]))]
        return pts


def tracking_errors(q: Sequence[float], dq: Sequence[float], r_hat: Sequence[float], v_hat: Sequence[float],
                    q0: Sequence[float], dq0: Sequence[float]) -> tuple[list[float], list[float]]:
    """(position errors, velocity errors) of one agent at one step, each ``2 p`` long: first the
    tracking error q_i - q0 [rad] (dq_i - dq0 [rad/s]), then the observer's error r_hat_i - q0
    [rad] (v_hat_i - dq0 [rad/s])."""
    q0a, dq0a = np.asarray(q0, float), np.asarray(dq0, float)
    pos = np.concatenate([np.asarray(q, float) - q0a, np.asarray(r_hat, float) - q0a])
    vel = np.concatenate([np.asarray(dq, float) - dq0a, np.asarray(v_hat, float) - dq0a])
    return pos.tolist(), vel.tolist()


def error_names(joint_names: Sequence[str]) -> list[str]:
    """The names of :func:`tracking_errors`' entries: ``tracking/<joint>`` then ``estimation/<joint>``."""
    return [f"tracking/{j}" for j in joint_names] + [f"estimation/{j}" for j in joint_names]
