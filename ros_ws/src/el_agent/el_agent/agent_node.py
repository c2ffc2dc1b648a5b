"""The follower agent's ROS 2 node: parameters to a :class:`FollowerCore`, messages to arrays,
one deterministic step, arrays to messages. All mathematics is in the ROS-free modules."""
from __future__ import annotations

import errno
import functools
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from el_agent.live_gains import on_set_parameters, resume_gains
from el_agent.plant_link import PlantLink, declared_law, plant_driver
from el_core.agent_protocol import EarlyMessages, MarkerQueue, StallWatch, StartState
from el_core.clock import wall_clock_ns
from el_core.drivers import LockstepDriver, RealtimeDriver, StepDriver
from el_core.follower import AgentSample, FollowerCore, SkeletonCore
from el_core.graphs import segments
from el_core.inbox import (
    ConflictingSample,
    Inbox,
    RejectedSample,
    in_edges_at,
    next_change_ns,
    streams_needed,
)
from el_core.journal import JournalError, SampleJournal, journal_arrays
from el_core.node_config import (
    AGENT_PARAMETERS,
    AgentConfig,
    joints_of,
)
from el_core.outside_plant import OutsidePlantCore
from el_core.scene import World, tracking_errors
from el_core.stamps import stamp_of
from el_msgs_shim import conventions as cv
from el_msgs_shim.auth import Authenticator
from el_msgs_shim.checks import MessageChecks
from el_msgs_shim.diagnostics import decode_topology, topology_from_update, topology_mismatch
from el_msgs_shim.drawing import ArmMarkers, arm_topic, encode_errors_bytes, errors_topic
from el_msgs_shim.operator import OPEN_CONTROL_ENV, TOKEN_PARAMETER, OperatorGate
from el_msgs_shim.params import SealedSets, ThrottledWarning, declare, declare_all
from el_msgs_shim.runtime import EXIT_WILL_NOT_RECOVER, Finishable, process_usage, spin_node

EARLY_MAX = 1024
"""Realtime: samples kept while /el/start has not come (a few periods of every stream)."""


class AgentNode(MessageChecks, Finishable, Node):
    """Agent i: simulates its arm, runs its observer and controller, talks only over topics."""

    def __init__(self) -> None:
        super().__init__("agent")
        cfg = self.cfg = AgentConfig.from_parameters(declare_all(self, AGENT_PARAMETERS))
        self.agent_id, self.mode, self.period_ns, self.steps = cfg.agent.agent_id, cfg.mode, cfg.period_ns, cfg.steps
        self.world = World.for_reach(cfg.world_reach)
        self.model = cfg.agent.model
        self.joints = cfg.agent.model.joint_names
        self.samples_path, self.report_path = cfg.samples_path, cfg.report_path
        self.run_key = os.environ.get(cv.RUN_KEY_ENV) or None
        # Tags what this agent publishes and refuses what its peers' key did not tag (el_msgs_shim.auth).
        self.auth = Authenticator(self.run_key)
        self.state_topic, self.estimate_topic = cv.state_topic(self.agent_id), cv.estimate_topic(self.agent_id)
        # Realtime stamps are wall-clock times from the epoch of t = 0 (el_core.stamps); until
        # /el/start says it, what comes stamped on the wall clock waits in ``early``.
        self.epoch_ns = cfg.start_wall_ns if self.mode == "realtime" else 0
        self.early: EarlyMessages[tuple[bytes, int, bool]] = EarlyMessages(EARLY_MAX)
        # Every topology update is checked against the scenario's schedule (the manager's own).
        self.expected_topology = {g.from_ns: g for g in segments(cfg.schedule, round(cfg.duration_s * 1e9))}
        # Every neighbour stream any graph of the scenario can bring (realtime reads them all).
        self.possible_streams = {(kind, e.source) for kind, graphs in (("state", cfg.schedule.sensing),
                                                                      ("estimate", cfg.schedule.estimate))
                                 for g in graphs for e in g.edges if e.target == self.agent_id and e.source != 0}
        # The furthest a genuine sample can be ahead of this agent's step (el_core.inbox).
        self.horizon = cv.lockstep_horizon(cfg.window)
        # A restarted agent's new writers get the whole history the dead ones had, from the journal:
        # what the recorder has not written yet is in the writers' histories (el_recorder), and a
        # recorder that died meanwhile gets it from there too (a neighbour takes a horizon at most).
        self.resend = cv.sample_writer_qos(self.mode, cfg.period_s).depth - 1
        a = cfg.agent
        # A plant outside the process (el_core.outside_plant): the agent keeps the observer and the law.
        self.plant = (PlantLink(self, a.agent_id, self.joints, a.process, self.mode,
                                self.period_ns * a.control_steps // cfg.substeps) if a.process != "node" else None)
        law = self.law = declared_law(self, cfg)
        self.core = (OutsidePlantCore(a, cfg.controller, cfg.observer, cfg.period_s, cfg.substeps, law)
                     if self.plant is not None else (SkeletonCore if cfg.skeleton else FollowerCore)(
            a.agent_id, a.model, a.disturbance, a.q0, a.dq0, a.r_hat0, a.v_hat0, cfg.controller, cfg.observer,
            cfg.period_s, cfg.substeps, a.effort_limit, a.engine, a.control_steps, law))
        resume = self._resume()
        self.resumed_from = resume.k if resume is not None else None
        self.driver = self._driver(resume is not None)
        self.warn = ThrottledWarning(self.get_logger(), time.monotonic_ns)
        self.finished = False
        self.exit_code = 0
        # Per topic: the state and the estimate topic each carry every sample; a restarted agent
        # counts what it sent before too (it sends its resume point again).
        self.published_samples = self.journal.past_count - 1 if self.journal and resume is not None else 0
        self.conflicts = 0          # two different samples for one step and sender: a second writer
        self.forged_topologies = 0  # updates on /el/topology that are not the scenario's
        self.started = False
        self._create_publishers(resume)
        self._create_subscriptions()
        self._create_timers()

    def _resume(self) -> AgentSample | None:
        """A journal left by an earlier process of this agent: resume from its last sample, its gains then."""
        try:
            # What a resumed agent reads of its past: the samples it sends again and those of
            # the markers it draws again (_create_publishers, try_start).
            keep = self.resend + 1 + 4 * max(self.cfg.arm_every, 1)
            self.journal = (SampleJournal(Path(self.cfg.journal_path), self.agent_id, self.model.dof, keep=keep,
                                          limited=self.cfg.agent.effort_limit is not None,
                                          law_state=self.core.law_state_size) if self.cfg.journal_path else None)
        except (OSError, JournalError) as exc:
            # Started again it would find the same file: spin_node exits EXIT_WILL_NOT_RECOVER.
            raise JournalError(f"agent_{self.agent_id}: cannot use its journal: {exc}") from exc
        self.mu = self.cfg.controller.mu
        resume = self.journal.resume_point() if self.journal else None
        if resume is None or self.journal is None:
            return None
        self.core.resume(resume)
        if self.journal.past_gain_changes:
            resume_gains(self, self.journal.past_gain_changes[-1])
        self.get_logger().info(f"resuming from its sample {resume.k} (t = {resume.k * self.cfg.period_s:g} s), "
                               f"journal {self.journal.path}")
        return resume

    def _driver(self, rejoin: bool) -> StepDriver:
        """Chosen once: nothing after this asks which mode runs."""
        if self.plant is not None and isinstance(self.core, OutsidePlantCore):
            return plant_driver(self, self.core, self.plant)
        if self.mode == "realtime":
            return RealtimeDriver(self.core, self.steps, self.mu, self.publish, self.finish, self.period_ns,
                                  self.cfg.stale_periods, self.cfg.start_wall_ns, rejoin=rejoin,
                                  compensate=self.cfg.delay.compensate)
        return LockstepDriver(self.core, self.steps, self.mu, self.publish, self.finish,
                              Inbox(self.agent_id, self.period_ns, self.horizon, next_step=self.core.k,
                                    delay=self.cfg.delay))

    def _create_publishers(self, resume: AgentSample | None) -> None:
        cfg = self.cfg
        self.gains_pub = self.create_publisher(DiagnosticArray, cv.gains_topic(self.agent_id), cv.GAINS_QOS)
        self.gain_changes: list[dict] = list(self.journal.past_gain_changes) if self.journal else []
        for change in self.gain_changes:
            # Again on the new writer's history, for late joiners; the recorder drops repeats.
            self.gains_pub.publish(self.gains_message(change["k"], change))
        # An operator's gain change is taken only sealed with the run's key (el_msgs_shim.operator).
        declare(self, TOKEN_PARAMETER, "", "the run key's seal of an operator's change (scripts/el ctl makes it)",
                live=True)
        self.gate = OperatorGate(self.get_name(), self.run_key, os.environ.get(OPEN_CONTROL_ENV) == "1",
                                 seen=(c["nonce"] for c in self.gain_changes if c.get("nonce")))
        self.seals = SealedSets(self.gate)
        self.add_pre_set_parameters_callback(self.seals.unseal)
        self.add_on_set_parameters_callback(functools.partial(on_set_parameters, self, self.law))
        qos = cv.sample_writer_qos(self.mode, cfg.period_s)
        self.state_pub = self.create_publisher(JointState, cv.state_topic(self.agent_id), qos)
        self.estimate_pub = self.create_publisher(JointState, cv.estimate_topic(self.agent_id), qos)
        self.commanded_pub = (self.create_publisher(JointState, cv.commanded_topic(self.agent_id), qos)
                              if cfg.agent.effort_limit is not None else None)
        # Markers and errors every arm_every samples; the leader's sample of those steps, as received.
        self.arm_every = self.cfg.arm_every
        # Drawings wait for the leader's pose of their step (el_core.agent_protocol.MarkerQueue).
        self.drawings: MarkerQueue[AgentSample] = MarkerQueue(self.arm_every)
        self.arm_markers = ArmMarkers(self.agent_id, len(self.model.link_points(cfg.agent.q0)))
        self.edge_points: dict[tuple, tuple] = {}
        self.arm_pub = (self.create_publisher(MarkerArray, arm_topic(self.agent_id), cv.SAMPLE_QOS)
                        if self.arm_every else None)
        self.errors_pub = (self.create_publisher(JointState, errors_topic(self.agent_id), cv.SAMPLE_QOS)
                           if self.arm_every else None)
        if resume is not None and self.journal is not None:
            # Markers of the steps sent again are drawn again, as the dead writer's history held
            # them (the leader's history is deep enough for their ghosts).
            self.drawings.resume(resume.k, self.resend, {p.k: p for p in self.journal.past})

    def _create_subscriptions(self) -> None:
        # The leader's samples pace every step: always read. A neighbour's stream is read only
        # while an edge from it is in force or announced (follow_topology). In lockstep all these
        # readers are transient local, so one matched late still gets every sample it needs from
        # the writer's history (deeper than the lockstep window): the leader starts once its
        # writer sees every agent's reader, which may not yet know the writer.
        late = self.resumed_from is not None or self.mode == "lockstep"
        self.leader_sub = self.create_subscription(
            JointState, cv.LEADER_TOPIC, self.on_leader, cv.SAMPLE_LATE_READER_QOS if late else cv.SAMPLE_READER_QOS,
            raw=True)
        self.subs: list[Subscription] = [self.leader_sub]
        self.neighbour_subs: dict[tuple[str, int], Subscription] = {}
        self.recheck_ns: int | None = None   # the next time a held topology begins or ends
        self.topology_seen = False
        self.subs.append(self.create_subscription(DiagnosticArray, cv.TOPOLOGY_TOPIC, self.on_topology,
                                                  cv.TOPOLOGY_READER_QOS))
        if self.driver.tick_period_ns is not None:
            self.subs.append(self.create_subscription(Header, cv.START_TOPIC, self.on_start, cv.START_QOS, raw=True))

    def _create_timers(self) -> None:
        self.tick_timer: Timer | None = None
        self.start_timer = self.create_timer(0.01, self.try_start)
        if self.cfg.progress_path:
            self.progress_path = Path(self.cfg.progress_path)
            self.create_timer(0.25, self.write_progress)
        # A step that does not come: after cv.RESUBSCRIBE_AFTER_S the streams it waits for are
        # subscribed to again, every 5 s the log says what it waits for (a stalled run is
        # otherwise a silent hang).
        self.stall = StallWatch(cv.RESUBSCRIBE_AFTER_S, cv.STALL_REPORT_S, self.core.k, time.monotonic())
        self.create_timer(1.0, self.check_stall)

    # -- start: publish sample 0 only once every subscriber is matched, so nothing is lost --
    def stamp(self, k: int) -> int:
        """The header stamp of sample k [ns] (el_core.stamps). Step 0 is stamped 0 wherever it
        is sent: in realtime it first went out before the epoch, and a restarted agent's resend
        must be the same bytes (the recorder keeps one)."""
        return stamp_of(k * self.period_ns, self.epoch_ns) if k else 0

    def try_start(self) -> None:
        if self.started or not self.may_start():
            return
        self.started = True
        self.start_timer.cancel()
        if self.resumed_from is not None and self.journal is not None:
            # The samples before the resume point may have died in the old writer's queue before
            # a neighbour had them (over a lossy link, likely): the new writer sends the last window
            # of them again; receivers take the ones they had as repeats, the recorder keeps one.
            for s in self.journal.past[-(self.resend + 1):-1]:
                t_ns = self.stamp(s.k)
                self.publish_sample_bytes(t_ns, s)
        elif self.plant is not None and isinstance(self.core, OutsidePlantCore):
            self.plant.initial_state(self.core)
        # Sample 0 tells the leader (the realtime start barrier) that this agent is matched.
        self.publish(self.core.sample())
        self.driver.begin()
        self.start_ticking()

    def start_state(self) -> StartState:
        return StartState(self.mode, self.steps, self.period_ns, self.resumed_from, self.epoch_ns)

    def may_start(self) -> bool:
        """Whether every endpoint it needs is there (el_core.agent_protocol.StartState.may_start)."""
        return self.start_state().may_start(wall_clock_ns(), self.topology_seen, lambda: (
            self.readers_matched() and self.writers_matched() and (self.plant is None or self.plant.matched())))

    def readers_matched(self) -> bool:
        """Whether its topics have the readers it waits for before its first sample."""
        expected_state = self.start_state().state_readers(self.cfg.expected_state_subscribers)
        return (self.state_pub.get_subscription_count() >= expected_state
                and self.estimate_pub.get_subscription_count() >= self.cfg.expected_estimate_subscribers
                and all(p.get_subscription_count() >= self.cfg.expected_arm_subscribers
                        for p in (self.arm_pub, self.errors_pub) if p is not None))

    def writers_matched(self) -> bool:
        """Whether the leader, and the neighbours it subscribed to, have a writer matched."""
        return (all(s.get_publisher_count() > 0 for s in self.subs if s.topic_name != cv.TOPOLOGY_TOPIC)
                and all(s.get_publisher_count() > 0 for s in self.neighbour_subs.values()))

    def on_start(self, msg: bytes) -> None:
        epoch = self.checked(cv.START_TOPIC, msg, cv.decode_start_bytes)
        if epoch is None:
            return
        self.driver.set_epoch(epoch)
        if self.epoch_ns <= 0:
            self.epoch_ns = epoch
            for msg_bytes, sender, with_effort in self.early.release():
                if sender == 0:
                    self.on_leader(msg_bytes)
                elif with_effort:
                    self.on_state(sender, msg_bytes)
                else:
                    self.on_estimate(sender, msg_bytes)
        self.start_ticking()

    def start_ticking(self) -> None:
        period_ns = self.driver.tick_period_ns
        if self.tick_timer is None and period_ns is not None and self.driver.ready_to_tick():
            self.tick_timer = self.create_timer(period_ns / 1e9, self.tick)

    def tick(self) -> None:
        # No more ticks after the last step: they would count in the achieved rate.
        if self.driver.tick(wall_clock_ns()) and self.tick_timer is not None:
            self.tick_timer.cancel()

    def publish(self, s: AgentSample) -> None:
        if self.stopping:
            return  # asked to finish: a sample sent now could leave unacknowledged
        t_ns = s.k * self.period_ns
        stamp = self.stamp(s.k)
        if not all(map(math.isfinite, (*s.q, *s.dq, *s.effort, *s.r_hat, *s.v_hat, *s.commanded))):
            self.fail_diverged(s)
            return
        if self.journal is not None:
            try:
                self.journal.append(s)
            except OSError as exc:
                self.fail_on_disk(exc, self.journal.path)
        self.publish_sample_bytes(stamp, s)
        self.published_samples += 1
        if self.recheck_ns is not None and t_ns >= self.recheck_ns:
            self.follow_topology()
        if self.drawings.draws(s.k):
            # The leader's sample k may come after this agent's: then the marker waits for it.
            self.drawings.add_sample(s.k, s)
            self.publish_arms()

    def publish_sample_bytes(self, stamp: int, s: AgentSample) -> None:
        """Sample s on the state and the estimate topic, tagged, stamped ``stamp`` [ns]."""
        # Serialized by el_msgs_shim.cdr: building JointState objects was a measured part of each step.
        self.state_pub.publish(cv.encode_joint_bytes(self.agent_id, stamp, s.q, s.dq, s.effort, self.joints,
                                                     self.auth, self.state_topic))
        self.estimate_pub.publish(cv.encode_joint_bytes(self.agent_id, stamp, s.r_hat, s.v_hat, (), self.joints,
                                                        self.auth, self.estimate_topic))
        if self.commanded_pub is not None:
            self.commanded_pub.publish(cv.encode_joint_bytes(self.agent_id, stamp, s.q, s.dq, s.commanded,
                                                             self.joints, self.auth, cv.commanded_topic(self.agent_id)))

    def gains_message(self, k: int, change: dict):
        """The live gain change from step k, tagged when the run has a key."""
        return cv.encode_gains_bytes(self.agent_id, self.stamp(k), change, self.auth)

    def publish_arms(self) -> None:
        """Markers and errors of every drawing due (MarkerQueue.due); one without the leader's
        pose goes without ghost and with empty errors."""
        for k, s, leader in self.drawings.due():
            assert self.arm_pub is not None and self.errors_pub is not None   # drawing is on: both exist
            t_ns, stamp = k * self.period_ns, self.stamp(k)
            self.arm_pub.publish(self.arm_markers.update(
                stamp, self.world.placed(self.agent_id, self.model.link_points(s.q)),
                self.world.placed(self.agent_id, self.model.link_points(leader[0])) if leader is not None else [],
                self.edges_in_force(t_ns)))
            pos, vel = tracking_errors(s.q, s.dq, s.r_hat, s.v_hat, *leader) if leader is not None else ([], [])
            self.errors_pub.publish(encode_errors_bytes(self.agent_id, stamp, pos, vel, self.joints, self.auth))

    def edges_in_force(self, t_ns: int) -> dict:
        """The drawn arcs of the edges into this agent at ``t_ns`` (el_core.scene), per family."""
        out = {}
        for family, sources in in_edges_at(self.driver.topologies(), self.agent_id, t_ns).items():
            key = (family, sources)
            if key not in self.edge_points:
                if len(self.edge_points) >= 64:
                    self.edge_points.clear()
                self.edge_points[key] = tuple(self.world.edge_segments(sources, self.agent_id, family))
            out[family] = self.edge_points[key]
        return out

    def write_progress(self) -> None:
        # Written whole and renamed, so that the launcher's watchdog never reads half a number.
        tmp = self.progress_path.with_suffix(".progress.tmp")
        try:
            tmp.write_text(repr(self.core.k * self.period_ns / 1e9))
            tmp.replace(self.progress_path)
        except OSError as exc:
            self.fail_on_disk(exc, self.progress_path)

    def check_stall(self) -> None:
        silent = self.plant.silence(self.core.k, self.steps) if self.plant is not None and not self.finished else None
        if silent is not None:
            print(f"error: agent_{self.agent_id}: {silent}", flush=True)
            self.exit_code, self.finished = 1, True
            return
        why = self.driver.waiting_for()
        again, waited = self.stall.poll(self.core.k, time.monotonic(), why is not None)
        if again:
            self.resubscribe(self.driver.missing())
        if waited is not None:
            subs = ", ".join(f"{kind} {j} ({s.get_publisher_count()} writers)"
                             for (kind, j), s in sorted(self.neighbour_subs.items()))
            self.get_logger().warning(f"no step for {waited:.0f} s: {why}; subscribed to {subs}")

    def fail_on_disk(self, exc: OSError, path: Path) -> None:
        """A file of the run cannot be written (a full disk): one line, then stop."""
        if self.exit_code == 0:
            what = "is full" if exc.errno == errno.ENOSPC else f"cannot be written ({exc.strerror or exc})"
            print(f"error: agent_{self.agent_id}: the disk of {path.parent} {what}: stopping at step "
                  f"{self.core.k}; the samples sent so far are in the bag", flush=True)
        self.exit_code = 1
        self.finished = True

    def fail_diverged(self, s: AgentSample) -> None:
        """The plant's state left the finite numbers: no receiver would take the sample (they refuse
        NaN), so the run would only wait; one line instead, then stop."""
        if self.exit_code == 0:
            print(f"error: agent_{self.agent_id}: its state is not finite at t = {s.k * self.cfg.period_s:g} s: the "
                  f"arm diverged (a physics step of {self.cfg.period_s / self.cfg.substeps:g} s too coarse for its "
                  "gains, or gains that destabilise it; scripts/el gains SCENARIO says which step they need)",
                  flush=True)
        self.exit_code = EXIT_WILL_NOT_RECOVER   # resumed from its last sample it would diverge again
        self.finished = True

    # -- message callbacks: decode and validate, then hand to the driver --
    def _decode(self, msg: bytes, sender: int, with_effort: bool, topic_of):
        topic = topic_of(sender)
        joints = joints_of(self.cfg.team_joints, sender)
        sample = self.checked(topic, msg, lambda m: cv.decode_joint_bytes(m, sender, with_effort, joints))
        if sample is None:
            return None, None
        if self.epoch_ns <= 0 and sample.stamp_ns != 0 and self.mode == "realtime":
            # Sent after t = 0 by a peer that had /el/start before this agent: handed on again
            # by on_start (the sender and the effort flag say which callback).
            if not self.early.hold((msg, sender, with_effort)):
                self.drop("early", f"on {topic}: a sample before /el/start came")
            return None, None
        try:
            return sample, cv.step_of(sample.stamp_ns, self.period_ns, self.epoch_ns)
        except cv.MessageError as exc:
            self.refuse(topic, exc)
            return None, None

    def on_leader(self, msg: bytes) -> None:
        sample, k = self._decode(msg, 0, True, cv.state_topic)
        if sample is not None:
            # Only for drawing the ghost; bounded, and forgotten once drawn.
            if self.drawings.add_leader(k, (sample.position, sample.velocity), self.core.k):
                self.publish_arms()
            self._hand(self.driver.on_leader, k, sample.position, sample.velocity)

    def on_state(self, sender: int, msg: bytes) -> None:
        sample, k = self._decode(msg, sender, True, cv.state_topic)
        if sample is not None:
            self._hand(self.driver.on_state, sender, k, sample.position, sample.velocity)

    def on_estimate(self, sender: int, msg: bytes) -> None:
        sample, k = self._decode(msg, sender, False, cv.estimate_topic)
        if sample is not None:
            self._hand(self.driver.on_estimate, sender, k, sample.position, sample.velocity)

    def _hand(self, hook, *args) -> None:
        try:
            hook(*args)
        except ConflictingSample as exc:
            self.conflicts += 1
            self.drop("conflict", str(exc))
        except RejectedSample as exc:
            self.drop("rejected", str(exc))

    def on_topology(self, msg: DiagnosticArray) -> None:
        try:
            update = decode_topology(msg, self.cfg.n_followers)
        except cv.MessageError as exc:
            self.drop("malformed", f"on {cv.TOPOLOGY_TOPIC}: {exc}")
            return
        why = topology_mismatch(update, self.expected_topology, self.run_key)
        if why is not None:
            self.forged_topologies += 1
            self.drop("forged", f"on {cv.TOPOLOGY_TOPIC}: not the scenario's topology: {why}")
            return
        self._hand(self.driver.on_topology, topology_from_update(update))
        self.topology_seen = True
        self.follow_topology()

    def follow_topology(self) -> None:
        """Subscribe to the neighbours of the topologies held from the next step on, and to no
        other: make before break (el_core.inbox.streams_needed)."""
        if self.mode == "realtime":
            # Every possible in-neighbour, once: a subscription made during a realtime run takes
            # its writer's history in one burst, which made the ticks late (measured, 200 Hz:
            # p99 lateness 8-32 ms against 4 ms, and edges missing data at each switch).
            for kind, j in sorted(self.possible_streams - self.neighbour_subs.keys()):
                self.subscribe(kind, j)
            return
        t_ns = self.core.k * self.period_ns
        held = self.driver.topologies()
        wanted = streams_needed(held, self.agent_id, t_ns)
        for kind, j in sorted(wanted - self.neighbour_subs.keys()):
            self.subscribe(kind, j)
        for key in self.neighbour_subs.keys() - wanted:
            self.destroy_subscription(self.neighbour_subs.pop(key))
        self.recheck_ns = next_change_ns(held, t_ns)

    def subscribe(self, kind: str, j: int) -> None:
        """A (new) transient-local subscription to neighbour j's ``kind`` stream, joined afresh."""
        self.driver.join(j, kind)
        if kind == "state":
            topic, callback = cv.state_topic(j), functools.partial(self.on_state, j)
        else:
            topic, callback = cv.estimate_topic(j), functools.partial(self.on_estimate, j)
        # Lockstep: transient local, so a subscription matched late gets what it missed. Realtime
        # (subscribed before t = 0): volatile, as the old samples are stale anyway.
        qos = cv.SAMPLE_LATE_READER_QOS if self.mode == "lockstep" or self.resumed_from is not None \
            else cv.SAMPLE_READER_QOS
        self.neighbour_subs[(kind, j)] = self.create_subscription(JointState, topic, callback, qos, raw=True)

    def resubscribe(self, missing: list) -> None:
        """Subscribe again to the streams a stalled step waits for: the writer's history then
        delivers again whatever the old subscription never handed over. A lockstep sample of a
        restarted node was once lost this way around the time a dead node's lease ran out (its
        writer had sent it; no repair came), and the run waited for ever."""
        for kind, j in missing:
            if kind == "leader":
                self.destroy_subscription(self.leader_sub)
                self.driver.join(0, "leader sample")
                self.leader_sub = self.create_subscription(JointState, cv.LEADER_TOPIC, self.on_leader,
                                                           cv.SAMPLE_LATE_READER_QOS, raw=True)
                self.subs[0] = self.leader_sub
            elif (kind, j) in self.neighbour_subs:
                self.destroy_subscription(self.neighbour_subs.pop((kind, j)))
                self.subscribe(kind, j)
            else:
                continue
            self.get_logger().warning(f"step {self.core.k}: no {kind} sample from {j} for "
                                      f"{cv.RESUBSCRIBE_AFTER_S:g} s: subscribed to it again")

    def stop_publishers(self) -> list:
        return [p for p in (self.state_pub, self.estimate_pub, self.commanded_pub, self.arm_pub, self.errors_pub,
                            self.gains_pub, self.plant.pub if self.plant else None) if p is not None]

    def finish(self) -> None:
        self.finish_after_acks(self.stop_publishers(), recorded=self.cfg.recorded)

    def report(self) -> dict:
        published = {cv.state_topic(self.agent_id): self.published_samples,
                     cv.estimate_topic(self.agent_id): self.published_samples}
        if self.commanded_pub is not None:
            published[cv.commanded_topic(self.agent_id)] = self.published_samples
        if self.gain_changes:
            published[cv.gains_topic(self.agent_id)] = len(self.gain_changes)
        if self.plant is not None:
            published.update(self.plant.report(getattr(self.driver, "resent", 0)))
        if self.arm_pub is not None:
            published[arm_topic(self.agent_id)] = self.drawings.published
            published[errors_topic(self.agent_id)] = self.drawings.published
        return {"node": f"agent_{self.agent_id}", "published": published, **self.refusals(),
                "conflicting_samples": self.conflicts, "forged_topologies": self.forged_topologies,
                "steps": self.core.k, "gain_changes": self.gain_changes, "usage": process_usage(),
                "resumed_from_step": self.resumed_from, "controller": self.core.controller_report,
                **self.driver.report()}

    def status(self) -> dict:
        """The report so far, and the timing of the steps since the last status (realtime)."""
        return {**self.report(), "interval": self.driver.interval_summary()}

    def on_shutdown(self) -> None:
        try:
            if self.samples_path and self.journal is not None:
                self.journal.close()
                arrays: dict[str, Any] = journal_arrays(self.journal.path, self.model.dof, self.journal.limited,
                                                        self.journal.law_state)
                np.savez(self.samples_path, **arrays)
                self.write_progress()
        except OSError as exc:
            self.fail_on_disk(exc, Path(self.samples_path))
        self.write_report(self.report(), self.report_path, on_error=self.fail_on_disk)


def main(args=None) -> None:
    raise SystemExit(spin_node(AgentNode, args))


if __name__ == "__main__":
    main()
