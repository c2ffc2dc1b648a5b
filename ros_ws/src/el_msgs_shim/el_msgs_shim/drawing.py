"""What an agent draws, for Foxglove and RViz: its arm and the leader's pose as markers
(visualization_msgs/MarkerArray on /el/agent_<i>/arm) and its tracking errors (sensor_msgs/JointState
on /el/agent_<i>/errors). Nothing of the run reads them back.
"""
from __future__ import annotations

import struct
from collections.abc import Sequence

from geometry_msgs.msg import Point
from rclpy.serialization import serialize_message
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from el_core.node_config import ARM_MARKERS_PER_S, CLOCK_EVERY_STEPS, LOCKSTEP_WINDOW  # noqa: F401  (cv. names)
from el_core.params import NS_PER_S
from el_core.scene import error_names
from el_msgs_shim.auth import TAG_DIGITS, Authenticator
from el_msgs_shim.cdr import (
    JointStateLayout,
    pack_joint_state,
    zero_padding,
)
from el_msgs_shim.conventions import JOINT_NAMES, agent_frame, ns_to_time

ARM_FRAME = "world"


def arm_topic(agent_id: int) -> str:
    return f"/el/agent_{agent_id}/arm"


def errors_topic(agent_id: int) -> str:
    """/el/agent_<i>/errors: tracking and observer errors at the arm markers' steps."""
    return f"/el/agent_{agent_id}/errors"


GHOST_RGBA = (0.5, 0.5, 0.5, 0.5)


ARM_RGBA = (0.125, 0.46875, 0.71875, 1.0)


EDGE_RGBA = {"sensing": (0.90625, 0.5, 0.09375, 0.9), "estimate": (0.1875, 0.6875, 0.3125, 0.9)}


EDGE_NS = {"sensing": "G_A", "estimate": "G_B"}


def _marker(ns: str, marker_id: int, kind: int, points, rgba, width: float, t_ns: int) -> Marker:
    """One marker; ``points`` (x, y) or (x, y, z) [m] in ``world``."""
    m = Marker()
    m.header.stamp = ns_to_time(t_ns)
    m.header.frame_id = ARM_FRAME
    m.ns, m.id, m.type = ns, marker_id, kind
    # A row with no edge in force deletes what the agent drew there before.
    m.action = Marker.ADD if points or kind == Marker.LINE_STRIP else Marker.DELETE
    m.pose.orientation.w = 1.0
    m.scale.x = width
    m.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
    m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2]) if len(p) > 2 else 0.0) for p in points]
    return m


def encode_arm_markers(agent_id: int, t_ns: int, own_points, leader_points,
                       edges: dict | None = None) -> MarkerArray:
    """Agent i's arm (blue) and the leader's pose with agent i's links (grey ghost) at t_k, and
    the edges into agent i in force then (``edges``: family -> LINE_LIST point pairs, see
    :class:`el_core.scene.World`; ns ``G_A`` orange, ``G_B`` green; none: not drawn)."""
    markers = [_marker("leader_ghost", agent_id, Marker.LINE_STRIP, leader_points, GHOST_RGBA, 0.015625, t_ns),
               _marker("arm", agent_id, Marker.LINE_STRIP, own_points, ARM_RGBA, 0.03125, t_ns)]
    for family, points in (edges or {}).items():
        markers.append(_marker(EDGE_NS[family], agent_id, Marker.LINE_LIST, points, EDGE_RGBA[family],
                               0.015625, t_ns))
    return MarkerArray(markers=markers)


class ArmMarkers:
    """:func:`encode_arm_markers` as CDR bytes, serialized once per shape and then patched in
    place (the stamps and the arms' point coordinates sit at fixed offsets, found once from
    sentinel values): building and converting a MarkerArray of Python message objects per
    sample cost a measured 7-9 % of a recorded lockstep run's speed. A shape is the ghost drawn
    or not and the edges in force; they change at a switch, so a handful of shapes are kept."""

    _SENTINEL_SEC = 1_234_567
    _SENTINEL_NSEC = 7_654_321
    MAX_SHAPES = 32

    def __init__(self, agent_id: int, n_points: int = 3) -> None:
        self.agent_id = agent_id
        self.n_points = n_points    # of the arm's polyline (EulerLagrangeModel.link_points)
        self._shapes: dict = {}

    def _template(self, ghost: bool, edges: dict | None):
        n = range(self.n_points)
        own = [(1000.0 + 3 * k, 1001.0 + 3 * k, 1002.0 + 3 * k) for k in n]
        lead = [(5000.0 + 3 * k, 5001.0 + 3 * k, 5002.0 + 3 * k) for k in n] if ghost else []
        msg = encode_arm_markers(self.agent_id, self._SENTINEL_SEC * NS_PER_S + self._SENTINEL_NSEC, own, lead, edges)
        buf = bytearray(zero_padding(serialize_message(msg), MarkerArray))
        stamps = self._find(buf, struct.pack("<iI", self._SENTINEL_SEC, self._SENTINEL_NSEC), len(msg.markers))
        coords = [self._find(buf, struct.pack("<d", v), 1)[0] for xyz in lead + own for v in xyz]
        return buf, stamps, coords

    @staticmethod
    def _find(buf: bytearray, needle: bytes, count: int) -> list[int]:
        found, start = [], 0
        while True:
            i = buf.find(needle, start)
            if i < 0:
                break
            found.append(i)
            start = i + 1
        if len(found) != count:
            raise AssertionError(f"MarkerArray layout: {needle!r} found {len(found)} times, expected {count}")
        return found

    def update(self, t_ns: int, own_points, leader_points, edges: dict | None = None) -> bytes:
        """The message's bytes; ``edges`` as for :func:`encode_arm_markers`, its point lists as
        tuples (they key the shape)."""
        key = (bool(leader_points), tuple(sorted((edges or {}).items())))
        shape = self._shapes.get(key)
        if shape is None:
            if len(self._shapes) >= self.MAX_SHAPES:
                self._shapes.clear()
            shape = self._shapes[key] = self._template(bool(leader_points), edges)
        buf, stamps, coords = shape
        sec, nsec = divmod(t_ns, NS_PER_S)
        for off in stamps:
            struct.pack_into("<iI", buf, off, sec, nsec)
        values = [v for xyz in list(leader_points) + list(own_points) for v in xyz]
        for off, v in zip(coords, values):
            struct.pack_into("<d", buf, off, float(v))
        return bytes(buf)


_ERROR_LAYOUTS: dict[tuple, JointStateLayout] = {}


def encode_errors_bytes(agent_id: int, t_ns: int, position: Sequence[float], velocity: Sequence[float],
                        joints: Sequence[str] = JOINT_NAMES, auth: Authenticator | None = None) -> bytes:
    """/el/agent_<i>/errors at t_k: a JointState named ``tracking/<joint>`` then
    ``estimation/<joint>`` (el_core.scene.tracking_errors); both empty when the leader's sample
    of that step never came (realtime). Tagged with a keyed ``auth``."""
    sec, nanosec = divmod(t_ns, NS_PER_S)
    names = error_names(joints)
    frame = auth.frame(agent_frame(agent_id)) if auth is not None else agent_frame(agent_id)
    if len(position) == len(velocity) == len(names):
        key = (agent_id, tuple(joints), frame != agent_frame(agent_id))
        layout = _ERROR_LAYOUTS.get(key)
        if layout is None:
            layout = _ERROR_LAYOUTS[key] = JointStateLayout(frame, names, (len(names), len(names), 0),
                                                            TAG_DIGITS if key[2] else 0)
        buf = layout.pack(sec, nanosec, position, velocity, ())
    else:
        buf = pack_joint_state(sec, nanosec, frame, names, [float(x) for x in position],
                               [float(x) for x in velocity], [])
    return auth.sign(errors_topic(agent_id), buf) if auth is not None else buf
