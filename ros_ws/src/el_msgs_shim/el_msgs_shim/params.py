"""Typed ROS parameter declaration with descriptors, shared by every node.

Every parameter is read-only (``ros2 param set`` fails with "Trying to set a read-only
parameter") unless declared ``live``: a node declares live only what it applies while it runs.
"""
from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.parameter import Parameter

from el_core.node_config import ParamSpec
from el_core.params import RANGES
from el_msgs_shim.errors import Unauthenticated
from el_msgs_shim.operator import TOKEN_PARAMETER, OperatorGate


class ParameterRangeError(ValueError):
    """A node parameter outside the range of el_core.params (the scenario loader's rule)."""


def declare(node, name: str, default: Any, description: str, low: float | None = None,
            high: float | None = None, live: bool = False) -> Any:
    """Declare ``name`` with a typed default, a description and an optional range; return its value.
    Read-only unless ``live``."""
    desc = ParameterDescriptor(description=description, read_only=not live)
    if low is not None or high is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(low if low is not None else -2 ** 62),
                                               to_value=int(high if high is not None else 2 ** 62), step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(low if low is not None else -1e300),
                                                            to_value=float(high if high is not None else 1e300),
                                                            step=0.0)]
    return node.declare_parameter(name, default, desc).value


def declare_ranged(node, name: str, default: Any, key: str | None = None, length: int | None = None,
                   live: bool = False) -> Any:
    """Declare ``name`` with the description, unit and range of ``el_core.params.RANGES[key or name]``.

    Scalars carry the range in their descriptor (``ros2 param describe`` shows it, ``ros2 param
    set`` outside it is refused); arrays are checked entry by entry here, with ``length``
    entries, and a bad one raises :class:`ParameterRangeError` naming the parameter. Read-only
    unless ``live``.
    """
    rng = RANGES[key or name]
    desc = ParameterDescriptor(description=f"{rng.text} [{rng.unit}]" if rng.unit else rng.text, read_only=not live)
    if isinstance(default, float):
        # ROS ranges are closed: an open lower bound 0 becomes the smallest positive float.
        low = sys.float_info.min if rng.low_open and rng.low == 0.0 else rng.low
        desc.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(rng.high), step=0.0)]
    value = node.declare_parameter(name, default, desc).value
    if isinstance(value, (list, tuple)) or hasattr(value, "__len__"):
        values = list(value)
        if length is not None and len(values) != length:
            raise ParameterRangeError(f"parameter {name}: must have {length} entries, got {len(values)}")
        why = rng.vector_reason(values)
    else:
        why = rng.reason(value)
    if why is not None:
        raise ParameterRangeError(f"parameter {name}: {why}")
    return value


class ThrottledWarning:
    """At most one warning per ``period_s`` per kind, with a count of what was suppressed."""

    def __init__(self, logger, clock_ns, period_s: float = 2.0) -> None:
        self._logger, self._clock_ns, self._period_ns = logger, clock_ns, int(period_s * 1e9)
        self._last: dict[str, int] = {}
        self._suppressed: dict[str, int] = {}
        self.total = 0

    def __call__(self, kind: str, text: str) -> None:
        self.total += 1
        now = self._clock_ns()
        if now - self._last.get(kind, -self._period_ns) >= self._period_ns:
            extra = self._suppressed.pop(kind, 0)
            self._logger.warning(text + (f" ({extra} more of this kind suppressed)" if extra else ""))
            self._last[kind] = now
        else:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1


def declare_all(node, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare every parameter of a node's table (el_core.node_config); returns name -> value."""
    values = {}
    for s in specs:
        if s.range_key is not None:
            values[s.name] = declare_ranged(node, s.name, s.default, s.range_key, s.length, s.live)
        else:
            values[s.name] = declare(node, s.name, s.default, s.description, s.low, s.high, s.live)
    return values


class SealedSets:
    """An operator's parameter set, admitted only sealed with the run's key (el_msgs_shim.operator).

    rclpy calls :meth:`unseal` before it validates a set (``add_pre_set_parameters_callback``): the
    seal is checked there and taken out, so that no copy of it stays readable (``ros2 param get``,
    /parameter_events, the bag); the token parameter is set to "" instead. The node's own
    on-set callback then asks :meth:`admitted` for the outcome."""

    def __init__(self, gate: OperatorGate, token: str = TOKEN_PARAMETER) -> None:
        self.gate, self.token = gate, token
        self._admission: tuple[dict, str | None, Unauthenticated | None] | None = None

    def unseal(self, params: list) -> list:
        values = {p.name: p.value for p in params}
        unsealed = Parameter(self.token, Parameter.Type.STRING, "")
        try:
            self._admission = (values, self.gate.admit(values), None)
        except Unauthenticated as exc:
            # Refused for its seal before any value is looked at: only the empty token goes on,
            # and admitted() refuses the set with this reason.
            self._admission = (values, None, exc)
            return [unsealed]
        return [unsealed if p.name == self.token else p for p in params]

    def admitted(self, params: list) -> str | None:
        """The nonce :meth:`unseal` admitted this set with; raises its refusal (Unauthenticated),
        or for a set that did not come through unseal."""
        kept, self._admission = self._admission, None
        if kept is not None and kept[2] is not None:
            raise kept[2]
        names = {p.name for p in params if p.name != self.token}
        if kept is None or {n for n in kept[0] if n != self.token} != names:
            raise Unauthenticated("not authenticated: the set did not come through the parameter services")
        return kept[1]
