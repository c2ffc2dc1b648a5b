"""The paper's agent: the planar two-link arm of Table I, in closed form (no ROS)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from el_core.models.base import GRAVITY, ModelBounds, ModelError, Vector

TWO_LINK_JOINTS = ("joint1", "joint2")


@dataclass(frozen=True)
class TwoLinkArm:
    """Planar two-link arm of Spong, Hutchinson and Vidyasagar (2006), pp. 259-262.

    Parameters are Table I's columns: link masses ``m1, m2`` [kg], link lengths ``l1, l2`` [m],
    distances to the centres of mass ``lc1, lc2`` [m], link inertias ``I1, I2`` [kg m^2].
    ``l2`` does not enter the dynamics (only the tip position), but it is part of the arm.
    """

    m1: float
    m2: float
    l1: float
    l2: float
    lc1: float
    lc2: float
    I1: float
    I2: float
    g: float = GRAVITY
    # Constant groups of M, C and g, computed once in __post_init__: the step loop is the hot path.
    _a: float = field(init=False, repr=False, compare=False, default=0.0)
    _b: float = field(init=False, repr=False, compare=False, default=0.0)
    _d: float = field(init=False, repr=False, compare=False, default=0.0)
    _g1: float = field(init=False, repr=False, compare=False, default=0.0)
    _g2: float = field(init=False, repr=False, compare=False, default=0.0)
    _bounds: ModelBounds | None = field(init=False, repr=False, compare=False, default=None)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return TWO_LINK_JOINTS

    @property
    def dof(self) -> int:
        """Number of joints p."""
        return 2

    @property
    def reach(self) -> float:
        """l1 + l2 [m]."""
        return self.l1 + self.l2

    def __post_init__(self) -> None:
        for name in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ModelError(f"arm parameter {name} must be a positive finite number, got {value!r}")
        if not math.isfinite(self.g) or self.g < 0:
            raise ModelError(f"gravity must be finite and non-negative, got {self.g!r}")
        object.__setattr__(self, "_a", self.m1 * self.lc1 ** 2 + self.m2 * (self.l1 ** 2 + self.lc2 ** 2)
                           + self.I1 + self.I2)
        object.__setattr__(self, "_b", self.m2 * self.l1 * self.lc2)
        object.__setattr__(self, "_d", self.m2 * self.lc2 ** 2 + self.I2)
        object.__setattr__(self, "_g1", (self.m1 * self.lc1 + self.m2 * self.l1) * self.g)
        object.__setattr__(self, "_g2", self.m2 * self.lc2 * self.g)

    @classmethod
    def from_mapping(cls, params: dict, g: float = GRAVITY) -> TwoLinkArm:
        """Build from a mapping with Table I's keys (``m1 ... I2``)."""
        keys = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2")
        m1, m2, l1, l2, lc1, lc2, i1, i2 = (float(params[k]) for k in keys)
        return cls(m1, m2, l1, l2, lc1, lc2, i1, i2, g=g)

    @property
    def constant_groups(self) -> tuple[float, float, float, float, float]:
        """(a, b, d, g1, g2): M = [[a + 2 b cos q2, d + b cos q2], [d + b cos q2, d]],
        C = -b sin q2 K(dq), g = [g1 cos q1 + g2 cos(q1 + q2), g2 cos(q1 + q2)] (SI units)."""
        return self._a, self._b, self._d, self._g1, self._g2

    def mass_matrix(self, q: Vector) -> np.ndarray:
        """M(q) [kg m^2], shape (2, 2)."""
        c2 = math.cos(q[1])
        m12 = self._d + self._b * c2
        return np.array([[self._a + 2.0 * self._b * c2, m12], [m12, self._d]])

    def coriolis(self, q: Vector, dq: Vector) -> np.ndarray:
        """C(q, dq) [kg m^2/s], shape (2, 2): ``[[h dq2, h (dq1 + dq2)], [-h dq1, 0]]``, h = -m2 l1 lc2 sin q2."""
        h = -self._b * math.sin(q[1])
        return np.array([[h * dq[1], h * (dq[0] + dq[1])], [-h * dq[0], 0.0]])

    def gravity(self, q: Vector) -> np.ndarray:
        """g(q) [N m], shape (2,)."""
        c12 = math.cos(q[0] + q[1])
        return np.array([self._g1 * math.cos(q[0]) + self._g2 * c12, self._g2 * c12])

    def energy(self, q: Vector, dq: Vector) -> float:
        """Kinetic plus potential energy [J], potential zero at q = 0 (links horizontal)."""
        dq_arr = np.asarray(dq, dtype=float)
        kinetic = 0.5 * dq_arr @ self.mass_matrix(q) @ dq_arr
        potential = self._g1 * math.sin(q[0]) + self._g2 * math.sin(q[0] + q[1])
        return float(kinetic + potential)

    def acceleration(self, q1: float, q2: float, dq1: float, dq2: float,
                     u1: float, u2: float) -> tuple[float, float]:
        """ddq [rad/s^2] from ``M ddq = u - C dq - g``, u = tau - zeta [N m], in plain floats.

        Scalar arithmetic, not numpy: on 2-vectors numpy's per-call overhead is ten times the work.
        """
        c2 = math.cos(q2)
        h = -self._b * math.sin(q2)
        c12 = math.cos(q1 + q2)
        m11 = self._a + 2.0 * self._b * c2
        m12 = self._d + self._b * c2
        m22 = self._d
        r1 = u1 - h * (dq2 * dq1 + (dq1 + dq2) * dq2) - (self._g1 * math.cos(q1) + self._g2 * c12)
        r2 = u2 + h * dq1 * dq1 - self._g2 * c12
        det = m11 * m22 - m12 * m12
        return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    def forward_dynamics(self, q, dq, u) -> tuple[float, float]:
        """:meth:`acceleration` on sequences."""
        return self.acceleration(q[0], q[1], dq[0], dq[1], u[0], u[1])

    def link_points(self, q: Vector) -> list[tuple[float, float, float]]:
        """Base, elbow, tip [m] in the arm's plane z = 0 (:func:`arm_points`)."""
        return [(x, y, 0.0) for x, y in arm_points(self, q)]

    def bounds(self) -> ModelBounds:
        """The exact constants of this arm (see the three searches below), computed once: the
        searches take a quarter of a second, and the gain tool and every run's claims ask."""
        bounds = self._bounds
        if bounds is None:
            k_m, k_big_m = self.inertia_eigen_bounds()
            bounds = ModelBounds(k_m, k_big_m, self.coriolis_bound(), self.gravity_bound(), "closed form of the "
                                 "two-link arm (inertia_eigen_bounds, coriolis_bound, gravity_bound)")
            object.__setattr__(self, "_bounds", bounds)
        return bounds

    def describe(self) -> str:
        """The model in a few words, for the command line."""
        return "two-link arm (Table I)"

    def friction_bound(self) -> float:
        return 0.0

    def inertia_eigen_bounds(self, samples: int = 3601) -> tuple[float, float]:
        """k_m, k_M of P2 for this arm: smallest and largest eigenvalue of M(q) over q [kg m^2].

        The search: M depends on q2 only, and affinely on c = cos q2, M = A + c B. The smallest
        eigenvalue of an affine symmetric family is concave in c (a minimum of linear functions,
        Rayleigh), the largest is convex, so over c in [-1, 1] both extremes sit at c = +-1, that
        is q2 = 0 or pi. The grid of ``samples`` points of q2 in [0, pi] (cos covers its whole
        range there) includes both ends, so its extremes are exact, not approximations; the inner
        points are kept as a check of that argument (tests/test_dynamics.py compares them).
        """
        lo, hi = math.inf, -math.inf
        for q2 in np.linspace(0.0, math.pi, samples):
            eig = np.linalg.eigvalsh(self.mass_matrix((0.0, q2)))
            lo, hi = min(lo, eig[0]), max(hi, eig[-1])
        return float(lo), float(hi)

    def coriolis_bound(self, samples: int = 3601) -> float:
        """k_C of P4 for this arm: an upper bound of sup ||C(q, dq)||_2 / ||dq||_2 [kg m^2].

        ``C = h K(dq)`` with ``K(u) = [[u2, u1 + u2], [-u1, 0]]`` linear in u and |h| <= m2 l1 lc2
        (sin q2 = +-1 reaches it). So k_C = m2 l1 lc2 max over unit u of ||K(u)||_2, searched on
        ``samples`` directions theta in [0, pi] (K(-u) = -K(u)). The grid's maximum is made a
        certified bound by adding the largest change between grid points: theta -> ||K(u(theta))||
        is Lipschitz with constant ||K||_F / ||u|| <= sqrt(3), hence + sqrt(3) dtheta / 2.
        """
        thetas = np.linspace(0.0, math.pi, samples)
        best = 0.0
        for th in thetas:
            u1, u2 = math.cos(th), math.sin(th)
            best = max(best, float(np.linalg.norm(np.array([[u2, u1 + u2], [-u1, 0.0]]), 2)))
        step = math.pi / (samples - 1)
        return self._b * (best + math.sqrt(3.0) * step / 2.0)

    def gravity_bound(self) -> float:
        """k_g of P4 for this arm: sup ||g(q)||_2 [N m].

        ||g||^2 = (G1 cos q1 + G2 cos(q1 + q2))^2 + (G2 cos(q1 + q2))^2 <= (G1 + G2)^2 + G2^2 with
        G1 = (m1 lc1 + m2 l1) g and G2 = m2 lc2 g, and q = 0 attains it: the bound is the supremum.
        """
        return math.hypot(self._g1 + self._g2, self._g2)


def arm_points(arm: TwoLinkArm, q: Vector,
               base: tuple[float, float] = (0.0, 0.0)) -> list[tuple[float, float]]:
    """The planar arm as a polyline [m]: base, elbow, tip for joint angles q [rad] (q1 from the
    x axis, q2 relative to link 1; gravity along -y, as in the dynamics above)."""
    x0, y0 = base
    x1, y1 = x0 + arm.l1 * math.cos(q[0]), y0 + arm.l1 * math.sin(q[0])
    return [(x0, y0), (x1, y1), (x1 + arm.l2 * math.cos(q[0] + q[1]), y1 + arm.l2 * math.sin(q[0] + q[1]))]


def two_link_urdf(arm: TwoLinkArm, name: str) -> str:
    """The URDF of this arm, for any URDF consumer (pinocchio, RViz): the same dynamics in the
    x-z plane with gravity along -z (URDF's convention), both joints turning about -y so that
    q1 is measured from x toward z as it is here from x toward y. Link inertias are ``I1``,
    ``I2`` about the joint axis (the other two axes get the same value: they never enter).
    The tip is a massless frame ``tool`` at l2 on link 2."""

    def inertial(mass: float, lc: float, inertia: float) -> str:
        return (f'    <inertial>\n      <origin xyz="{lc!r} 0 0" rpy="0 0 0"/>\n      <mass value="{mass!r}"/>\n'
                f'      <inertia ixx="{inertia!r}" ixy="0" ixz="0" iyy="{inertia!r}" iyz="0" izz="{inertia!r}"/>\n'
                '    </inertial>\n')

    def joint(jname: str, parent: str, child: str, x: float) -> str:
        return (f'  <joint name="{jname}" type="revolute">\n    <parent link="{parent}"/>\n'
                f'    <child link="{child}"/>\n'
                f'    <origin xyz="{x!r} 0 0" rpy="0 0 0"/>\n    <axis xyz="0 -1 0"/>\n'
                '    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="1000" velocity="100"/>\n'
                '  </joint>\n')

    return (f'<?xml version="1.0"?>\n<!-- {name}: the planar two-link arm m1={arm.m1!r} m2={arm.m2!r} l1={arm.l1!r} '
            f'l2={arm.l2!r} lc1={arm.lc1!r} lc2={arm.lc2!r} I1={arm.I1!r} I2={arm.I2!r} '
            '(el_core.models.two_link.two_link_urdf) -->\n'
            f'<robot name="{name}">\n  <link name="base"/>\n'
            + joint("joint1", "base", "link1", 0.0)
            + '  <link name="link1">\n' + inertial(arm.m1, arm.lc1, arm.I1) + '  </link>\n'
            + joint("joint2", "link1", "link2", arm.l1)
            + '  <link name="link2">\n' + inertial(arm.m2, arm.lc2, arm.I2) + '  </link>\n'
            + f'  <joint name="tool_joint" type="fixed">\n    <parent link="link2"/>\n    <child link="tool"/>\n'
              f'    <origin xyz="{arm.l2!r} 0 0" rpy="0 0 0"/>\n  </joint>\n  <link name="tool"/>\n</robot>\n')
