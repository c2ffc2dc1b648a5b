"""The recorder's ROS 2 node: discovers topics as they appear, subscribes to each with its
publishers' QoS, and hands the raw CDR bytes to :class:`el_bag.bag.BagWriter`.

Nothing is decoded on the way, except the stamps of the agents' samples in lockstep mode: the
recorder publishes on ``/el/recorder/progress`` the sample time up to which every agent's state
and estimate are in the bag, and the leader paces on it as on the agents, so that a slow disk
slows the run instead of losing messages.

A recorder started again in the bag directory of a run (the launcher's --respawn) completes the
file its predecessor left and writes the next one (a split bag, the gap stated in metadata.yaml);
messages it gets twice (its writers' histories, a node that restarted and sent its last samples
again) are recorded once.

The recorder ends by itself when every topic it records (but /rosout) has lost all its
publishers, i.e. the run is over, after a grace period in which it takes what is still queued.
"""
from __future__ import annotations

import functools
import os
import time
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from el_bag.bag import SCENARIO_RECORD, BagError, BagWriter, RecentMessages, leading_stamp_ns, qos_dict
from el_core.clock import wall_clock_ns
from el_core.helper_config import RecorderConfig
from el_core.recorded import RecordedStreams
from el_msgs_shim import conventions as cv
from el_msgs_shim import plant_topics as pt
from el_msgs_shim.auth import Authenticator
from el_msgs_shim.params import declare_all
from el_msgs_shim.runtime import Finishable, import_message_type, process_usage, spin_node

RECORDER_PROGRESS_TOPIC = cv.RECORDER_PROGRESS_TOPIC
# Lockstep: the open chunk is written at least every this many steps of progress. Writers keep
# SAMPLE_QOS.depth samples and are at most a horizon (which counts one progress cadence) ahead of
# the recorder's last report, which may lag by one more cadence, so everything not yet written
# is in the writers' histories.
FLUSH_EVERY_STEPS = cv.SAMPLE_QOS.depth - cv.LOCKSTEP_HORIZON - cv.RECORDER_PROGRESS_EVERY
STOP_GRACE_S = cv.RECORDER_STOP_GRACE_S


def _policy_name(policy) -> str:
    return policy.name.lower() if hasattr(policy, "name") else str(policy).lower()


class RecorderNode(Finishable, Node):
    def __init__(self) -> None:
        super().__init__("recorder")
        cfg = RecorderConfig.from_parameters(declare_all(self, RecorderConfig.table()))
        scenario, duration_s, period_s = cfg.scenario, cfg.duration_s, cfg.communication_period_s
        self.mode, self.bag_dir, self.agent_ids = cfg.mode, cfg.bag_dir, list(cfg.agent_ids)
        self.report_every, self.idle_grace_s = cfg.progress_every_steps, cfg.end_grace_s
        self.compression, self.report_path = cfg.compression, cfg.report_path
        discovery_s, flush_s, max_bytes = cfg.discovery_period_s, cfg.flush_period_s, cfg.max_bagfile_size
        self.period_ns = round(period_s * 1e9)
        self.last_step = round(duration_s * 1e9) // self.period_ns if duration_s > 0 else None
        self.finished = False
        self.exit_code = 0
        self.recent = RecentMessages(cv.repeat_window(self.mode, period_s))
        self.repeats = 0
        # The run's own topics are recorded only as their writers tagged them (el_msgs_shim.auth):
        # what a stranger on the domain publishes there is refused and counted per topic.
        self.auth = Authenticator(os.environ.get(cv.RUN_KEY_ENV) or None)
        self.unauthenticated: dict[str, int] = {}
        try:
            self.bag = BagWriter(Path(self.bag_dir), round(flush_s * 1e9), self.compression, continue_split=True,
                                 recent=self.recent, max_file_bytes=max_bytes)
        except (BagError, OSError) as exc:
            raise SystemExit(f"error: recorder: {exc}") from exc
        for part in self.bag.parts:
            print(f"recorder: continuing the bag after {part.name}" +
                  (f" (completed it: {part.repaired})" if part.repaired else ""), flush=True)
        if scenario and not self.bag.has_metadata(SCENARIO_RECORD):
            # The analysis reads only the bag: it carries the scenario it was run from (in the
            # first file that could hold it: a recorder killed at its start may have left one without).
            try:
                text = Path(scenario).read_text()
            except OSError as exc:
                raise SystemExit(f"error: recorder: cannot read the scenario {scenario}: {exc}") from exc
            self.bag.add_metadata(SCENARIO_RECORD, {"path": cfg.scenario_origin or scenario, "yaml": text,
                                                  "duration_s": repr(duration_s),
                                                  "mode": self.mode, "period_ns": str(self.period_ns)})
        self.subscriptions_by_topic: dict = {}
        self.readers: dict = {}   # topic -> (type, callback, QoS): what a subscription again needs
        # The sample streams the progress covers, each from where the earlier files end.
        streams = [cv.LEADER_TOPIC, *(t for i in self.agent_ids for t in (cv.state_topic(i), cv.estimate_topic(i)))]
        held = {t: stamp // self.period_ns for t, stamp in self.bag.last_stamps().items()
                if t in streams and stamp % self.period_ns == 0} if self.mode == "lockstep" else {}
        self.streams = RecordedStreams(streams, held)
        self._gaps_said_at = time.monotonic()
        self.reported_k = -1
        self.flushed_k = -1
        self.progress_pub = self.create_publisher(Header, RECORDER_PROGRESS_TOPIC, cv.RECORDER_PROGRESS_QOS)
        self.published = {RECORDER_PROGRESS_TOPIC: 0}
        if self.streams.complete_to >= 0:
            # What the earlier files hold, at once: when every writer was started again too, all
            # they send at first is repeats, which move no stream, and a leader that resumed a
            # history back would wait for a report for ever.
            self.report_progress()
        self.seen_publishers = False
        self.alone_since: float | None = None
        self.stop_deadline: float | None = None
        self.last_rx = 0.0
        self.create_timer(discovery_s, self.discover)
        self.create_timer(min(flush_s, 0.1), self.flush_if_due)
        self._still = (self.streams.complete_to, time.monotonic())   # (progress, since when) [step, s]
        if self.mode == "lockstep":
            self.create_timer(1.0, self.resubscribe_lagging)

    # -- discovery --
    def discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic == RECORDER_PROGRESS_TOPIC or topic in self.subscriptions_by_topic or len(types) != 1:
                continue
            # The publishers' QoS is asked for only once, for a topic not recorded yet.
            infos = [i for i in self.get_publishers_info_by_topic(topic) if i.node_name != self.get_name()]
            if infos:
                self.subscribe(topic, types[0], infos)
        # Every node has a /rosout and /parameter_events publisher, this one too: they say nothing
        # about whether the run is still going.
        # Nor does a plant's joint_states: an external plant (a robot's driver) outlives the run.
        any_publisher = any(sub.get_publisher_count() > 0 for topic, sub in self.subscriptions_by_topic.items()
                            if topic not in ("/rosout", "/parameter_events") and not pt.is_joint_states_topic(topic))
        if any_publisher:
            self.seen_publishers, self.alone_since = True, None
        elif self.seen_publishers:
            now = time.monotonic()
            alone_since = self.alone_since = self.alone_since or now
            # Messages the writers left behind in the readers' queues are still being taken (a
            # backlog after a flood): close only once none has come for the grace period.
            if now - max(alone_since, self.last_rx) >= self.idle_grace_s:
                print("recorder: every publisher is gone: closing the bag", flush=True)
                self.finished = True
        if self.stop_deadline is not None and time.monotonic() > self.stop_deadline:
            print(f"recorder: asked to stop and publishers still there after {STOP_GRACE_S:g} s: closing the bag",
                  flush=True)
            self.finished = True

    def subscribe(self, topic: str, type_name: str, infos) -> None:
        try:
            msg_type = import_message_type(type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().warning(f"not recording {topic}: type {type_name} is not installed here ({exc})")
            return
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        depth = max([1000] + [i.qos_profile.depth for i in infos])
        # Reliable topics are read with KEEP_ALL: a flood from a stranger then holds writers back
        # (reliable flow control) instead of pushing genuine samples out of the reader's queue.
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL if reliable else HistoryPolicy.KEEP_LAST, depth=depth,
                         reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        offered = [qos_dict(_policy_name(i.qos_profile.reliability), _policy_name(i.qos_profile.durability),
                            _policy_name(i.qos_profile.history), i.qos_profile.depth,
                            i.qos_profile.deadline.nanoseconds, i.qos_profile.lifespan.nanoseconds,
                            _policy_name(i.qos_profile.liveliness),
                            i.qos_profile.liveliness_lease_duration.nanoseconds) for i in infos]
        try:
            self.bag.add_topic(topic, type_name, offered)
        except BagError as exc:
            self.fail(str(exc))
            return
        track = topic in self.streams
        checked = self.auth.enabled and cv.authenticated_topic(topic)
        self.readers[topic] = (msg_type, functools.partial(self.on_message, topic, track=track, checked=checked), qos)
        self.subscribe_again(topic, first=True)
        self.get_logger().info(f"recording {topic} [{type_name}]")

    def subscribe_again(self, topic: str, first: bool = False) -> None:
        """A subscription to ``topic`` as :meth:`subscribe` made it (in place of the old one)."""
        if not first:
            self.destroy_subscription(self.subscriptions_by_topic[topic])
        msg_type, callback, qos = self.readers[topic]
        self.subscriptions_by_topic[topic] = self.create_subscription(msg_type, topic, callback, qos, raw=True)

    def resubscribe_lagging(self) -> None:
        """Lockstep: when the progress has stood still for RESUBSCRIBE_AFTER_S, the streams it
        waits for are subscribed to again, and their writers' histories deliver what the old
        subscription never handed over (as the agents do: under load a sample can fail to reach
        a reader, with no repair, when a dead process's lease runs out; the whole run would then
        wait for it). What comes twice is recorded once (RecentMessages)."""
        k, now = self.streams.complete_to, time.monotonic()
        if k != self._still[0] or (self.last_step is not None and k >= self.last_step):
            self._still = (k, now)
            return
        if now - self._still[1] < cv.RESUBSCRIBE_AFTER_S:
            return
        self._still = (k, now)
        lagging = [t for t, last in self.streams.last.items() if last == k and t in self.readers]
        for topic in lagging:
            self.subscribe_again(topic)
        if lagging:
            self.get_logger().warning(f"progress stood still at step {k} for {cv.RESUBSCRIBE_AFTER_S:g} s: "
                                      f"subscribed again to {', '.join(lagging)}")

    # -- messages --
    def on_message(self, topic: str, data: bytes, track: bool, checked: bool = False) -> None:
        if self.bag.closed:
            return
        if not pt.is_joint_states_topic(topic):
            # An external plant goes on publishing after the run: its states say nothing of
            # whether the run's writers have left messages behind.
            self.last_rx = time.monotonic()
        if checked:
            try:
                self.auth.check(topic, data)
            except cv.MessageError:
                self.unauthenticated[topic] = self.unauthenticated.get(topic, 0) + 1
                return
        if self.recent.seen(topic, data):
            # Already in the bag (a predecessor's file, or a resend): not written again, but it
            # is progress all the same. A restarted recorder whose streams' whole histories are
            # repeats would otherwise never report any, and the leader would wait for ever.
            self.repeats += 1
            stamp = leading_stamp_ns(data) if track else None
        else:
            try:
                stamp = self.bag.write(topic, data, wall_clock_ns())
            except BagError as exc:
                self.fail(str(exc))
                return
        # Only a stream's next sample moves it (el_core.recorded): the report never claims a
        # sample the bag lacks, a restarted writer's or recorder's gap included.
        if (track and self.mode == "lockstep" and stamp is not None and stamp % self.period_ns == 0
                and self.streams.add(topic, stamp // self.period_ns)):
            self.report_progress()

    def say_gaps(self) -> None:
        """Every 5 s while streams have samples past a gap: which samples the progress waits for."""
        gaps = self.streams.gaps()
        if not gaps or time.monotonic() - self._gaps_said_at < cv.STALL_REPORT_S:
            return
        self._gaps_said_at = time.monotonic()
        self.get_logger().warning("progress waits for samples the bag lacks: " + "; ".join(
            f"{topic} steps {a}..{b}" for topic, (a, b) in sorted(gaps.items())))

    def report_progress(self) -> None:
        k = self.streams.complete_to
        if k >= self.flushed_k + FLUSH_EVERY_STEPS:
            # What is not written yet is still in every writer's history: a recorder that dies
            # now and is started again gets all of it back (a lockstep run waits for it).
            self.flushed_k = k
            try:
                self.bag.flush(wall_clock_ns())
            except BagError as exc:
                self.fail(str(exc))
                return
        # The last step too: the leader of a recorded lockstep run paces on this alone.
        if k >= self.reported_k + self.report_every or (k > self.reported_k and (
                k % self.report_every == 0 or k == self.last_step)):
            self.reported_k = k
            self.progress_pub.publish(cv.encode_header_bytes(k * self.period_ns, cv.RECORDER_FRAME,
                                                             RECORDER_PROGRESS_TOPIC, self.auth))
            self.published[RECORDER_PROGRESS_TOPIC] += 1

    def flush_if_due(self) -> None:
        if self.bag.closed:
            return
        self.say_gaps()
        try:
            self.bag.flush_if_due(wall_clock_ns())
        except BagError as exc:
            self.fail(str(exc))

    def on_stop_request(self) -> None:
        """SIGINT/SIGTERM: keep recording until every publisher has left (they flush their last
        samples first), at most STOP_GRACE_S, then close the bag."""
        self.stop_deadline = time.monotonic() + STOP_GRACE_S
        print("recorder: asked to stop: recording until every publisher has left", flush=True)

    def fail(self, text: str) -> None:
        if self.exit_code == 0:
            # One line the launcher shows as the reason the run stopped.
            print(f"error: recorder: {text}", flush=True)
            self.get_logger().error(f"recorder: {text}; stopping the run")
        self.exit_code = 1
        self.finished = True

    def on_shutdown(self) -> None:
        try:
            self.bag.close()
        except BagError as exc:
            if self.exit_code == 0:
                print(f"error: recorder: closing the bag failed: {exc}", flush=True)
            self.exit_code = 1
        self.write_report(self.report(), self.report_path, verb="recorded", on_error=self._report_not_written)

    def report(self) -> dict:
        return {"node": "recorder", "published": self.published, "recorded": self.bag.recorded(),
                "repeats_not_recorded": self.repeats, "unauthenticated": self.unauthenticated,
                "usage": process_usage(), "bag": str(self.bag.path),
                "files": [p.name for p in self.bag.parts] + [self.bag.path.name], "exit_code": self.exit_code}

    @staticmethod
    def _report_not_written(exc: OSError, path: Path) -> None:
        # Not a failure of the recording: the counts are in the log line, the bag is closed.
        print(f"error: recorder: cannot write {path}: {exc.strerror or exc}", flush=True)



def main(args=None) -> None:
    raise SystemExit(spin_node(RecorderNode, args))


if __name__ == "__main__":
    main()
