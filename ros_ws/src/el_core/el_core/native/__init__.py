"""The URDF plant's period step compiled: the law, saturation, disturbance, friction and an
articulated-body algorithm in C (urdf_period.c), called once per control period.

The Python loop (el_core.follower.urdf_substeps) spends about 10 us of interpreter time per
physics step of a 7-joint arm around pinocchio's 3 us ABA; here a whole period runs in C.
The library is built with the machine's C compiler (``$CC``, else ``cc``) on first use and kept
under $XDG_CACHE_HOME (or ~/.cache)/el-network/native, keyed by the source and the flags.

Which loop runs is a property of the machine, the same for every process of a run on it, so
a lockstep run equals its reference bit for bit with either. ``EL_PHYSICS=python`` chooses the
Python loop (pinocchio's ABA); so does a machine without a C compiler, with one line on stderr.
The two agree to rounding, not bit for bit: their ABAs order their sums differently.
"""
from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from el_core.controller import ConsensusInput, ControllerGains
from el_core.models.urdf import TreeJoint, UrdfModel
from el_core.plant import SinusoidalDisturbance

SOURCE = Path(__file__).with_name("urdf_period.c")
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math")
"""No contraction into fused multiply-adds and no reassociation: the law's operations stay
those of the Python loop, on every architecture."""
PHYSICS_ENV = "EL_PHYSICS"
"""``python``: run the Python loop even where the compiled one builds."""
CHAIN_HEADER, CHAIN_STRIDE, LAW_HEADER, LAW_STRIDE = 4, 31, 7, 6
"""The arrays' layouts, as urdf_period.c's header comment describes them."""
MAX_JOINTS = 64

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


def _library_file() -> Path:
    key = hashlib.sha256(SOURCE.read_bytes() + repr(CFLAGS).encode()).hexdigest()[:24]
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return root / "el-network" / "native" / f"urdf_period-{key}.so"


def _build(target: Path) -> str | None:
    """Compile SOURCE into ``target`` (atomically: concurrent processes may build at once);
    returns why it could not, or None."""
    compiler = shutil.which(os.environ.get("CC", "cc"))
    if compiler is None:
        return f"no C compiler ({os.environ.get('CC', 'cc')!r} not on PATH)"
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, suffix=".so.tmp")
    os.close(fd)
    try:
        done = subprocess.run([compiler, *CFLAGS, str(SOURCE), "-o", tmp, "-lm"], capture_output=True,
                              text=True, timeout=120)
        if done.returncode != 0:
            said = done.stderr.strip().splitlines()
            return f"{compiler} failed: {said[-1] if said else f'exit {done.returncode}'}"
        os.replace(tmp, target)
        return None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


@functools.cache
def library() -> ctypes.CDLL | None:
    """The compiled library, built if needed; None where the Python loop runs."""
    if os.environ.get(PHYSICS_ENV, "").strip().lower() == "python":
        return None
    target = _library_file()
    try:
        why = None if target.exists() else _build(target)
        lib = None if why else ctypes.CDLL(str(target))
    except (OSError, subprocess.SubprocessError) as exc:
        why, lib = f"{target}: {exc}", None
    if lib is None:
        print(f"el_core.native: the URDF plant runs its Python loop: {why}", file=sys.stderr, flush=True)
        return None
    for name in ("el_urdf_aba", "el_urdf_period", "el_urdf_held"):
        getattr(lib, name).restype = ctypes.c_int
    lib.el_urdf_aba.argtypes = [_DOUBLE_P] * 5
    lib.el_urdf_period.argtypes = [_DOUBLE_P, _DOUBLE_P, _DOUBLE_P, ctypes.c_double, ctypes.c_double, ctypes.c_int,
                                   ctypes.c_int]
    lib.el_urdf_held.argtypes = [_DOUBLE_P, _DOUBLE_P, _DOUBLE_P, ctypes.c_double, ctypes.c_double, ctypes.c_int,
                                 ctypes.c_int]
    return lib


@contextlib.contextmanager
def python_loop() -> Iterator[None]:
    """Within the block, agents built in this process run the Python loop (for benchmarks that
    measure the compiled step against it)."""
    before = os.environ.get(PHYSICS_ENV)
    os.environ[PHYSICS_ENV] = "python"
    library.cache_clear()
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(PHYSICS_ENV, None)
        else:
            os.environ[PHYSICS_ENV] = before
        library.cache_clear()


def chain_array(joints: Sequence[TreeJoint], gravity: Sequence[float]) -> np.ndarray:
    """The tree in urdf_period.c's ``chain`` layout, shape (4 + 31 n,)."""
    rows = [[float(j.parent), 1.0 if j.prismatic else 0.0, *j.axis, *j.rotation, *j.translation, j.mass, *j.com,
             *j.inertia, j.armature] for j in joints]
    return np.array([float(len(joints)), *gravity, *(x for row in rows for x in row)], dtype=float)


def _pointer(a: np.ndarray) -> ctypes._Pointer:
    return a.ctypes.data_as(_DOUBLE_P)


def aba(model: UrdfModel, q: Sequence[float], dq: Sequence[float], tau: Sequence[float]) -> np.ndarray:
    """ddq [rad/s^2] of M ddq = tau - C dq - g by the compiled ABA (no friction: that is the
    law's part of the step), shape (p,); for tests against pinocchio's."""
    lib, tree = library(), model.tree()
    if lib is None or tree is None:
        raise RuntimeError("the compiled ABA is not available for this model on this machine")
    chain = chain_array(*tree)
    arrays = [np.ascontiguousarray(x, dtype=float) for x in (q, dq, tau)]
    ddq = np.empty(model.dof)
    lib.el_urdf_aba(_pointer(chain), *(_pointer(a) for a in arrays), _pointer(ddq))
    return ddq


class CompiledPeriod:
    """One agent's period step in C: called as el_core.follower.urdf_substeps is, less the model
    and disturbance it was built for."""

    def __init__(self, lib: ctypes.CDLL, chain: np.ndarray, disturbance: SinusoidalDisturbance,
                 limit: Sequence[float] | None, friction: tuple[Sequence[float], Sequence[float]] | None) -> None:
        p = int(chain[0])
        self._p, self._chain = p, chain
        viscous, coulomb = friction if friction is not None else ((0.0,) * p, (0.0,) * p)
        per = np.column_stack([disturbance.amplitude, disturbance.frequency, disturbance.phase,
                               limit if limit is not None else (np.inf,) * p, viscous, coulomb])
        self._law = np.concatenate([np.zeros(LAW_HEADER), per.ravel()])
        self._law[5], self._law[6] = float(limit is not None), float(friction is not None)
        self._io = np.zeros(7 * p + 1)
        self._call = functools.partial(lib.el_urdf_period, _pointer(chain), _pointer(self._law), _pointer(self._io))
        self._held_io = np.zeros(4 * p)
        self._held = functools.partial(lib.el_urdf_held, _pointer(chain), _pointer(self._law),
                                       _pointer(self._held_io))

    def held(self, q: tuple, dq: tuple, tau: tuple, t_k: float, dt: float, s0: int, steps: int
             ) -> tuple[tuple, tuple, tuple]:
        """A plant outside the controller (el_core.follower.held_substeps, in C): ``steps``
        physics steps from step ``s0`` of the period at t_k under ``tau`` held; returns q [rad],
        dq [rad/s] and the applied (saturated) torque [N m]."""
        p, io = self._p, self._held_io
        io[:] = q + dq + tau + (0.0,) * p
        if self._held(t_k, dt, s0, steps) != 0:
            raise RuntimeError(f"el_urdf_held refused {steps} steps from {s0} of a tree of {p} joints")
        out = io.tolist()
        return tuple(out[0:p]), tuple(out[p:2 * p]), tuple(out[3 * p:4 * p])

    def __call__(self, q: tuple, dq: tuple, r_hat: tuple, v_hat: tuple, consensus: ConsensusInput,
                 controller: ControllerGains, t_k: float, dt: float, substeps: int, hold: int = 1
                 ) -> tuple[tuple, tuple, tuple, tuple]:
        """q [rad], dq [rad/s] at t_k + substeps dt, and the sums over the steps of the applied
        and of the commanded tau [N m]; the law's torque held over ``hold`` steps at a time."""
        p, io, law = self._p, self._io, self._law
        signed = controller.epsilon is None
        law[0], law[1], law[2] = controller.mu, controller.eta, controller.beta
        law[3], law[4] = 0.0 if signed else controller.epsilon, float(signed)
        io[0:5 * p] = q + dq + r_hat + v_hat + consensus.weighted_target
        io[7 * p] = consensus.weight_sum
        if self._call(t_k, dt, substeps, hold) != 0:
            raise RuntimeError(f"el_urdf_period refused a tree of {p} joints (1..{MAX_JOINTS}) or hold {hold}")
        out = io.tolist()
        return tuple(out[0:p]), tuple(out[p:2 * p]), tuple(out[5 * p:6 * p]), tuple(out[6 * p:7 * p])


def compiled_period(model: UrdfModel, disturbance: SinusoidalDisturbance,
                    limit: Sequence[float] | None) -> CompiledPeriod | None:
    """The compiled period step of this agent, or None where the Python loop must run: no
    compiler, EL_PHYSICS=python, or a joint the compiled ABA does not know."""
    lib, tree = library(), model.tree()
    p = model.dof
    if lib is None or tree is None or p > MAX_JOINTS:
        return None
    if not len(disturbance.amplitude) == len(disturbance.frequency) == len(disturbance.phase) == p:
        return None
    _, _, _, viscous, coulomb = model.dynamics_parts()
    friction = (viscous, coulomb) if viscous is not None and coulomb is not None else None
    return CompiledPeriod(lib, chain_array(*tree), disturbance, limit, friction)
