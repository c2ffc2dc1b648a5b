"""The Euler-Lagrange agent model (eq:euler_lagrange_general_agent): the interface every plant
model implements, free of ROS.

An agent obeys ``M(q) ddq + C(q, dq) dq + g(q) + zeta(t) = tau``. The controller never sees
any of these terms: only the simulated plant of each agent does, which is why they live
apart from :mod:`el_core.controller`.
"""
from __future__ import annotations

from typing import Protocol, Sequence, Union

import numpy as np

GRAVITY = 9.81
"""Gravitational acceleration [m/s^2] of the reference experiment (docs/experiment.md)."""


Vector = Union[Sequence[float], np.ndarray]
"""A joint-space vector: shape (p,), a sequence of floats or an array."""


class ModelError(ValueError):
    """A model's parameters cannot describe a physical agent."""


class EulerLagrangeModel(Protocol):
    """What a plant must provide; arrays have shape (p,) or (p, p)."""

    @property
    def dof(self) -> int:
        """Number of joints p."""

    def mass_matrix(self, q: Vector) -> np.ndarray:
        """Inertia matrix M(q) [kg m^2], shape (p, p), symmetric positive definite (P1)."""

    def coriolis(self, q: Vector, dq: Vector) -> np.ndarray:
        """Coriolis and centrifugal matrix C(q, dq) [kg m^2/s], shape (p, p), with dM/dt - 2C skew (P3)."""

    def gravity(self, q: Vector) -> np.ndarray:
        """Potential forces g(q) [N m], shape (p,)."""

    def acceleration(self, q1: float, q2: float, dq1: float, dq2: float,
                     u1: float, u2: float) -> tuple[float, float]:
        """ddq [rad/s^2] under generalised force u = tau - zeta [N m]."""
