"""The plant boundary's two topics, in ros2_control's convention (docs/protocol.md, "Plants").

Per agent i, in namespace ``/el/agent_<i>``: the plant publishes ``joint_states``
(sensor_msgs/JointState, as joint_state_broadcaster does) and takes
``effort_controller/commands`` (std_msgs/Float64MultiArray, one effort per joint in
joint_states' name order, as a JointGroupEffortController named effort_controller takes), so a
ros2_control robot started in that namespace is reached by its namespace alone.

What this project adds, where ros2_control's controllers do not look: the command's
``layout.dim[0].label`` is ``t_ns=<stamp>``, the stamp [ns] of the joint_states it answers (a
lockstep plant integrates only the command of its current state), and, with the run's key,
``#`` and a tag (keyed BLAKE2b-128 of the topic, the label and the efforts' bytes). The project's
own plant node tags its joint_states' frame_id as every writer of the run does (el_msgs_shim.auth);
an external plant's messages carry no tag and are trusted, as a robot driver's are.
"""
from __future__ import annotations

import functools
import hashlib
import hmac
import math
import struct
from collections.abc import Sequence
from typing import NamedTuple

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from el_msgs_shim.auth import Authenticator
from el_msgs_shim.cdr import pack_joint_state, unpack_joint_state
from el_msgs_shim.errors import MessageError, Unauthenticated

NS_PER_S = 1_000_000_000
PLANT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
"""What joint_state_broadcaster and ros2_control's command subscriptions use (the system
default profile): reliable, volatile, keep last 10."""
RUN_HISTORY = 200
"""Communication periods of states and commands a writer of the run keeps (the samples' depth):
in lockstep the recorder may be that far behind, and a volatile keep-last-10 writer would push
out what it has not acknowledged yet (measured: 4 of 201 states lost from a bag)."""


def plant_writer_qos(control_periods_per_period: int) -> QoSProfile:
    """The QoS of the run's own writers of joint_states and commands: PLANT_QOS's, with a history
    of RUN_HISTORY communication periods (readers with PLANT_QOS match it)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=RUN_HISTORY * control_periods_per_period,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


LABEL_PREFIX = "t_ns="
TAG_DIGITS = 32


@functools.cache
def joint_states_topic(agent_id: int) -> str:
    return f"/el/agent_{agent_id}/joint_states"


def is_joint_states_topic(topic: str) -> bool:
    """Whether ``topic`` is an agent's joint_states (a plant's, perhaps one outside the run)."""
    return topic.startswith("/el/agent_") and topic.endswith("/joint_states")


@functools.cache
def commands_topic(agent_id: int) -> str:
    return f"/el/agent_{agent_id}/effort_controller/commands"


def plant_frame(agent_id: int) -> str:
    """The frame_id base of the run's own plant node for agent i."""
    return f"plant_{agent_id}"


def encode_plant_state(agent_id: int, stamp_ns: int, names: Sequence[str], q: Sequence[float],
                       dq: Sequence[float], effort: Sequence[float], auth: Authenticator) -> bytes:
    """The plant node's joint_states message, serialized, tagged with the run's key if any."""
    sec, nanosec = divmod(stamp_ns, NS_PER_S)
    frame = plant_frame(agent_id)
    buf = pack_joint_state(sec, nanosec, auth.frame(frame), names, [float(x) for x in q], [float(x) for x in dq],
                           [float(x) for x in effort])
    return auth.sign(joint_states_topic(agent_id), buf)


class PlantReading(NamedTuple):
    """A decoded joint_states: stamp [ns], q [rad], dq [rad/s], effort [N m] in the model's joint
    order (effort empty when the plant reports none), and ``order``: for each of the message's
    names, the index of that joint in the model (the commands' order)."""

    stamp_ns: int
    q: tuple[float, ...]
    dq: tuple[float, ...]
    effort: tuple[float, ...]
    order: tuple[int, ...]


def _finite(values: Sequence[float], what: str) -> tuple[float, ...]:
    out = tuple(map(float, values))
    if not all(map(math.isfinite, out)):
        raise MessageError(f"{what} has a NaN or infinite entry")
    return out


def decode_plant_state(buf: bytes, names: Sequence[str]) -> PlantReading:
    """Validate and decode a joint_states message for a model with joints ``names``: each of
    them exactly once (in any order), a position and a velocity for each, an effort for each or
    none, all finite; MessageError names what is wrong."""
    sec, nanosec, _frame, got, pos, vel, eff = unpack_joint_state(buf)
    if sec < 0 or nanosec >= NS_PER_S:
        raise MessageError(f"stamp {sec} s {nanosec} ns is not a valid time")
    if sorted(got) != sorted(names) or len(set(got)) != len(got):
        raise MessageError(f"joint names {list(got)} are not the model's {list(names)}")
    p = len(names)
    if len(pos) != p or len(vel) != p or len(eff) not in (0, p):
        raise MessageError(f"{len(pos)} positions, {len(vel)} velocities and {len(eff)} efforts for {p} joints")
    index = {n: k for k, n in enumerate(names)}
    order = tuple(index[n] for n in got)
    q, dq, e = [0.0] * p, [0.0] * p, [0.0] * p
    for at, k in enumerate(order):
        q[k], dq[k] = pos[at], vel[at]
        if eff:
            e[k] = eff[at]
    return PlantReading(sec * NS_PER_S + nanosec, _finite(q, "position"), _finite(dq, "velocity"),
                        _finite(e, "effort") if eff else (), order)


def _command_tag(auth: Authenticator, topic: str, label: str, efforts: Sequence[float]) -> str:
    assert auth.key is not None
    h = hashlib.blake2b(topic.encode() + b"\x00" + label.encode() + b"\x00", key=auth.key,
                        digest_size=TAG_DIGITS // 2)
    h.update(struct.pack(f"<{len(efforts)}d", *efforts))
    return h.hexdigest()


def command_label(auth: Authenticator, agent_id: int, stamp_ns: int, efforts: Sequence[float]) -> str:
    """The command's layout.dim[0].label: the stamp it answers, tagged with the run's key."""
    label = f"{LABEL_PREFIX}{stamp_ns}"
    if not auth.enabled:
        return label
    return f"{label}#{_command_tag(auth, commands_topic(agent_id), label, efforts)}"


def decode_command(auth: Authenticator, agent_id: int, label: str, efforts: Sequence[float], p: int
                   ) -> tuple[int | None, tuple[float, ...]]:
    """(the stamp [ns] a command answers, or None without a label; its p efforts [N m]).
    With the run's key the label's tag must hold (Unauthenticated otherwise)."""
    values = _finite(efforts, "effort")
    if len(values) != p:
        raise MessageError(f"{len(values)} efforts for {p} joints")
    base, sep, tag = label.partition("#")
    if auth.enabled and (not sep or not hmac.compare_digest(tag, _command_tag(auth, commands_topic(agent_id), base,
                                                                                values))):
        raise Unauthenticated("not authenticated: its label carries no tag of this run's key")
    if not base:
        return None, values
    if not base.startswith(LABEL_PREFIX) or not base[len(LABEL_PREFIX):].isdigit():
        raise MessageError(f"label {base!r} is not {LABEL_PREFIX}<stamp in ns>")
    return int(base[len(LABEL_PREFIX):]), values


__all__ = ["PLANT_QOS", "PlantReading", "command_label", "commands_topic", "decode_command", "decode_plant_state",
           "encode_plant_state", "is_joint_states_topic", "joint_states_topic", "plant_frame",
           "plant_writer_qos"]
