"""Topic names, QoS profiles and validated encode/decode of every message of the EL network.

Every type is a standard one from common_interfaces, so that ``ros2 topic echo`` and rosbag2 on
any Jazzy install read them:

- agent state ``/el/agent_<i>/state``: sensor_msgs/JointState, position = q [rad],
  velocity = dq [rad/s], effort = mean torque over the last period [N m];
- agent estimate ``/el/agent_<i>/estimate``: sensor_msgs/JointState, position = r_hat [rad],
  velocity = v_hat [rad/s], effort empty;
- agent command ``/el/agent_<i>/commanded`` (an agent with effort limits only): sensor_msgs/JointState
  of the same sample as the state, effort = the mean torque the controller commanded over the
  last period [N m] (the state's effort is what the saturated actuators applied);
- leader ``/el/leader/state``: sensor_msgs/JointState, position = q0, velocity = dq0,
  effort = ddq0 [rad/s^2];
- topology ``/el/topology``: diagnostic_msgs/DiagnosticArray, stamp = the time from which it
  holds; status 'G_A' and 'G_B' list the edges 'j->i' with their weight, status 'schedule'
  says sigma and until when the topology holds (``valid_until_ns``, -1 for ever);
- ``/clock``: rosgraph_msgs/Clock in lockstep mode;
- realtime start ``/el/start``: std_msgs/Header whose stamp is the wall-clock epoch of t = 0,
  published once by the leader when every agent is matched (the realtime start barrier);
- agent arm ``/el/agent_<i>/arm``: visualization_msgs/MarkerArray, the agent's two links,
  as a grey ghost the leader's pose drawn with the same links, and the G_A and G_B edges into
  the agent in force, in frame ``world``, about 30 per simulated second (for Foxglove or RViz;
  nothing reads it back);
- agent errors ``/el/agent_<i>/errors``: sensor_msgs/JointState at the arm's steps, position =
  (q_i - q0, r_hat_i - q0) [rad], velocity = (dq_i - dq0, v_hat_i - dq0) [rad/s], for plots.

The header stamp of a state or estimate is its sample time t_k as ROS time (el_core.stamps: the
wall clock from the epoch of t = 0 in realtime); frame_id names the sender.
Decoding validates lengths, finiteness, sender and stamp and raises :class:`MessageError`, so a
malformed message never reaches an agent's state.

The markers and errors are encoded in el_msgs_shim.drawing, the topology updates and the
launcher's events in el_msgs_shim.diagnostics.
"""
from __future__ import annotations

import functools
import math
import re
import signal
from collections.abc import Sequence
from typing import NamedTuple

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from el_core.helper_config import RECORDER_PROGRESS_EVERY
from el_core.models.two_link import TWO_LINK_JOINTS
from el_core.node_config import ARM_MARKERS_PER_S, CLOCK_EVERY_STEPS, LOCKSTEP_WINDOW  # noqa: F401  (cv. names)
from el_core.params import NS_PER_S
from el_core.stamps import StampError, run_time_of
from el_msgs_shim.auth import SEPARATOR, TAG_DIGITS, Authenticator, base_frame, signed_frame
from el_msgs_shim.cdr import (
    JointStateLayout,
    pack_header,
    pack_joint_state,
    unpack_header,
    unpack_header_prefix,
    unpack_joint_state,
    zero_padding,
)
from el_msgs_shim.errors import MessageError  # callers catch cv.MessageError

JOINT_NAMES = TWO_LINK_JOINTS
"""The paper's arm's joints; every message about an agent names its model's joints
(``EulerLagrangeModel.joint_names``), the leader's those of the team."""
LEADER_FRAME = "leader"


TOPOLOGY_TOPIC = "/el/topology"


LEADER_TOPIC = "/el/leader/state"


CLOCK_TOPIC = "/clock"


START_TOPIC = "/el/start"


RECORDER_PROGRESS_TOPIC = "/el/recorder/progress"


RECORDER_FRAME = "recorder"


RECORDER_NODE = "recorder"   # the recorder's node name


START_FRAME = "wall_clock_epoch"


# Samples: reliable and deep enough that the lockstep run-ahead (LOCKSTEP_WINDOW steps) never
# overwrites a sample before every subscriber has taken it; transient local, so that a node that
# restarts (the launcher's --respawn) or a subscription made late gets the samples it missed:
# the history holds more than the window, the furthest a live writer can be ahead of it.


def lockstep_horizon(window: int = LOCKSTEP_WINDOW) -> int:
    """The furthest a genuine lockstep sample can be ahead of a receiver's next step [steps]
    (el_core.inbox): the leader runs at most ``window`` ahead of the slowest progress it knows,
    which in a recorded run is the recorder's report, sent every RECORDER_PROGRESS_EVERY steps;
    a neighbour is at most one step ahead of the leader; plus one."""
    return window + RECORDER_PROGRESS_EVERY + 2


LOCKSTEP_HORIZON = lockstep_horizon()


# Lockstep, a node whose next step (the leader: its next sample) has not come for this long [s]
# subscribes again to the streams it waits for (their writers' histories deliver what the old
# subscription never handed over), and says in its log what it waits for every STALL_REPORT_S.
RESUBSCRIBE_AFTER_S = 3.0


# How long a node asked to stop (SIGINT, SIGTERM) waits for its subscribers to acknowledge its
# last samples before it leaves (el_msgs_shim.runtime.Finishable.finish_after_acks) [s].
STOP_ACK_TIMEOUT_S = 5.0


# At a recorded run's end: the longest wait for a recorder being started again [s].
RECORDER_RETURN_WAIT_S = 10.0


# ... and how long the recorder's reading and every acknowledgement must hold before it leaves [s].
RECORDER_SETTLE_S = 0.25


# How long a recorder asked to stop keeps recording while publishers are left, longer than a
# node's wait for its acknowledgements [s].
RECORDER_STOP_GRACE_S = 8.0


STALL_REPORT_S = 5.0


# A node whose DDS teardown hangs after it wrote its files and its report ends by this signal
# (el_msgs_shim.runtime); the launcher takes that end as a clean one.
TEARDOWN_SIGNAL = signal.SIGALRM


def reliable(depth: int | None, late_joiners: bool) -> QoSProfile:
    """A reliable profile keeping the last ``depth`` messages (None: all of them); with
    ``late_joiners`` transient local, so a reader that matches later still gets that history."""
    history = {"history": HistoryPolicy.KEEP_ALL} if depth is None else {"history": HistoryPolicy.KEEP_LAST,
                                                                         "depth": depth}
    return QoSProfile(**history, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if late_joiners else DurabilityPolicy.VOLATILE)


SAMPLE_QOS = reliable(200, late_joiners=True)


# Realtime: nothing holds a writer back (a step runs on the clock), so the history is what a
# reader may fall behind by before it loses samples: a recorder on a machine whose cores another
# job takes for a while (measured: 30 to 80 samples of 360001 per stream lost from the bag of a
# 30-minute soak at 200 Hz, with 200 kept, while the test suite ran beside it).
REALTIME_BACKLOG_S = 10.0


def sample_writer_qos(mode: str, period_s: float) -> QoSProfile:
    """The QoS of a writer of samples: :data:`SAMPLE_QOS` in lockstep; in realtime the last
    :data:`REALTIME_BACKLOG_S` seconds of samples (at least as many as in lockstep)."""
    if mode != "realtime":
        return SAMPLE_QOS
    return reliable(max(SAMPLE_QOS.depth, math.ceil(REALTIME_BACKLOG_S / period_s)), late_joiners=True)


def leader_writer_qos(mode: str, period_s: float) -> QoSProfile:
    """The leader's samples: a horizon deeper than an agent's history, so that an agent started
    again, which sends its whole history again, can draw the markers of every step in it (each
    needs the leader's sample of that step; the leader may be a horizon ahead of the agent)."""
    depth = sample_writer_qos(mode, period_s).depth + LOCKSTEP_HORIZON
    return reliable(depth, late_joiners=True)


def repeat_window(mode: str, period_s: float) -> int:
    """How many of each topic's last messages the recorder remembers, so that what a restarted
    node sends again, or a writer's history delivered again, is recorded once: the deepest such
    history (the leader's), and at least 256."""
    return max(256, leader_writer_qos(mode, period_s).depth)


# Readers of samples keep all: a flood from a stranger on a sample topic then holds its writer
# back (reliable flow control) instead of pushing genuine samples out of the queue (measured:
# 5000 junk samples in 1 s deadlocked a run whose readers kept the last 200).
SAMPLE_READER_QOS = reliable(None, late_joiners=False)


# The readers of a node that restarted: they get the writers' histories. Only such a node asks for
# them: transient-local readers everywhere cost 5 % of a lockstep run's speed (steady real-time
# factor 0.324 against 0.342 with volatile readers and 0.337 with these writers and volatile
# readers, medians of 3 alternated 6 s runs of paper.yaml).
SAMPLE_LATE_READER_QOS = reliable(None, late_joiners=True)


# Topology: a late joiner (ros2 topic echo, a recorder) still learns the graphs in force, and the
# history holds every update that can be outstanding within the lockstep window (a switch at
# every period announces up to LOCKSTEP_HORIZON + 1 updates ahead of the slowest agent; a
# shallower history loses updates, and an agent that misses one waits for ever).
TOPOLOGY_QOS = reliable(4 * LOCKSTEP_WINDOW + 20, late_joiners=True)


TOPOLOGY_READER_QOS = reliable(None, late_joiners=True)


# The realtime start: a node that matches late still learns t = 0.
START_QOS = reliable(1, late_joiners=True)


# Lockstep: the sample time up to which the recorder has every agent's samples (std_msgs/Header).
# Transient local: a leader that restarts learns where the recorder is without waiting for news.
RECORDER_PROGRESS_QOS = reliable(1, late_joiners=True)


# The launcher's events (partitions, kills) of a deployed run: a late joiner learns all of them.
EVENTS_TOPIC = "/el/events"


EVENTS_QOS = reliable(1000, late_joiners=True)


# An agent's live gain changes, each with the step from which it holds: a late joiner (a recorder
# started later, `ros2 topic echo`) learns every one.
GAINS_QOS = reliable(1000, late_joiners=True)


# /clock is as deep as the samples: the leader runs up to a window ahead of the recorder, and a
# keep-last-10 writer overwrote a /clock message the recorder had not acknowledged yet (measured
# under a flood). Transient local, for tools that join late.
# A viewer (the Foxglove bridge) reads best effort and keeps little: it never holds a writer back
# and is never waited for.
VIEW_READER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)


CLOCK_QOS = reliable(200, late_joiners=True)


def agent_frame(agent_id: int) -> str:
    return f"agent_{agent_id}"


_AGENT_AUTHENTICATED = re.compile(r"/el/agent_\d+/(state|estimate|gains|errors|commanded)")


def authenticated_topic(topic: str) -> bool:
    """Whether the run's writers tag every message of ``topic`` (el_msgs_shim.auth): the
    leader's and agents' samples, the agents' errors and gain changes, /el/start and the
    recorder's progress. /clock cannot carry a tag (rosgraph_msgs/Clock has one field) and no node
    of the run reads it; the topology updates carry their own HMAC."""
    return topic in (LEADER_TOPIC, START_TOPIC, RECORDER_PROGRESS_TOPIC) or bool(_AGENT_AUTHENTICATED.fullmatch(topic))


@functools.cache   # named per received message: formatted once per agent
def state_topic(agent_id: int) -> str:
    """Agent i's sampled state; agent 0 is the leader."""
    return LEADER_TOPIC if agent_id == 0 else f"/el/agent_{agent_id}/state"


@functools.cache
def estimate_topic(agent_id: int) -> str:
    """Agent i's leader estimate; the leader's 'estimate' is its state."""
    return LEADER_TOPIC if agent_id == 0 else f"/el/agent_{agent_id}/estimate"


@functools.cache
def commanded_topic(agent_id: int) -> str:
    """Agent i's commanded torque, beside its state's applied one (an agent with effort limits)."""
    return f"/el/agent_{agent_id}/commanded"


def gains_topic(agent_id: int) -> str:
    """/el/agent_<i>/gains: every live change of the agent's gains, stamped with t_k of the first
    step that used it."""
    return f"/el/agent_{agent_id}/gains"


def encode_gains_bytes(agent_id: int, t_ns: int, values: dict, auth: Authenticator) -> bytes:
    """:func:`encode_gains` serialized with its padding zeroed (a restarted agent sends it again, the
    same bytes), tagged when ``auth`` has a key."""
    msg = encode_gains(agent_id, t_ns, values)
    msg.header.frame_id = auth.frame(msg.header.frame_id)
    return auth.sign(gains_topic(agent_id), zero_padding(serialize_message(msg), DiagnosticArray))


def encode_gains(agent_id: int, t_ns: int, values: dict) -> DiagnosticArray:
    """A live gain change as a DiagnosticArray: one status ``el/gains`` naming the agent, every
    field (k, t_s, mu, eta, beta, epsilon, omega1, omega2, changed) a KeyValue."""
    msg = DiagnosticArray()
    msg.header.stamp = ns_to_time(t_ns)
    msg.header.frame_id = agent_frame(agent_id)
    msg.status = [DiagnosticStatus(level=DiagnosticStatus.OK, name="el/gains", hardware_id=f"agent_{agent_id}",
                                   message=", ".join(f"{n} = {values[n]!r}" for n in values.get("changed", ())),
                                   values=[KeyValue(key=str(k), value=(" ".join(v) if isinstance(v, (list, tuple))
                                                                       else repr(v)))
                                           for k, v in values.items()])]
    return msg


def ns_to_time(t_ns: int) -> Time:
    return Time(sec=t_ns // NS_PER_S, nanosec=t_ns % NS_PER_S)


def time_to_ns(stamp: Time) -> int:
    return stamp.sec * NS_PER_S + stamp.nanosec


def _finite(values: Sequence[float], what: str, length: int) -> tuple[float, ...]:
    if len(values) != length:
        raise MessageError(f"{what} has {len(values)} entries, expected {length}")
    out = tuple(map(float, values))
    if not all(map(math.isfinite, out)):
        raise MessageError(f"{what} has a NaN or infinite entry: {out}")
    return out


class JointSample(NamedTuple):
    """A decoded JointState: sender id (0 = leader), stamp [ns], and up to three 2-vectors.

    A NamedTuple, not a frozen dataclass: one is built per received message."""

    sender: int
    stamp_ns: int
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


def encode_joint(sender: int, t_ns: int, position: Sequence[float], velocity: Sequence[float],
                 effort: Sequence[float] = (), names: Sequence[str] = JOINT_NAMES) -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_time(t_ns)
    msg.header.frame_id = LEADER_FRAME if sender == 0 else agent_frame(sender)
    msg.name = list(names)
    msg.position = [float(x) for x in position]
    msg.velocity = [float(x) for x in velocity]
    msg.effort = [float(x) for x in effort]
    return msg


_LAYOUTS: dict[tuple, JointStateLayout] = {}


def _layout(sender: int, with_effort: bool, names: Sequence[str], tagged: bool = False) -> JointStateLayout:
    key = (sender, with_effort, tuple(names), tagged)
    layout = _LAYOUTS.get(key)
    if layout is None:
        dof = len(names)
        frame = LEADER_FRAME if sender == 0 else agent_frame(sender)
        layout = _LAYOUTS[key] = JointStateLayout(
            signed_frame(frame) if tagged else frame, tuple(names), (dof, dof, dof if with_effort else 0),
            TAG_DIGITS if tagged else 0)
    return layout


def encode_joint_bytes(sender: int, t_ns: int, position: Sequence[float], velocity: Sequence[float],
                       effort: Sequence[float] = (), names: Sequence[str] = JOINT_NAMES,
                       auth: Authenticator | None = None, topic: str = "") -> bytes:
    """The same message as :func:`encode_joint`, serialized (CDR) for ``Publisher.publish``;
    ``names`` are the joints' (the sender's model's). With a keyed ``auth`` its frame_id carries
    the tag for ``topic`` (el_msgs_shim.auth)."""
    sec, nanosec = divmod(t_ns, NS_PER_S)
    dof = len(names)
    tagged = auth is not None and auth.enabled
    if len(position) == dof and len(velocity) == dof and len(effort) in (0, dof):
        buf = _layout(sender, len(effort) > 0, names, tagged).pack(sec, nanosec, position, velocity, effort)
    else:
        frame = LEADER_FRAME if sender == 0 else agent_frame(sender)
        buf = pack_joint_state(sec, nanosec, signed_frame(frame) if tagged else frame,
                               names, [float(x) for x in position], [float(x) for x in velocity],
                               [float(x) for x in effort])
    return auth.sign(topic, buf) if tagged and auth is not None else buf


def _validated(frame_id: str, names, stamp_ns: int, position, velocity, effort, expected_sender: int,
               with_effort: bool, expected_names: Sequence[str]) -> JointSample:
    expected_frame = LEADER_FRAME if expected_sender == 0 else agent_frame(expected_sender)
    frame_id = base_frame(frame_id)
    if frame_id != expected_frame:
        raise MessageError(f"sender {frame_id!r} on a topic of {expected_frame!r}")
    if tuple(names) != tuple(expected_names):
        raise MessageError(f"joint names {list(names)} are not {list(expected_names)}")
    dof = len(expected_names)
    pos = _finite(position, "position", dof)
    vel = _finite(velocity, "velocity", dof)
    eff = _finite(effort, "effort", dof) if with_effort else _finite(effort, "effort", 0)
    return JointSample(expected_sender, stamp_ns, pos, vel, eff)


def decode_joint(msg: JointState, expected_sender: int, with_effort: bool,
                 names: Sequence[str] = JOINT_NAMES) -> JointSample:
    """Validate and decode; raises :class:`MessageError` naming what is wrong. ``names``: the
    joints the sender's messages must name."""
    return _validated(msg.header.frame_id, msg.name, time_to_ns(msg.header.stamp), msg.position, msg.velocity,
                      msg.effort, expected_sender, with_effort, names)


def decode_joint_bytes(buf: bytes, expected_sender: int, with_effort: bool,
                       names: Sequence[str] = JOINT_NAMES) -> JointSample:
    """:func:`decode_joint` of a serialized JointState (a raw subscription's bytes), with or
    without an authentication tag (checking it is el_msgs_shim.auth's, before this)."""
    frame = LEADER_FRAME if expected_sender == 0 else agent_frame(expected_sender)
    # A tagged frame_id is the sender's name and '#' (then the tag): CDR puts it right after byte 16.
    tagged = buf[16 + len(frame):17 + len(frame)] == SEPARATOR.encode()
    fast = _layout(expected_sender, with_effort, names, tagged).unpack(buf)
    if fast is not None:
        # Sender, names and lengths are the layout's own: only time and finiteness are left.
        sec, nanosec, pos, vel, eff = fast
        if sec < 0 or nanosec >= NS_PER_S:
            raise MessageError(f"stamp {sec} s {nanosec} ns is not a valid time")
        if not (all(map(math.isfinite, pos)) and all(map(math.isfinite, vel)) and all(map(math.isfinite, eff))):
            raise MessageError(f"a NaN or infinite value: position {pos}, velocity {vel}, effort {eff}")
        return JointSample(expected_sender, sec * NS_PER_S + nanosec, pos, vel, eff)
    else:
        sec, nanosec, frame_id, got_names, pos, vel, eff = unpack_joint_state(buf)
    if sec < 0 or nanosec >= NS_PER_S:
        raise MessageError(f"stamp {sec} s {nanosec} ns is not a valid time")
    return _validated(frame_id, got_names, sec * NS_PER_S + nanosec, pos, vel, eff, expected_sender, with_effort,
                      names)


def decode_joint_header(buf: bytes, expected_sender: int) -> int:
    """The stamp [ns] of a serialized JointState from ``expected_sender``, its arrays not read
    (the topology manager takes only the leader's time from its samples)."""
    sec, nanosec, frame = unpack_header_prefix(buf)
    expected = LEADER_FRAME if expected_sender == 0 else agent_frame(expected_sender)
    if base_frame(frame) != expected:
        raise MessageError(f"sender {frame!r} on a topic of {expected!r}")
    if sec < 0 or nanosec >= NS_PER_S:
        raise MessageError(f"stamp {sec} s {nanosec} ns is not a valid time")
    return sec * NS_PER_S + nanosec


def step_of(stamp_ns: int, period_ns: int, epoch_ns: int = 0) -> int:
    """The sample index k of a stamp of t_k = k h (on the wall clock from ``epoch_ns`` when it is
    positive: el_core.stamps); raises if the stamp is not on the grid."""
    if epoch_ns > 0:   # realtime stamps; lockstep ones are run time already (every message comes here)
        try:
            stamp_ns = run_time_of(stamp_ns, epoch_ns)
        except StampError as exc:
            raise MessageError(str(exc)) from None
    if stamp_ns < 0 or stamp_ns % period_ns:
        raise MessageError(f"stamp {stamp_ns} ns is not a multiple of the period {period_ns} ns")
    return stamp_ns // period_ns


def encode_clock(t_ns: int) -> Clock:
    return Clock(clock=ns_to_time(t_ns))


def encode_header_bytes(t_ns: int, frame: str, topic: str, auth: Authenticator | None = None) -> bytes:
    """A std_msgs/Header stamped ``t_ns`` from writer ``frame``, serialized and, with a keyed
    ``auth``, tagged for ``topic``: /el/start and the recorder's progress."""
    sec, nanosec = divmod(t_ns, NS_PER_S)
    if auth is None or not auth.enabled:
        return pack_header(sec, nanosec, frame)
    return auth.sign(topic, pack_header(sec, nanosec, auth.frame(frame)))


def decode_header_bytes(buf: bytes, frame: str) -> int:
    """The stamp [ns] of a serialized Header from writer ``frame`` (tagged or not; the tag is
    el_msgs_shim.auth's to check); MessageError for another writer or a malformed one."""
    sec, nanosec, got = unpack_header(buf)
    if base_frame(got) != frame:
        raise MessageError(f"frame_id {got!r} is not {frame!r}")
    if sec < 0 or nanosec >= NS_PER_S:
        raise MessageError(f"stamp {sec} s {nanosec} ns is not a valid time")
    return sec * NS_PER_S + nanosec


def decode_start_bytes(buf: bytes) -> int:
    """The realtime start of /el/start's bytes: the wall-clock time [ns since the Unix epoch] of
    simulated t = 0 (cv.encode_header_bytes with START_FRAME writes it)."""
    epoch = decode_header_bytes(buf, START_FRAME)
    if epoch <= 0:
        raise MessageError(f"start epoch {epoch} ns is not positive")
    return epoch


# The environment variable through which the launcher hands the run's key to the topology
# manager and the agents: an update authenticated with it comes from the run's own manager, so
# the agents take the changes an operator asked for, and nothing a stranger publishes.
RUN_KEY_ENV = "EL_RUN_KEY"


# A node's periodic status (its report so far, runtime.write_status): written every
# STATUS_PERIOD_ENV seconds of wall time to STATUS_DIR_ENV/NAME.json when both are set.
STATUS_DIR_ENV = "EL_STATUS_DIR"


STATUS_PERIOD_ENV = "EL_STATUS_PERIOD_S"
