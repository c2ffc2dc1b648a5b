"""The Euler-Lagrange agent model (eq:euler_lagrange_general_agent): the interface every plant
model implements, free of ROS.

An agent obeys ``M(q) ddq + C(q, dq) dq + g(q) + zeta(t) = tau``. The controller never sees
any of these terms: only the simulated plant of each agent does, which is why they live
apart from :mod:`el_core.controller`.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np

GRAVITY = 9.81
"""Gravitational acceleration [m/s^2] of the reference experiment (docs/experiment.md)."""


class ModelError(ValueError):
    """A model's parameters cannot describe a physical agent."""


class EulerLagrangeModel(Protocol):
    """What a plant must provide; arrays have shape (p,) or (p, p)."""

    dof: int

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Inertia matrix M(q) [kg m^2], shape (p, p), symmetric positive definite (P1)."""

    def coriolis(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Coriolis and centrifugal matrix C(q, dq) [kg m^2/s], shape (p, p), with dM/dt - 2C skew (P3)."""

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """Potential forces g(q) [N m], shape (p,)."""

    def acceleration(self, q1: float, q2: float, dq1: float, dq2: float,
                     u1: float, u2: float) -> tuple[float, float]:
        """ddq [rad/s^2] under generalised force u = tau - zeta [N m]."""
