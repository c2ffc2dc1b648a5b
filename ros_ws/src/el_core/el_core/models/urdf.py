"""Any serial robot described by a URDF, through pinocchio: M(q), C(q, dq), g(q), the articulated-
body algorithm for the plant and forward kinematics for the pictures (no ROS).

pinocchio is imported when the first such model is built, so a run of the analytic arms never
loads it. The model may carry perturbations the controller is never told of (a payload at the
tool, scaled link masses, joint friction): they change the plant, and so the bounds the gain
tool derives from it, and nothing else.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from el_core.models.base import GRAVITY, ModelBounds, ModelError, Vector

MAX_URDF_BYTES = 4 << 20
"""A URDF larger than this is refused before it is parsed (real arms' files are under 100 kB)."""
MAX_JOINTS = 64
BOUND_SAMPLES = 1024
"""Random configurations the bounds search starts from (see :meth:`UrdfModel.bounds`)."""
BOUND_MARGIN = 1.05
"""Safety factor on each sampled and refined extreme (k_M, k_C, k_g multiplied, k_m divided)."""


@dataclass(frozen=True)
class Perturbation:
    """What the simulated plant has that its URDF does not say, and the controller never knows.

    ``payload_kg`` [kg], a point mass at ``payload_xyz`` [m] in the tool frame (the URDF's last
    frame on the last joint); ``link_mass_scale`` [-] multiplies every link's mass and rotational
    inertia; ``viscous`` [N m s/rad] and ``coulomb`` [N m], one entry per joint (or none),
    oppose the joint velocity: u - viscous dq - coulomb sgn(dq).
    """

    payload_kg: float = 0.0
    payload_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    link_mass_scale: float = 1.0
    viscous: tuple[float, ...] = ()
    coulomb: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.payload_kg) and self.payload_kg >= 0):
            raise ModelError(f"payload mass must be finite and non-negative, got {self.payload_kg!r}")
        if not (math.isfinite(self.link_mass_scale) and self.link_mass_scale > 0):
            raise ModelError(f"link mass scale must be positive and finite, got {self.link_mass_scale!r}")
        for name in ("viscous", "coulomb"):
            if not all(math.isfinite(x) and x >= 0 for x in getattr(self, name)):
                raise ModelError(f"{name} friction must be finite and non-negative, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class UrdfSpec:
    """A URDF model as a scenario or a node's parameters name it: the file (absolute path), the
    joints held fixed at zero (a hand's fingers), the perturbations, gravity [m/s^2] along -z,
    ``robot``, the registry name it came from ("" for a user's file; information only), and
    ``armature`` [kg m^2], the motors' reflected rotor inertia that a URDF leaves out, added to
    M's diagonal (one entry: every joint; none: zero)."""

    urdf: str
    locked_joints: tuple[str, ...] = ()
    perturbation: Perturbation = Perturbation()
    gravity: float = GRAVITY
    robot: str = ""
    armature: tuple[float, ...] = ()


@dataclass(frozen=True)
class TreeJoint:
    """One joint of the plant's kinematic tree, in numbers only: what the compiled plant step
    (el_core.native) integrates.

    ``parent``: the parent joint's index in the tree (-1: the base); ``prismatic``: slides along
    ``axis`` instead of turning about it; ``rotation`` (row-major, shape (9,)) and ``translation``
    [m]: the joint frame in its parent's at q = 0; ``mass`` [kg], ``com`` [m] and ``inertia``
    [kg m^2] (about the centre of mass, row-major (9,)): the body the joint carries, in the joint
    frame; ``armature`` [kg m^2]: the reflected rotor inertia on the joint."""

    parent: int
    prismatic: bool
    axis: tuple[float, ...]
    rotation: tuple[float, ...]
    translation: tuple[float, ...]
    mass: float
    com: tuple[float, ...]
    inertia: tuple[float, ...]
    armature: float


_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
_PRISMATIC = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}


def _tree_joint(model: Any, j: int) -> TreeJoint | None:
    joint = model.joints[j]
    kind = joint.shortname()
    if kind not in _REVOLUTE | _PRISMATIC:
        return None
    inner = joint.extract()
    axis = inner.axis if hasattr(inner, "axis") else inner.getMotionAxis()
    placement, body = model.jointPlacements[j], model.inertias[j]

    def floats(a: Any) -> tuple[float, ...]:
        return tuple(float(x) for x in np.asarray(a, dtype=float).ravel())

    return TreeJoint(int(model.parents[j]) - 1, kind in _PRISMATIC, floats(axis), floats(placement.rotation),
                     floats(placement.translation), float(body.mass), floats(body.lever), floats(body.inertia),
                     float(model.armature[joint.idx_v]))


def _import_pinocchio() -> Any:
    try:
        import pinocchio
    except ImportError as exc:  # pragma: no cover - requirements.txt installs it
        raise ModelError(f"URDF models need pinocchio (the 'pin' package): {exc}") from exc
    return pinocchio


def _read_model(pin: Any, path: Path) -> Any:
    if not path.is_file():
        raise ModelError(f"{path}: no such URDF file")
    size = path.stat().st_size
    if size > MAX_URDF_BYTES:
        raise ModelError(f"{path}: {size} bytes; a URDF may have at most {MAX_URDF_BYTES}")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"{path}: cannot be read as UTF-8 text ({exc})") from exc
    if "<robot" not in text:
        raise ModelError(f"{path}: not a URDF (no <robot> element)")
    try:
        return pin.buildModelFromXML(text)
    except (ValueError, RuntimeError) as exc:
        raise ModelError(f"{path}: not a valid URDF ({str(exc).strip().splitlines()[0]})") from exc


def _lock(pin: Any, model: Any, names: Sequence[str], path: Path) -> Any:
    if not names:
        return model
    ids = []
    for name in names:
        if not model.existJointName(name):
            raise ModelError(f"{path}: locked joint {name!r} is not one of its joints")
        ids.append(model.getJointId(name))
    return pin.buildReducedModel(model, ids, pin.neutral(model))


def _check_joints(model: Any, path: Path) -> None:
    if model.njoints - 1 == 0:
        raise ModelError(f"{path}: the robot has no moving joint")
    if model.njoints - 1 > MAX_JOINTS:
        raise ModelError(f"{path}: {model.njoints - 1} joints; at most {MAX_JOINTS}")
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.nq != 1 or joint.nv != 1:
            raise ModelError(f"{path}: joint {model.names[j]!r} is a {joint.shortname()} ({joint.nq} coordinates, "
                             f"{joint.nv} velocities); the plant integrates revolute and prismatic joints with "
                             "limits only (a continuous joint: give it <limit> and type revolute)")
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        eig = np.linalg.eigvalsh(np.asarray(inertia.inertia))
        if not (inertia.mass > 0 and math.isfinite(inertia.mass)) or eig[0] < 0:
            raise ModelError(f"{path}: the body of joint {model.names[j]!r} has mass {inertia.mass:g} kg and "
                             f"rotational inertia eigenvalues {eig.min():g}..{eig.max():g} kg m^2: zero or negative "
                             "inertia")


def _tool_frame(model: Any) -> int:
    """The last frame carried by the last joint: the tool (tool0, ee_link, a hand's link)."""
    last = model.njoints - 1
    frames = [f for f in range(model.nframes) if model.frames[f].parentJoint == last]
    return frames[-1]


def _armature(values: tuple[float, ...], nv: int, path: Path) -> np.ndarray:
    if not all(math.isfinite(x) and x >= 0 for x in values):
        raise ModelError(f"{path}: armature must be finite and non-negative, got {values!r}")
    if len(values) not in (0, 1, nv):
        raise ModelError(f"{path}: armature has {len(values)} entries for {nv} joints (give 1 or {nv})")
    return np.full(nv, values[0]) if len(values) == 1 else np.array(values or (0.0,) * nv, dtype=float)


def _perturb(pin: Any, model: Any, p: Perturbation, tool: int) -> None:
    if p.link_mass_scale != 1.0:
        for j in range(1, model.njoints):
            body = model.inertias[j]
            model.inertias[j] = pin.Inertia(body.mass * p.link_mass_scale, body.lever,
                                            body.inertia * p.link_mass_scale)
    if p.payload_kg > 0:
        frame = model.frames[tool]
        at = frame.placement.act(np.asarray(p.payload_xyz, dtype=float))
        model.inertias[frame.parentJoint] += pin.Inertia(p.payload_kg, at, np.zeros((3, 3)))


class UrdfModel:
    """The EulerLagrangeModel of a URDF (see :mod:`el_core.models.base`), built by pinocchio.

    Parameters
    ----------
    spec : UrdfSpec
        File, locked joints, perturbations, gravity.

    Raises
    ------
    ModelError
        Naming the file and why: missing, unparsable, a joint kind the plant cannot integrate,
        zero or negative inertia, a bad perturbation.
    """

    def __init__(self, spec: UrdfSpec) -> None:
        pin = _import_pinocchio()
        path = Path(spec.urdf)
        model = _lock(pin, _read_model(pin, path), spec.locked_joints, path)
        _check_joints(model, path)
        self._tool = _tool_frame(model)
        _perturb(pin, model, spec.perturbation, self._tool)
        model.armature = _armature(spec.armature, model.nv, path)
        model.gravity.linear = np.array([0.0, 0.0, -spec.gravity])
        self.spec = spec
        self._pin, self._model, self._data = pin, model, model.createData()
        self.joint_names = tuple(model.names[j] for j in range(1, model.njoints))
        p = len(self.joint_names)
        for name, values in (("viscous", spec.perturbation.viscous), ("coulomb", spec.perturbation.coulomb)):
            if values and len(values) != p:
                raise ModelError(f"{path}: {name} friction has {len(values)} entries for {p} joints")
        self._viscous = tuple(spec.perturbation.viscous) or (0.0,) * p
        self._coulomb = tuple(spec.perturbation.coulomb) or (0.0,) * p
        self._friction = any(self._viscous) or any(self._coulomb)
        self._bounds: ModelBounds | None = None
        eig = np.linalg.eigvalsh(self.mass_matrix(np.zeros(p)))
        if not eig[0] > 0:
            raise ModelError(f"{path}: M(0) has eigenvalue {eig[0]:g} kg m^2; zero or negative inertia")

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    @property
    def g(self) -> float:
        return self.spec.gravity

    def _arrays(self, q: Vector, dq: Vector | None = None) -> tuple[np.ndarray, np.ndarray]:
        qa = np.asarray(q, dtype=float)
        return qa, (np.zeros(self.dof) if dq is None else np.asarray(dq, dtype=float))

    def mass_matrix(self, q: Vector) -> np.ndarray:
        """M(q) [kg m^2], shape (p, p), both triangles filled."""
        m = np.array(self._pin.crba(self._model, self._data, self._arrays(q)[0]))
        return np.triu(m) + np.triu(m, 1).T

    def coriolis(self, q: Vector, dq: Vector) -> np.ndarray:
        """C(q, dq) [kg m^2/s], shape (p, p): pinocchio's, for which dM/dt - 2C is skew (P3)."""
        return np.array(self._pin.computeCoriolisMatrix(self._model, self._data, *self._arrays(q, dq)))

    def inverse_dynamics(self, q: Vector, dq: Vector, ddq: Vector) -> np.ndarray:
        """M(q) ddq + C(q, dq) dq + g(q) [N m], shape (p,) (pinocchio's RNEA; no friction)."""
        return np.array(self._pin.rnea(self._model, self._data, *self._arrays(q, dq), np.asarray(ddq, dtype=float)))

    def inertial_parameters(self) -> np.ndarray:
        """The links' inertial parameters theta, shape (10 n,) for n moving bodies: per body its
        mass [kg], first moments m c [kg m] and inertia about the joint frame [kg m^2], in
        pinocchio's order, so that M(q) a + C(q, v) v + g(q) = Y(q, v, a) theta + armature a."""
        model = self._model
        return np.concatenate([np.asarray(model.inertias[j].toDynamicParameters()) for j in range(1, model.njoints)])

    def slotine_li_regressor(self, q: Vector, dq: Vector, v_r: Vector, a_r: Vector) -> np.ndarray:
        """Y with Y theta + armature a_r = M(q) a_r + C(q, dq) v_r + g(q), shape (p, 10 n).

        pinocchio's regressor Y(q, v, a) holds C(q, v) v only; with Christoffel symbols C(q, x) y
        is symmetric bilinear in (x, y), so by polarisation C(q, dq) v_r = (h(dq + v_r) - h(dq - v_r)) / 4
        for h(v) = C(q, v) v, in which gravity cancels."""
        pin, model, data = self._pin, self._model, self._data
        qa, x = self._arrays(q, dq)
        y = np.asarray(v_r, dtype=float)
        zero = np.zeros(model.nv)
        plus = pin.computeJointTorqueRegressor(model, data, qa, x + y, zero).copy()
        minus = pin.computeJointTorqueRegressor(model, data, qa, x - y, zero).copy()
        inertial = pin.computeJointTorqueRegressor(model, data, qa, zero, np.asarray(a_r, dtype=float))
        return inertial + 0.25 * (plus - minus)

    @property
    def armature(self) -> np.ndarray:
        """The joints' reflected rotor inertia [kg m^2], shape (p,)."""
        return np.array(self._model.armature)

    def gravity(self, q: Vector) -> np.ndarray:
        """g(q) [N m], shape (p,)."""
        return np.array(self._pin.computeGeneralizedGravity(self._model, self._data, self._arrays(q)[0]))

    def friction(self, dq: Vector) -> tuple[float, ...]:
        """The joint friction torque [N m] that opposes dq: viscous dq + coulomb sgn(dq)."""
        return tuple(v * x + c * (1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0))
                     for v, c, x in zip(self._viscous, self._coulomb, dq))

    def dynamics_parts(self) -> tuple[Any, Any, Any, tuple[float, ...] | None, tuple[float, ...] | None]:
        """pinocchio's ``aba`` with this model's model and data, and the viscous and Coulomb
        friction coefficients (None without friction): what a fused period step
        (el_core.follower.urdf_substeps) calls :meth:`forward_dynamics`'s operations with."""
        if self._friction:
            return self._pin.aba, self._model, self._data, self._viscous, self._coulomb
        return self._pin.aba, self._model, self._data, None, None

    def tree(self) -> tuple[tuple[TreeJoint, ...], tuple[float, float, float]] | None:
        """The plant's joints as :class:`TreeJoint` (in q's order) and gravity [m/s^2] as a
        vector in the base frame; None when a joint is of a kind the compiled step does not know
        (only revolute and prismatic joints are)."""
        model = self._model
        joints = [_tree_joint(model, j) for j in range(1, model.njoints)]
        if any(j is None for j in joints) or [model.joints[j].idx_v for j in range(1, model.njoints)] != list(
                range(self.dof)):
            return None
        gravity = tuple(float(x) for x in model.gravity.linear)
        return tuple(j for j in joints if j is not None), (gravity[0], gravity[1], gravity[2])

    def forward_dynamics(self, q: Sequence[float], dq: Sequence[float], u: Sequence[float]) -> tuple[float, ...]:
        """ddq [rad/s^2] of M ddq = u - friction(dq) - C dq - g (ABA), u = tau - zeta [N m]."""
        if self._friction:
            u = [a - f for a, f in zip(u, self.friction(dq))]
        return tuple(self._pin.aba(self._model, self._data, np.asarray(q, dtype=float),
                                   np.asarray(dq, dtype=float), np.asarray(u, dtype=float)).tolist())

    def link_points(self, q: Vector) -> list[tuple[float, float, float]]:
        """The arm as a polyline [m] in its base frame: every joint's origin, then the tool."""
        pin, model, data = self._pin, self._model, self._data
        pin.forwardKinematics(model, data, self._arrays(q)[0])
        pin.updateFramePlacement(model, data, self._tool)
        points = [tuple(data.oMi[j].translation.tolist()) for j in range(1, model.njoints)]
        points.append(tuple(data.oMf[self._tool].translation.tolist()))
        return [(0.0, 0.0, 0.0), *points]

    @property
    def reach(self) -> float:
        """An upper bound of the tool's distance from the base [m]: the sum of the joints' offsets."""
        total = sum(float(np.linalg.norm(self._model.jointPlacements[j].translation))
                    for j in range(1, self._model.njoints))
        return total + float(np.linalg.norm(self._model.frames[self._tool].placement.translation))

    def coordinate_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Where the bounds are searched: a whole turn [-pi, pi] for a revolute joint (the plant
        enforces no limit, and M, C, g repeat every turn), the URDF's limits for a prismatic one."""
        lo, hi = np.full(self.dof, -math.pi), np.full(self.dof, math.pi)
        for k, j in enumerate(range(1, self._model.njoints)):
            if self._model.joints[j].shortname().startswith("JointModelP"):   # P, PX, PY, PZ, PrismaticUnaligned
                lo[k] = self._model.lowerPositionLimit[k]
                hi[k] = self._model.upperPositionLimit[k]
        return lo, hi

    def bounds(self) -> ModelBounds:
        """k_m, k_M (P2), k_C (P4) and k_g of this model over :meth:`coordinate_box`.

        ``BOUND_SAMPLES`` seeded random configurations, then a coordinate search (every joint
        over 17 values, twice) from the 8 most extreme of each quantity, then the
        ``BOUND_MARGIN`` safety factor. k_C bounds sup ||C(q, dq)|| / ||dq|| by
        sqrt(sum_k ||C(q, e_k)||_2^2), which C's linearity in dq and Cauchy-Schwarz make an upper
        bound at each q. Friction is not in these (it enters k_zeta, see :meth:`friction_bound`).
        Computed once per model.
        """
        if self._bounds is None:
            self._bounds = _cached_bounds(self)
        return self._bounds

    def _search_bounds(self) -> ModelBounds:
        lo, hi = self.coordinate_box()
        rng = np.random.default_rng(20260217)
        qs = lo + (hi - lo) * rng.random((BOUND_SAMPLES, self.dof))
        qs = np.vstack([np.zeros(self.dof), qs])
        quantities = {"k_m": lambda q: -np.linalg.eigvalsh(self.mass_matrix(q))[0],
                      "k_M": lambda q: np.linalg.eigvalsh(self.mass_matrix(q))[-1],
                      "k_C": self._coriolis_gain, "k_g": lambda q: float(np.linalg.norm(self.gravity(q)))}
        best = {name: _search(f, qs, lo, hi) for name, f in quantities.items()}
        return ModelBounds(k_m=-best["k_m"] / BOUND_MARGIN, k_M=best["k_M"] * BOUND_MARGIN,
                           k_C=best["k_C"] * BOUND_MARGIN, k_g=best["k_g"] * BOUND_MARGIN,
                           how=f"sampled at {BOUND_SAMPLES + 1} configurations over a whole turn of each joint, "
                               f"refined by coordinate search, times {BOUND_MARGIN} (k_m divided)")

    def _coriolis_gain(self, q: np.ndarray) -> float:
        eye = np.eye(self.dof)
        return math.sqrt(sum(float(np.linalg.norm(self.coriolis(q, eye[k]), 2)) ** 2 for k in range(self.dof)))

    def effort_limits(self) -> tuple[float, ...]:
        """Each joint's effort rating [N m], the URDF's ``<limit effort>``; ModelError when one
        is missing or not positive (a scenario then gives ``effort_limit`` or ``limits: none``)."""
        limits = tuple(float(x) for x in self._model.effortLimit)
        bad = [n for n, x in zip(self.joint_names, limits) if not (math.isfinite(x) and x > 0)]
        if bad:
            raise ModelError(f"{self.spec.urdf}: joints {', '.join(bad)} have no positive <limit effort>; give "
                             "effort_limit, or limits: none")
        return limits

    def position_limits(self) -> tuple[tuple[float, float], ...]:
        """Each joint's range [rad] or [m], the URDF's ``<limit lower upper>`` ((-inf, inf) where
        none): a MuJoCo plant keeps its joints inside them; pinocchio's ABA ignores them."""
        lows, highs = self._model.lowerPositionLimit, self._model.upperPositionLimit
        return tuple((float(lo), float(hi)) if math.isfinite(lo) and math.isfinite(hi) and lo < hi
                     else (-math.inf, math.inf) for lo, hi in zip(lows, highs))

    def velocity_limits(self) -> tuple[float, ...]:
        """Each joint's velocity rating [rad/s], the URDF's ``<limit velocity>`` (inf where none)."""
        return tuple(float(x) if math.isfinite(x) and x > 0 else math.inf for x in self._model.velocityLimit)

    def friction_bound(self) -> float:
        """sup ||friction(dq)||_2 [N m] for |dq_k| within the URDF's velocity limits."""
        v = np.asarray(self._model.velocityLimit, dtype=float)
        return float(np.linalg.norm(np.asarray(self._viscous) * v + np.asarray(self._coulomb)))

    def __repr__(self) -> str:
        return f"UrdfModel({self.spec.robot or self.spec.urdf!r}, {self.dof} joints)"

    def describe(self) -> str:
        """The model in a few words: robot or file, and what the controller is not told."""
        spec, p = self.spec, self.spec.perturbation
        parts = [spec.robot or Path(spec.urdf).name]
        if p.payload_kg:
            parts.append(f"+{p.payload_kg:g} kg payload")
        if p.link_mass_scale != 1.0:
            parts.append(f"links x{p.link_mass_scale:g}")
        if p.viscous or p.coulomb:
            parts.append("friction")
        return " ".join(parts)


BOUNDS_VERSION = 1
"""Part of the bounds cache's key: raised when the search changes."""


def _cache_file(model: UrdfModel) -> Path:
    """Where the bounds of this model are kept: keyed by the URDF's bytes, the spec and the
    search's settings, under $XDG_CACHE_HOME (or ~/.cache)/el-network/bounds."""
    key = hashlib.sha256()
    key.update(Path(model.spec.urdf).read_bytes())
    key.update(repr((model.spec.locked_joints, model.spec.perturbation, model.spec.gravity, model.spec.armature,
                     BOUND_SAMPLES, BOUND_MARGIN, BOUNDS_VERSION)).encode())
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return root / "el-network" / "bounds" / f"{key.hexdigest()[:32]}.json"


def _cached_bounds(model: UrdfModel) -> ModelBounds:
    """The model's bounds from the cache, else searched (a second or so) and kept there: every
    run's claims and every gain design ask for them. A cache that cannot be read or written is
    passed over."""
    path = _cache_file(model)
    try:
        doc = json.loads(path.read_text())
        return ModelBounds(**{k: doc[k] for k in ("k_m", "k_M", "k_C", "k_g", "how")})
    except (OSError, ValueError, KeyError, TypeError):
        pass
    bounds = model._search_bounds()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(dataclasses.asdict(bounds)))
        tmp.replace(path)
    except OSError:
        pass
    return bounds


def _search(f, qs: np.ndarray, lo: np.ndarray, hi: np.ndarray, starts: int = 8, sweeps: int = 2) -> float:
    """max f over the box: the best of the samples ``qs``, raised by coordinate search from the
    ``starts`` best of them."""
    values = np.array([f(q) for q in qs])
    best = float(values.max())
    for i in np.argsort(values)[-starts:]:
        q = qs[i].copy()
        value = values[i]
        for _ in range(sweeps):
            for k in range(len(q)):
                grid = np.linspace(lo[k], hi[k], 17)
                trial = np.repeat(q[None, :], len(grid), axis=0)
                trial[:, k] = grid
                vals = [f(t) for t in trial]
                j = int(np.argmax(vals))
                if vals[j] > value:
                    q, value = trial[j], vals[j]
        best = max(best, float(value))
    return best


@functools.lru_cache(maxsize=64)
def build_model(spec: UrdfSpec) -> UrdfModel:
    """The model of ``spec``, built once per process (a scenario's agents often share a robot)."""
    return UrdfModel(spec)
