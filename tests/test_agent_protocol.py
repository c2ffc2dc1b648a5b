"""The agent's protocol state without DDS (el_core.agent_protocol), and the prologue every node's
callbacks share (el_msgs_shim.checks): when the first sample may go, what waits for the epoch,
which drawings wait for the leader, when a stalled step subscribes again, what is refused."""
import pytest

from el_core.agent_protocol import EarlyMessages, MarkerQueue, StallWatch, StartState
from el_msgs_shim import conventions as cv
from el_msgs_shim.auth import Authenticator
from el_msgs_shim.checks import MessageChecks

PERIOD_NS = 10_000_000
STEPS = 100
EPOCH_NS = 1_000_000_000_000


def state(mode="lockstep", resumed_from=None, epoch_ns=0) -> StartState:
    return StartState(mode, STEPS, PERIOD_NS, resumed_from, epoch_ns)


def test_a_fresh_agent_starts_only_once_it_saw_a_topology_and_every_endpoint_is_matched():
    asked = []
    matched = lambda: asked.append(1) or True  # noqa: E731
    assert not state().may_start(0, topology_seen=False, endpoints_matched=matched)
    assert asked == []   # no topology: its neighbours are not known, so neither are its endpoints
    assert state().may_start(0, topology_seen=True, endpoints_matched=matched)
    assert not state().may_start(0, topology_seen=True, endpoints_matched=lambda: False)


def test_a_realtime_agent_started_again_waits_for_the_epoch_before_it_sends_anything():
    s = state("realtime", resumed_from=40)
    assert not s.may_start(EPOCH_NS, topology_seen=True, endpoints_matched=lambda: True)
    s = state("realtime", resumed_from=40, epoch_ns=EPOCH_NS)
    assert s.may_start(EPOCH_NS, topology_seen=True, endpoints_matched=lambda: True)


@pytest.mark.parametrize("mode, resumed_from, epoch_ns, wall_ns, after_the_end", [
    ("lockstep", None, 0, 0, False),
    ("lockstep", STEPS - 1, 0, 0, False),
    ("lockstep", STEPS, 0, 0, True),            # its journal holds the last step
    ("realtime", 10, 0, 10 ** 18, False),       # no epoch: the end cannot be known
    ("realtime", 10, EPOCH_NS, EPOCH_NS + STEPS * PERIOD_NS, False),
    ("realtime", 10, EPOCH_NS, EPOCH_NS + STEPS * PERIOD_NS + 1, True),   # the run's time is over
    ("realtime", STEPS, EPOCH_NS, EPOCH_NS, True),
])
def test_an_agent_started_again_after_the_end_starts_at_once(mode, resumed_from, epoch_ns, wall_ns, after_the_end):
    s = state(mode, resumed_from, epoch_ns)
    assert s.rejoined_after_the_end(wall_ns) is after_the_end
    # With nothing left to step it needs no topology and no endpoint: the others have left.
    assert s.may_start(wall_ns, topology_seen=False, endpoints_matched=lambda: False) is after_the_end


def test_only_a_realtime_agent_started_again_after_the_epoch_stops_waiting_for_the_leaders_reader():
    assert state().state_readers(3) == 3
    assert state("realtime", resumed_from=5).state_readers(3) == 3
    assert state("realtime", resumed_from=5, epoch_ns=EPOCH_NS).state_readers(3) == 2
    assert state("lockstep", resumed_from=5, epoch_ns=EPOCH_NS).state_readers(3) == 3


def test_early_messages_are_bounded_and_handed_on_in_arrival_order_once():
    early: EarlyMessages[int] = EarlyMessages(capacity=3)
    assert [early.hold(x) for x in (7, 8, 9, 10)] == [True, True, True, False]
    assert len(early) == 3
    assert early.release() == [7, 8, 9]
    assert early.release() == []


def test_a_drawing_waits_for_the_leaders_pose_of_its_step_then_goes_in_order():
    q: MarkerQueue[str] = MarkerQueue(every=5)
    q.add_sample(3, "not drawn")           # not a drawing's step
    q.add_sample(0, "s0")
    q.add_sample(5, "s5")
    assert q.due() == []                    # neither leader pose is in
    assert q.add_leader(5, ((1.0,), (2.0,)), next_step=6)
    assert q.due() == []                    # step 0 comes first, and still waits
    assert q.add_leader(0, ((0.5,), (0.0,)), next_step=6)
    assert q.due() == [(0, "s0", ((0.5,), (0.0,))), (5, "s5", ((1.0,), (2.0,)))]
    assert q.published == 2 and q.pending == {} and q.leader == {}


def test_a_drawing_whose_leader_pose_never_comes_goes_without_it_once_enough_queue_behind_it():
    q: MarkerQueue[int] = MarkerQueue(every=1, wait=2)
    for k in range(3):
        q.add_sample(k, k)
    assert q.due() == [(0, 0, None)]        # three pending, two may wait: the oldest goes without
    assert q.due() == []


def test_leader_poses_are_kept_only_for_drawings_that_want_them_and_bounded():
    q: MarkerQueue[int] = MarkerQueue(every=2, leader_max=2)
    pose = ((0.0,), (0.0,))
    assert not q.add_leader(3, pose, next_step=0)     # no drawing at step 3
    assert not q.add_leader(2, pose, next_step=10)    # step 2 is past and drew nothing pending
    assert q.add_leader(10, pose, next_step=10) and q.add_leader(12, pose, next_step=10)
    assert not q.add_leader(14, pose, next_step=10)   # bounded
    assert not MarkerQueue(every=0).add_leader(0, pose, next_step=0)


def test_an_agent_started_again_draws_again_the_drawings_of_the_samples_it_sends_again():
    q: MarkerQueue[int] = MarkerQueue(every=10)
    past = {k: k for k in range(0, 60)}
    q.resume(resumed_from=55, resend=20, past=past)
    assert sorted(q.pending) == [40, 50]              # the steps within the resent 20
    assert q.published == 4                           # 0, 10, 20, 30 were drawn before
    assert q.wait >= 3


def test_a_stall_subscribes_again_after_its_interval_and_reports_only_with_a_reason():
    w = StallWatch(resubscribe_after_s=3.0, report_every_s=5.0, step=7, since_s=100.0)
    assert w.poll(7, 101.0) == (False, None)
    assert w.poll(7, 103.0) == (True, None)
    assert w.poll(7, 104.0) == (False, None)
    assert w.poll(7, 105.0, reason_known=False) == (False, None)
    assert w.poll(7, 106.0) == (True, 6.0)
    assert w.poll(7, 107.0) == (False, None)
    assert w.poll(8, 108.0) == (False, None)          # a new step: the count starts again
    assert w.poll(8, 110.0) == (False, None)
    assert w.poll(8, 111.0) == (True, None)


class _Checked(MessageChecks):
    def __init__(self, key):
        self.auth = Authenticator(key)
        self.warned: list[tuple[str, str]] = []
        self.warn = lambda kind, text: self.warned.append((kind, text))


def test_a_message_without_the_runs_tag_is_refused_and_counted_as_unauthenticated():
    node = _Checked("k" * 64)
    stranger = cv.encode_header_bytes(EPOCH_NS, cv.START_FRAME, cv.START_TOPIC)
    assert node.checked(cv.START_TOPIC, stranger, cv.decode_start_bytes) is None
    assert node.refusals() == {"dropped": 1, "unauthenticated": 1}
    assert node.warned[0][0] == "unauthenticated" and cv.START_TOPIC in node.warned[0][1]
    tagged = cv.encode_header_bytes(EPOCH_NS, cv.START_FRAME, cv.START_TOPIC, node.auth)
    assert node.checked(cv.START_TOPIC, tagged, cv.decode_start_bytes) == EPOCH_NS
    # Tagged for another topic, it is not this one's.
    assert node.checked(cv.RECORDER_PROGRESS_TOPIC, tagged, cv.decode_start_bytes) is None
    assert node.refusals() == {"dropped": 2, "unauthenticated": 2}


def test_a_malformed_message_is_refused_as_malformed():
    node = _Checked(None)
    assert node.checked(cv.START_TOPIC, b"\x00\x01", cv.decode_start_bytes) is None
    assert node.refusals() == {"dropped": 1, "unauthenticated": 0}
    assert node.warned[0][0] == "malformed"
