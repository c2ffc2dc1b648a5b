"""The Euler-Lagrange agent model (eq:euler_lagrange_general_agent): the interface every plant
model implements, free of ROS.

An agent obeys ``M(q) ddq + C(q, dq) dq + g(q) + zeta(t) = tau``. The controller never sees
any of these terms: only the simulated plant of each agent does, which is why they live
apart from :mod:`el_core.controller`.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

GRAVITY = 9.81
"""Gravitational acceleration [m/s^2] of the reference experiment (docs/experiment.md)."""


Vector = Sequence[float] | np.ndarray
"""A joint-space vector: shape (p,), a sequence of floats or an array."""


def leader_joint_names(p: int) -> tuple[str, ...]:
    """The leader's joints, joint1 .. joint<p>: it is a trajectory, not a robot (for p = 2 the
    two-link arm's names too)."""
    return tuple(f"joint{k + 1}" for k in range(p))


class ModelError(ValueError):
    """A model's parameters cannot describe a physical agent."""


@dataclass(frozen=True)
class ModelBounds:
    """The constants of P2 and P4 for one model over its configuration space: k_m, k_M [kg m^2]
    (extreme eigenvalues of M(q)), k_C [kg m^2] (sup ||C(q, dq)|| / ||dq||), k_g [N m]
    (sup ||g(q)||), and ``how`` they were found (the gain tool prints it)."""

    k_m: float
    k_M: float
    k_C: float
    k_g: float
    how: str


class EulerLagrangeModel(Protocol):
    """What a plant must provide; arrays have shape (p,) or (p, p)."""

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The joints' names, p of them: the JointState names of every message about this agent."""

    @property
    def dof(self) -> int:
        """Number of joints p."""

    @property
    def g(self) -> float:
        """Gravitational acceleration [m/s^2]."""

    @property
    def reach(self) -> float:
        """An upper bound of the tool's distance from the base [m] (the scene spaces arms by it)."""

    def mass_matrix(self, q: Vector) -> np.ndarray:
        """Inertia matrix M(q) [kg m^2], shape (p, p), symmetric positive definite (P1)."""

    def coriolis(self, q: Vector, dq: Vector) -> np.ndarray:
        """Coriolis and centrifugal matrix C(q, dq) [kg m^2/s], shape (p, p), with dM/dt - 2C skew (P3)."""

    def gravity(self, q: Vector) -> np.ndarray:
        """Potential forces g(q) [N m], shape (p,)."""

    def forward_dynamics(self, q: Sequence[float], dq: Sequence[float], u: Sequence[float]) -> tuple[float, ...]:
        """ddq [rad/s^2] under generalised force u = tau - zeta [N m], shape (p,)."""

    def link_points(self, q: Vector) -> list[tuple[float, float, float]]:
        """The arm as a polyline [m] in its base frame, base first, tool last (the markers)."""

    def bounds(self) -> ModelBounds:
        """k_m, k_M, k_C, k_g of this model, and how they were found."""

    def friction_bound(self) -> float:
        """sup ||friction|| [N m] the plant adds to the disturbance (0 for none)."""

    def describe(self) -> str:
        """The model in a few words, for the command line."""
