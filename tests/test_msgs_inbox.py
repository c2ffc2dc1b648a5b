"""Tier 1 and 2: message conventions round trip and validate; the lockstep inbox."""
import math
import struct

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from el_bag.definitions import full_definition
from el_core.graphs import Edge
from el_core.inbox import ConflictingSample, Inbox, RejectedSample, Topology, next_change_ns, streams_needed
from el_msgs_shim import conventions as cv
from el_msgs_shim import diagnostics as diag
from el_msgs_shim import drawing
from el_msgs_shim.auth import Authenticator
from el_msgs_shim.cdr import zero_padding


def test_joint_round_trip_through_cdr():
    msg = cv.encode_joint(3, 1_234_000_000, (0.1, -0.2), (1.5, 2.5), (3.0, -4.0))
    back = deserialize_message(serialize_message(msg), JointState)
    s = cv.decode_joint(back, 3, with_effort=True)
    assert (s.sender, s.stamp_ns, s.position, s.velocity, s.effort) == (3, 1_234_000_000, (0.1, -0.2),
                                                                       (1.5, 2.5), (3.0, -4.0))
    assert cv.step_of(s.stamp_ns, 1_000_000) == 1234


@pytest.mark.parametrize("mutate,needle", [
    (lambda m: setattr(m, "position", [0.1]), "position has 1 entries"),
    (lambda m: setattr(m, "velocity", [math.nan, 0.0]), "NaN or infinite"),
    (lambda m: setattr(m, "effort", [math.inf, 0.0]), "NaN or infinite"),
    (lambda m: setattr(m.header, "frame_id", "agent_9"), "sender"),
    (lambda m: setattr(m, "name", ["a", "b"]), "joint names"),
])
def test_malformed_joint_rejected(mutate, needle):
    msg = cv.encode_joint(2, 0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    mutate(msg)
    with pytest.raises(cv.MessageError, match=needle):
        cv.decode_joint(msg, 2, with_effort=True)


@pytest.mark.parametrize("sender,effort", [(0, (9.0, -9.0)), (3, (3.0, -4.0)), (12, ())])
def test_hand_packed_bytes_equal_what_rclpy_reads_and_writes(sender, effort):
    """The fast codec agrees with rclpy's serializer both ways (the nodes publish its bytes)."""
    packed = cv.encode_joint_bytes(sender, 7_000_123_456, (0.1, -0.2), (1.5, 2.5), effort)
    via_rclpy = deserialize_message(packed, JointState)
    assert via_rclpy == cv.encode_joint(sender, 7_000_123_456, (0.1, -0.2), (1.5, 2.5), effort)
    # rclpy's own bytes (whose padding is not zeroed) go through the general parser.
    for buf in (packed, serialize_message(via_rclpy)):
        s = cv.decode_joint_bytes(buf, sender, with_effort=bool(effort))
        assert (s.stamp_ns, s.position, s.velocity, s.effort) == (7_000_123_456, (0.1, -0.2), (1.5, 2.5), effort)


def _serialized(mutate):
    msg = cv.encode_joint(2, 0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    mutate(msg)
    return serialize_message(msg)


@pytest.mark.parametrize("buf,needle", [
    (_serialized(lambda m: setattr(m, "position", [0.1])), "position has 1 entries"),
    (_serialized(lambda m: setattr(m, "velocity", [math.nan, 0.0])), "NaN or infinite"),
    (cv.encode_joint_bytes(2, 0, (0.0, math.inf), (0.0, 0.0), (0.0, 0.0)), "NaN or infinite"),
    (_serialized(lambda m: setattr(m.header, "frame_id", "agent_9")), "sender"),
    (_serialized(lambda m: setattr(m, "name", ["a", "b"])), "joint names"),
    (cv.encode_joint_bytes(2, 0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))[:-5], "end inside effort"),
    (cv.encode_joint_bytes(2, 0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)) + bytes(16), "after the last field"),
    (b"\x00\x00\x00\x00" + cv.encode_joint_bytes(2, 0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))[4:], "encapsulation"),
    (b"\x00\x01", "too short"),
    # frame_id's length field claims 2^32 - 1 bytes
    (cv.encode_joint_bytes(2, 0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))[:12] + b"\xff\xff\xff\xff" + bytes(80),
     "end inside header.frame_id"),
])
def test_malformed_bytes_rejected(buf, needle):
    with pytest.raises(cv.MessageError, match=needle):
        cv.decode_joint_bytes(buf, 2, with_effort=True)


def test_off_grid_stamp_rejected():
    with pytest.raises(cv.MessageError):
        cv.step_of(1_500_000, 1_000_000)


def test_topology_update_survives_serialization_unchanged():
    up = diag.TopologyUpdate(10_000_000_000, 11_000_000_000, 2, ((0, 2, 5.0), (2, 1, 5.0)), (), False, True)
    back = diag.decode_topology(deserialize_message(serialize_message(diag.encode_topology(up)), DiagnosticArray), 5)
    assert back == up


def _inbox():
    box = Inbox(agent_id=2, period_ns=1_000_000, horizon=10)
    # A cycle 1 <-> 2 in G_A and an empty G_B.
    box.add_topology(Topology(0, -1, (Edge(1, 2, 5.0), Edge(2, 1, 5.0)), ()))
    return box


def test_inbox_waits_for_leader_and_in_neighbours_only():
    box = _inbox()
    assert box.ready() is None
    box.add_leader(0, (0.0, 0.0), (0.0, 0.0))
    assert box.ready() is None            # agent 1's state of step 0 is missing
    box.add_estimate(1, 0, (1.0, 1.0), (0.0, 0.0))
    assert box.ready() is None            # an estimate is not a state
    box.add_state(1, 0, (0.5, 0.5), (0.0, 0.0))
    _topo, samples = box.ready()
    assert samples[1].q == (0.5, 0.5)
    box.advance()
    assert box.next_step == 1 and box.ready() is None


def test_inbox_rejects_repeats_and_far_future():
    box = _inbox()
    box.add_state(1, 0, (0.0, 0.0), (0.0, 0.0))
    with pytest.raises(RejectedSample):
        box.add_state(1, 0, (9.0, 9.0), (0.0, 0.0))
    with pytest.raises(RejectedSample):
        box.add_state(3, 50, (0.0, 0.0), (0.0, 0.0))


def test_inbox_agent_without_in_neighbours_follows_leader_pace():
    box = Inbox(agent_id=2, period_ns=1_000_000, horizon=10)
    box.add_topology(Topology(0, 2_000_000, (), ()))
    for k in range(3):
        box.add_leader(k, (0.0, 0.0), (0.0, 0.0))
    assert box.ready() is not None
    box.advance()
    box.advance()
    assert box.ready() is None            # the topology for t = 2 ms has not come yet
    box.add_topology(Topology(2_000_000, -1, (), ()))
    assert box.ready() is not None


def test_inbox_checks_before_it_remembers():
    """A stray sample stamped far ahead or out of its sender's order is refused and changes
    nothing: the genuine samples after it are still taken."""
    box = _inbox()
    box.add_leader(0, (0.0, 0.0), (0.0, 0.0))
    for stray in (1_000_000, 5, 1):
        with pytest.raises(RejectedSample):
            box.add_state(1, stray, (9.0, 9.0), (0.0, 0.0))
    box.add_state(1, 0, (0.5, 0.5), (0.0, 0.0))
    assert box.ready()[1][1].q == (0.5, 0.5)
    # A second, different sample of a step held: another writer on the topic, and it is named.
    with pytest.raises(ConflictingSample):
        box.add_state(1, 0, (0.7, 0.7), (0.0, 0.0))
    assert box.conflicts == 1 and box.ready()[1][1].q == (0.5, 0.5)
    box.advance()
    box.add_state(1, 1, (0.6, 0.6), (0.0, 0.0))
    box.add_leader(1, (0.0, 0.0), (0.0, 0.0))
    assert box.ready()[1][1].q == (0.6, 0.6)


@pytest.mark.parametrize("with_ghost", [True, False])
def test_patched_arm_marker_bytes_are_the_message_rclpy_reads(with_ghost):
    """The agent patches one serialized MarkerArray in place; rclpy must read back exactly the
    MarkerArray encode_arm_markers builds, for any time and pose."""
    for n_points in (3, 9):     # the two-link arm; a 7-joint arm's base, joints and tool
        markers = drawing.ArmMarkers(4, n_points)
        for t_ns, q in ((0, 0.0), (1_999_000_000, 1.25), (40_000_000_000, -2.5)):
            own = [(q + k, -q * k, 0.5 * k) for k in range(n_points)]
            lead = [(-q, 1.0 + k, q * k) for k in range(n_points)] if with_ghost else []
            got = deserialize_message(markers.update(t_ns, own, lead), MarkerArray)
            assert got == drawing.encode_arm_markers(4, t_ns, own, lead)


def test_a_joined_stream_passes_over_the_history_and_begins_at_the_agents_step():
    """A subscription made late (a new in-neighbour, a restart) first gets the writer's history:
    the samples of steps already run are passed over, the stream begins at next_step, and a
    stray writer's sample of an old step cannot fix it (a fixed stream would refuse the genuine
    ones after it for skipping steps, and the run would wait for ever)."""
    box = Inbox(agent_id=2, period_ns=1_000_000, horizon=10, next_step=50)
    box.add_topology(Topology(0, -1, (Edge(1, 2, 5.0),), ()))
    box.add_state(1, 0, (9.0, 9.0), (0.0, 0.0))          # a stray writer's old sample: passed over
    with pytest.raises(RejectedSample):
        box.add_state(1, 55, (9.0, 9.0), (0.0, 0.0))     # ahead of step 50: refused, fixes nothing
    for k in range(30, 53):                              # the genuine writer's history, then new ones
        box.add_state(1, k, (k / 100, 0.0), (0.0, 0.0))
    box.add_leader(50, (0.0, 0.0), (0.0, 0.0))
    assert box.ready()[1][1].q == (0.5, 0.0)
    with pytest.raises(RejectedSample):
        box.add_state(1, 54, (0.0, 0.0), (0.0, 0.0))     # from now on in order only
    # Joined again (the edge went and came back): the new subscription's history is taken the same way.
    box.join(1, "state")
    for k in range(40, 52):
        box.add_state(1, k, (k / 100, 0.0), (0.0, 0.0))
    assert box.ready()[1][1].q == (0.5, 0.0) and box.conflicts == 0


def test_subscriptions_follow_the_held_topologies_make_before_break():
    ms = 1_000_000
    now = Topology(0, 100 * ms, (Edge(0, 2, 5.0), Edge(1, 2, 5.0)), (Edge(3, 2, 5.0), Edge(2, 4, 5.0)))
    coming = Topology(100 * ms, 180 * ms, (Edge(4, 2, 5.0),), ())
    assert streams_needed([now], 2, 10 * ms) == {("state", 1), ("estimate", 3)}
    # The coming graph's neighbours are subscribed as soon as it is announced, the old ones kept
    # until their last step ran.
    assert streams_needed([now, coming], 2, 99 * ms) == {("state", 1), ("estimate", 3), ("state", 4)}
    assert streams_needed([now, coming], 2, 100 * ms) == {("state", 4)}
    assert next_change_ns([now, coming], 10 * ms) == 100 * ms and next_change_ns([now, coming], 100 * ms) == 180 * ms
    # The last topology held is kept past its announced end: its extension may be on its way.
    assert streams_needed([now, coming], 2, 200 * ms) == {("state", 4)}


def test_a_tagged_sample_checks_only_with_its_key_and_topic_and_decodes_as_an_untagged_one():
    from el_msgs_shim.auth import Authenticator
    run, other = Authenticator("a" * 64), Authenticator("b" * 64)
    topic = cv.state_topic(3)
    tagged = cv.encode_joint_bytes(3, 7_000_000, (0.1, -0.2), (1.5, 2.5), (3.0, -4.0), auth=run, topic=topic)
    plain = cv.encode_joint_bytes(3, 7_000_000, (0.1, -0.2), (1.5, 2.5), (3.0, -4.0))
    run.check(topic, tagged)
    assert cv.decode_joint_bytes(tagged, 3, True) == cv.decode_joint_bytes(plain, 3, True)
    back = deserialize_message(tagged, JointState)             # any ROS reader reads it
    assert back.header.frame_id.startswith("agent_3#") and list(back.position) == [0.1, -0.2]
    refused = {
        "another key": (other, topic, tagged),
        "another topic": (run, cv.estimate_topic(3), tagged),
        "no tag": (run, topic, plain),
        "a changed value": (run, topic, tagged[:-8] + struct.pack("<d", -4.5)),
        "a changed stamp": (run, topic, tagged[:4] + struct.pack("<iI", 0, 8_000_000) + tagged[12:]),
    }
    for what, (auth, where, buf) in refused.items():
        with pytest.raises(cv.MessageError, match="not authenticated"):
            auth.check(where, buf)
            pytest.fail(what)
    # What the middleware may add (padding to 4 bytes, stated in the encapsulation) is no change.
    header = cv.encode_header_bytes(5_000_000, cv.RECORDER_FRAME, cv.RECORDER_PROGRESS_TOPIC, run)
    padded = header[:3] + bytes([(-len(header)) % 4]) + header[4:] + bytes((-len(header)) % 4)
    run.check(cv.RECORDER_PROGRESS_TOPIC, padded)
    assert cv.decode_header_bytes(padded, cv.RECORDER_FRAME) == 5_000_000
    Authenticator(None).check(topic, plain)                    # no key: nothing is checked
    assert Authenticator(None).sign(topic, plain) == plain


def _padding_positions(buf: bytes, type_name: str) -> list[int]:
    """The bytes of ``buf`` whose value its message does not depend on, with mcap_ros2's own CDR
    reader as the judge (strict: a count or length made impossible raises, where rclpy's reader
    logs and goes on): set to 0x00 and to 0xAA, the message decodes the same both times."""
    decode = DecoderFactory().decoder_for("cdr", Schema(id=1, name=type_name, encoding="ros2msg", data=full_definition(type_name).encode()))
    msg = repr(decode(buf))

    def decodes_the_same(changed: bytes) -> bool:
        try:
            return repr(decode(changed)) == msg
        except Exception:   # a length or count made impossible: the byte matters
            return False

    return [i for i in range(4, len(buf))
            if all(decodes_the_same(buf[:i] + bytes([v]) + buf[i + 1:]) for v in (0x00, 0xAA))]


def test_messages_serialized_by_rclpy_are_sent_with_their_padding_zeroed_so_a_resend_repeats_their_bytes():
    """A restarted agent's markers and gain changes must be the same bytes as before (the
    recorder keeps a repeat once); rclpy leaves padding as memory held it (measured: two
    processes' marker templates differed in 14 padding bytes)."""
    marker_buf = drawing.ArmMarkers(3).update(1_500_000_000, ((0.0, 0.0, 0.0), (0.4, 0.1, 0.0), (0.7, 0.3, 0.0)),
                                              ((0.0, 0.0, 0.0), (0.3, 0.2, 0.0), (0.6, 0.4, 0.0)))
    gains = cv.encode_gains_bytes(3, 286_000_000, {"k": 286, "t_s": 0.286, "mu": 1.5, "law.kp": 60.0,
                                                   "changed": ["law.kp"]}, Authenticator(None))
    for buf, cls, name in ((marker_buf, MarkerArray, "visualization_msgs/msg/MarkerArray"),
                           (gains, DiagnosticArray, "diagnostic_msgs/msg/DiagnosticArray")):
        padding = _padding_positions(buf, name)
        assert padding and all(buf[i] == 0 for i in padding), [(i, buf[i]) for i in padding if buf[i]]
        dirty = bytearray(buf)
        for i in padding:
            dirty[i] = 0x5C
        assert zero_padding(bytes(dirty), cls) == buf
