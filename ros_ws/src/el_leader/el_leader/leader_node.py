"""The leader's ROS 2 node: publishes q0, dq0, ddq0 at every sample time.

In lockstep mode it also paces simulated time: it publishes sample k (and /clock t_k) only when
every agent has published its sample k - LOCKSTEP_WINDOW, so no node runs ahead without bound
and a slow node slows the run instead of being overrun.

In realtime mode it is the start barrier: an agent publishes its sample 0 once all its
publishers and subscriptions are matched; when the leader has sample 0 of every agent it
publishes on /el/start the wall-clock epoch of t = 0 (now + ``start_margin_s``), so that no agent
starts late because discovery was slow.
"""
from __future__ import annotations

import functools
import os
import time
from pathlib import Path

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from el_core.clock import wall_clock_ns
from el_core.journal import JournalError, StepLog
from el_core.node_config import LEADER_PARAMETERS, LeaderConfig, joints_of
from el_core.stamps import stamp_of
from el_msgs_shim import conventions as cv
from el_msgs_shim.auth import Authenticator
from el_msgs_shim.checks import MessageChecks
from el_msgs_shim.params import ThrottledWarning, declare_all
from el_msgs_shim.runtime import Finishable, process_usage, spin_node
from el_msgs_shim.start_rendezvous import StartResponder
from el_msgs_shim.starts import START_ENV

TICK_MARGIN_NS = 100_000   # a tick this long after t_k: a timer a little early would wait a whole period


class LeaderNode(MessageChecks, Finishable, Node):
    def __init__(self) -> None:
        super().__init__("leader")
        cfg = self.cfg = LeaderConfig.from_parameters(declare_all(self, LEADER_PARAMETERS))
        # The realtime epoch of t = 0: from the parameters, or chosen at the start barrier.
        self.start_wall_ns = cfg.start_wall_ns
        # The joint names each node's messages carry (the leader's and the agents' models').
        self.joints = {n: joints_of(cfg.team_joints, n) for n in (0, *cfg.agent_ids)}
        lockstep = cfg.mode == "lockstep"
        self.pub = self.create_publisher(JointState, cv.LEADER_TOPIC, cv.leader_writer_qos(cfg.mode, cfg.period_s))
        self.clock_pub = self.create_publisher(Clock, cv.CLOCK_TOPIC, cv.CLOCK_QOS) if lockstep else None
        self.start_pub = None if lockstep else self.create_publisher(Header, cv.START_TOPIC, cv.START_QOS)
        self.published = {cv.LEADER_TOPIC: 0, cv.CLOCK_TOPIC: 0} if lockstep else {cv.LEADER_TOPIC: 0,
                                                                                      cv.START_TOPIC: 0}
        self.warn = ThrottledWarning(self.get_logger(), time.monotonic_ns)
        # Tags what the leader publishes; refuses progress and samples its run's key did not tag.
        self.auth = Authenticator(os.environ.get(cv.RUN_KEY_ENV) or None)
        # The other machines' launchers and `scripts/el ctl --run-file` learn the run's start here.
        start_id = os.environ.get(START_ENV)
        self.start_responder = StartResponder(self, start_id, self.auth) if start_id and self.auth.enabled else None
        self.agent_progress = {i: -1 for i in cfg.agent_ids}
        self.next_k = 0
        self.journal = self._open_journal()
        self.logged_k = self.resumed_from = self.journal.last if self.journal is not None else None
        if self.resumed_from is not None and lockstep:
            self._resume(self.resumed_from)
        # Realtime: a leader started again after its start keeps the run's epoch and ticks on.
        journal = self.journal
        self.resumed_epoch = None if lockstep or journal is None else self._own_epoch()
        if self.resumed_epoch is not None and journal is not None:
            self.start_wall_ns = self.resumed_epoch
            self.published = {cv.LEADER_TOPIC: journal.past_count, cv.START_TOPIC: 1}
        self.finished = False
        self.exit_code = 0
        self.started = False
        self._create_subscriptions()
        self.start_timer = self.create_timer(0.01, self.try_start)
        # A lockstep run that stops moving says in the leader's log what it waits for: without
        # it a stalled run (a lost message, a node that never matched) is a silent hang.
        self._last_move_ns = time.monotonic_ns()
        self._moved_k = self.next_k
        self._reported_s = self._resubscribed_s = 0.0
        self._stall_timer = self.create_timer(1.0, self.report_stall) if lockstep else None

    def _open_journal(self) -> StepLog | None:
        """DIR/samples/leader.journal: the steps sent, the last writer history of them read."""
        if not self.cfg.journal_path:
            return None
        depth = cv.sample_writer_qos(self.cfg.mode, self.cfg.period_s).depth
        try:
            return StepLog(Path(self.cfg.journal_path), keep=depth - 1)
        except OSError as exc:
            # Started again it would find the same file: spin_node exits EXIT_WILL_NOT_RECOVER.
            raise JournalError(f"leader: cannot use its journal: {exc}") from exc

    def _own_epoch(self) -> int | None:
        """The epoch this run's leader chose before (its start file), None if it never did."""
        try:
            epoch = int(Path(self.cfg.start_path).read_text()) if self.cfg.start_path else 0
        except (OSError, ValueError):
            epoch = 0
        if epoch <= 0 and self.journal is not None and self.journal.past_count:
            raise JournalError(f"leader: its journal {self.cfg.journal_path} holds samples but its start file "
                               f"{self.cfg.start_path} no epoch: cannot rejoin the run's clock")
        return epoch if epoch > 0 else None

    def _resume(self, last: int) -> None:
        """A leader started again resumes a whole writer history before its last sample: the
        slowest agent is at most a window behind it, and what the recorder has not written yet
        was in the dead writer's history, which the new one so gets back (a recorder that died
        too takes it from there). The agents take the samples they already have as repeats (the
        recorder drops them). Progress comes from the writers' histories, each stream taken from
        where it is."""
        self.next_k = max(0, last - (cv.sample_writer_qos(self.cfg.mode, self.cfg.period_s).depth - 1))
        self.published = {t: self.next_k for t in self.published}
        if cv.CLOCK_TOPIC in self.published:   # /clock went out at k = 0, every, 2 every, ... < next_k
            self.published[cv.CLOCK_TOPIC] = -(-self.next_k // self.cfg.clock_every_steps)
        self.get_logger().info(f"resuming at sample {self.next_k}: its last sample sent was {last}")

    def _create_subscriptions(self) -> None:
        """Lockstep: the agents' progress paces; realtime: sample 0 of each agent is the start
        barrier. A recorded lockstep run paces on the recorder's progress alone: it has every
        agent's samples up to the step it reports, so reading the agents' samples as well would
        only cost a delivery per agent and step."""
        self.recorder_k = None
        self.subs = []
        if self.cfg.mode == "lockstep" and self.cfg.wait_for_recorder:
            self.recorder_k = -1
            self.subs.append(self.create_subscription(Header, cv.RECORDER_PROGRESS_TOPIC, self.on_recorder,
                                                      cv.RECORDER_PROGRESS_QOS, raw=True))
        else:
            # Transient local: an agent starts once its writer has the subscribers it counts,
            # and a neighbour's reader can be one of them before this one matched; the history
            # has the samples this one would otherwise never see.
            self.subs = [self.create_subscription(JointState, cv.state_topic(i),
                                                  functools.partial(self.on_agent, i),
                                                  cv.SAMPLE_LATE_READER_QOS, raw=True)
                         for i in self.cfg.agent_ids]

    def try_start(self) -> None:
        if self.resumed_epoch is not None:
            self.rejoin_clock()
            return
        if self.pub.get_subscription_count() < self.cfg.expected_subscribers:
            return
        if any(s.get_publisher_count() == 0 for s in self.subs):
            return
        if self.clock_pub is not None and self.clock_pub.get_subscription_count() < self.cfg.expected_clock_subscribers:
            return
        if self.start_pub is not None:   # realtime
            if min(self.agent_progress.values()) < 0:
                return
            # Matched from this side too: an agent that knows of /el/start before the leader knows
            # of its reader would wait for the repair of a lost discovery message, which over a
            # lossy link may never come.
            if self.start_pub.get_subscription_count() < len(self.agent_progress):
                return
            if self.start_wall_ns <= 0:
                self.start_wall_ns = wall_clock_ns() + round(self.cfg.start_margin_s * 1e9)
            self.start_pub.publish(self.start_message())
            self.published[cv.START_TOPIC] += 1
            self.write_start()
            self.get_logger().info(f"realtime start: t = 0 at wall clock {self.start_wall_ns} ns")
            # The agents' samples are not needed any more; reading them would only cost CPU.
            for sub in self.subs:
                self.destroy_subscription(sub)
            self.subs = []
        self.started = True
        self.start_timer.cancel()
        if self.cfg.mode == "realtime":
            self.align_ticks()
        else:
            self.pace()

    def align_ticks(self) -> None:
        """Realtime: tick just after each t_k of the epoch, so that sample k goes out at t_k and
        not up to a period later (the other machines read their clock's offset from that,
        el_core.clock): one timer to the next t_k, then a periodic one from there."""
        period = self.cfg.period_ns
        now = wall_clock_ns()
        k_next = max(0, -(-(now - self.start_wall_ns) // period))
        delay_ns = self.start_wall_ns + k_next * period + TICK_MARGIN_NS - now

        def first() -> None:
            self.destroy_timer(self.align_timer)
            self.create_timer(self.cfg.period_s, self.realtime_tick)
            self.realtime_tick()
        self.align_timer = self.create_timer(max(delay_ns, 1000) / 1e9, first)

    def publish(self, k: int) -> None:
        if self.stopping:
            return  # asked to finish: a sample sent now could leave unacknowledged
        if self.journal is not None and (self.logged_k is None or k > self.logged_k):
            self.journal.append(k)
            self.logged_k = k
        self.send(k)
        self.published[cv.LEADER_TOPIC] += 1
        if self.clock_pub is not None and (k % self.cfg.clock_every_steps == 0 or k == self.cfg.steps):
            self.clock_pub.publish(cv.encode_clock(k * self.cfg.period_ns))
            self.published[cv.CLOCK_TOPIC] += 1

    def send(self, k: int) -> None:
        """Sample k on the leader's topic (the same bytes each time: a repeat is recorded once)."""
        t, tr = k * self.cfg.period_s, self.cfg.trajectory
        stamp = stamp_of(k * self.cfg.period_ns, self.start_wall_ns if self.cfg.mode == "realtime" else 0)
        self.pub.publish(cv.encode_joint_bytes(0, stamp, tr.position(t), tr.velocity(t), tr.acceleration(t),
                                               self.joints[0], self.auth, cv.LEADER_TOPIC))

    def rejoin_clock(self) -> None:
        """Realtime, started again: the epoch on /el/start and the last writer history of
        samples once more (what the recorder, itself perhaps started again, has not written may
        have died in the old writers), then ticks on from now; the ticks missed are skipped."""
        assert self.start_pub is not None and self.journal is not None   # a realtime leader that resumed
        self.start_pub.publish(self.start_message())
        for k in self.journal.past:
            self.send(k)
        self.next_k = self.resumed_from + 1 if self.resumed_from is not None else 0
        for sub in self.subs:   # the start barrier is long passed
            self.destroy_subscription(sub)
        self.subs = []
        self.started = True
        self.start_timer.cancel()
        self.get_logger().info(f"rejoining the run's clock (t = 0 at wall clock {self.start_wall_ns} ns): sent "
                               f"its last {len(self.journal.past)} samples again")
        self.align_ticks()

    def start_message(self) -> bytes:
        return cv.encode_header_bytes(self.start_wall_ns, cv.START_FRAME, cv.START_TOPIC, self.auth)

    def write_start(self) -> None:
        """The epoch for the launcher (DIR/run.json): written whole, then renamed."""
        if not self.cfg.start_path:
            return
        path = Path(self.cfg.start_path)
        try:
            path.with_suffix(".tmp").write_text(f"{self.start_wall_ns}\n")
            path.with_suffix(".tmp").replace(path)
        except OSError as exc:
            self.get_logger().warning(f"the start cannot be written to {path}: {exc.strerror or exc}")

    def on_agent(self, agent_id: int, msg: bytes) -> None:
        k = self.checked(cv.state_topic(agent_id), msg, lambda m: cv.step_of(
            cv.decode_joint_bytes(m, agent_id, True, self.joints[agent_id]).stamp_ns, self.cfg.period_ns))
        if k is None:
            return
        # An agent publishes k = 0, 1, 2, ... in order: only the next one is progress, so a stray
        # sample stamped ahead cannot make the leader run past what the agents will accept.
        last = self.agent_progress[agent_id]
        if k == last + 1 or (last < 0 and self.resumed_from is not None and 0 <= k <= self.resumed_from + 1):
            self.agent_progress[agent_id] = k
        self.pace()

    def on_recorder(self, msg: bytes) -> None:
        k = self.checked(cv.RECORDER_PROGRESS_TOPIC, msg,
                         lambda m: cv.decode_header_bytes(m, cv.RECORDER_FRAME) // self.cfg.period_ns)
        if k is None:
            return
        if self.recorder_k is None or k > self.recorder_k:
            self.recorder_k = k
            self.pace()

    def pace(self) -> None:
        if not self.started or self.cfg.mode != "lockstep":
            return
        if self.recorder_k is not None:
            # The recorder reports every few steps; it may lag by that much more than an agent.
            agents_reached = self.recorder_k
            slowest = self.recorder_k + cv.RECORDER_PROGRESS_EVERY
        else:
            agents_reached = slowest = min(self.agent_progress.values())
        while self.next_k <= self.cfg.steps and self.next_k <= slowest + self.cfg.window:
            self.publish(self.next_k)
            self.next_k += 1
        if agents_reached >= self.cfg.steps:
            self.finish_after_acks([p for p in (self.pub, self.clock_pub) if p is not None], recorded=self.cfg.recorded)

    def waiting_for(self) -> str:
        """What the leader needs before it can send its next sample, in words."""
        if not self.started:
            parts = [f"{self.pub.get_subscription_count()} of {self.cfg.expected_subscribers} subscribers of "
                     f"{cv.LEADER_TOPIC}"]
            if self.clock_pub is not None:
                parts.append(f"{self.clock_pub.get_subscription_count()} of {self.cfg.expected_clock_subscribers} "
                             f"subscribers of {cv.CLOCK_TOPIC}")
            parts += [f"no publisher of {s.topic_name}" for s in self.subs if s.get_publisher_count() == 0]
            return "the start: " + ", ".join(parts)
        if self.recorder_k is not None:
            behind = {"recorder": self.recorder_k}
        else:
            behind = {f"agent_{i}": k for i, k in self.agent_progress.items() if k + self.cfg.window < self.next_k}
        return f"sample {self.next_k} waits for " + ", ".join(f"{n} (at sample {k})" for n, k in behind.items())

    def report_stall(self) -> None:
        now = time.monotonic_ns()
        if self.next_k != self._moved_k or self.next_k > self.cfg.steps:
            self._moved_k, self._last_move_ns = self.next_k, now
            self._reported_s = self._resubscribed_s = 0.0
            return
        waited = (now - self._last_move_ns) / 1e9
        if self.started and self.recorder_k is not None and waited - self._resubscribed_s >= cv.RESUBSCRIBE_AFTER_S:
            # As the agents do (el_agent.agent_node.resubscribe): the recorder's last report
            # comes again from its writer's history, if the old subscription never handed it over.
            self._resubscribed_s = waited
            self.destroy_subscription(self.subs.pop(0))
            self.subs.insert(0, self.create_subscription(Header, cv.RECORDER_PROGRESS_TOPIC, self.on_recorder,
                                                         cv.RECORDER_PROGRESS_QOS, raw=True))
        if waited - self._reported_s >= cv.STALL_REPORT_S:
            self._reported_s = waited
            self.get_logger().warning(f"no progress for {waited:.0f} s: {self.waiting_for()}")

    def realtime_tick(self) -> None:
        k = (wall_clock_ns() - self.start_wall_ns) // self.cfg.period_ns
        if k > self.cfg.steps:
            self.finish_after_acks([p for p in (self.pub, self.start_pub) if p is not None], recorded=self.cfg.recorded)
            return
        if k >= self.next_k:
            self.publish(k)
            self.next_k = k + 1

    def stop_publishers(self) -> list:
        return [p for p in (self.pub, self.clock_pub, self.start_pub) if p is not None]

    def report(self) -> dict:
        return {"node": "leader", "published": self.published, "unauthenticated": self.unauthenticated,
                "usage": process_usage(),
                "resumed_from_step": self.resumed_from,
                "start_queries": ({"answered": self.start_responder.answered, "dropped": self.start_responder.dropped}
                                  if self.start_responder else None)}

    def on_shutdown(self) -> None:
        self.write_report(self.report(), self.cfg.report_path)


def main(args=None) -> None:
    raise SystemExit(spin_node(LeaderNode, args))


if __name__ == "__main__":
    main()
