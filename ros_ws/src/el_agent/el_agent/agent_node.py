"""The follower agent's ROS 2 node: parameters to a :class:`FollowerCore`, messages to arrays,
one deterministic step, arrays to messages. All mathematics is in the ROS-free modules."""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from rclpy.node import Node

from el_agent.controller import ControllerGains
from el_agent.dynamics import TwoLinkArm
from el_agent.drivers import LockstepDriver, RealtimeDriver, StepDriver
from el_agent.follower import AgentSample, FollowerCore
from el_agent.inbox import Inbox, RejectedSample, Topology
from el_agent.observer import ObserverGains
from el_agent.plant import SinusoidalDisturbance
from el_msgs_shim import conventions as cv
from el_msgs_shim.params import ThrottledWarning, declare
from el_msgs_shim.runtime import Finishable, spin_node
from el_topology.graphs import Edge
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Header


def topology_from_update(update: cv.TopologyUpdate) -> Topology:
    return Topology(update.from_ns, update.until_ns, tuple(Edge(*e) for e in update.sensing),
                    tuple(Edge(*e) for e in update.estimate))


class AgentNode(Finishable, Node):
    """Agent i: simulates its arm, runs its observer and controller, talks only over topics."""

    def __init__(self) -> None:
        super().__init__("agent")
        d = lambda *a, **k: declare(self, *a, **k)  # noqa: E731
        self.agent_id = d("agent_id", 1, "This follower's id i (>= 1)", 1, 100000)
        d("scenario", "", "Scenario file the launcher built these parameters from (information only)")
        self.mode = d("mode", "lockstep", "lockstep (deterministic, paced by the leader) or realtime (wall clock)")
        period_s = d("communication_period_s", 1e-3, "Sample, send and observer period h [s]", 1e-6, 10.0)
        substeps = d("substeps", 10, "Physics steps per period (physics step = h / substeps)", 1, 100000)
        self.duration_s = d("duration_s", 40.0, "Run length [s]", 0.0, 1e6)
        mu = d("mu", 1.5, "Controller gain mu [s]", 0.0, 1e6)
        eta = d("eta", 16.0, "Controller gain eta", 0.0, 1e6)
        beta = d("beta", 25.0, "Controller gain beta [N m]", 0.0, 1e6)
        eps = d("epsilon", 0.0, "Continuous-law epsilon; 0 selects the sign law eq:claw_track_sign", 0.0, 1e6)
        omega1 = d("omega1", 1.0, "Observer gain omega1 [rad/s]", 0.0, 1e6)
        omega2 = d("omega2", 5.0, "Observer gain omega2 [rad/s^2]", 0.0, 1e6)
        arm = {k: d(f"arm.{k}", 0.1, f"Arm parameter {k} (Table I units)", 0.0, 1e6)
               for k in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2")}
        gravity = d("gravity", 9.81, "Gravitational acceleration [m/s^2]", 0.0, 1e3)
        q0 = d("q0", [0.0, 0.0], "Initial joint angles [rad]")
        dq0 = d("dq0", [0.0, 0.0], "Initial joint velocities [rad/s]")
        r0 = d("r_hat0", [0.0, 0.0], "Initial leader position estimate [rad]")
        v0 = d("v_hat0", [0.0, 0.0], "Initial leader velocity estimate [rad/s]")
        amp = d("disturbance.amplitude", [0.0, 0.0], "Disturbance amplitude per joint [N m]")
        freq = d("disturbance.frequency", [0.0, 0.0], "Disturbance frequency per joint [rad/s]")
        phase = d("disturbance.phase", [0.0, 0.0], "Disturbance phase per joint [rad]")
        self.n_followers = d("n_followers", 5, "Number of followers in the network", 1, 100000)
        self.sensing_sources = list(d("sensing_sources", [0], "Every possible G_A in-neighbour (0 = leader)"))
        self.estimate_sources = list(d("estimate_sources", [0], "Every possible G_B in-neighbour (0 = leader)"))
        self.expected_state_subscribers = d("expected_state_subscribers", 0,
                                            "Subscribers the state topic must have before the agent starts", 0, 100000)
        self.expected_estimate_subscribers = d("expected_estimate_subscribers", 0,
                                               "Subscribers the estimate topic must have before the agent starts",
                                               0, 100000)
        self.stale_periods = d("stale_periods", 5, "Realtime: data older than this many periods is a missing edge",
                               1, 100000)
        self.start_wall_ns = d("start_wall_ns", 0, "Realtime: wall-clock epoch [ns] of t = 0; 0 = take it from "
                               "/el/start")
        self.report_path = d("report_path", "", "File to write the final counts and timing to (JSON)")
        self.samples_path = d("samples_path", "", "File to write every sample this agent sent to (.npz); "
                              "its .progress sibling holds the simulated time reached")

        self.period_ns = round(period_s * 1e9)
        self.steps = round(self.duration_s * 1e9) // self.period_ns
        core = FollowerCore(self.agent_id, TwoLinkArm(**arm, g=gravity),
                            SinusoidalDisturbance(tuple(amp), tuple(freq), tuple(phase)),
                            q0, dq0, r0, v0, ControllerGains(mu, eta, beta, eps if eps > 0 else None),
                            ObserverGains(omega1, omega2), period_s, substeps)
        self.core = core
        # Chosen once: nothing below asks which mode runs.
        if self.mode == "realtime":
            self.driver: StepDriver = RealtimeDriver(core, self.steps, mu, self.publish, self.finish, self.period_ns,
                                                     self.stale_periods, self.start_wall_ns)
        else:
            self.driver = LockstepDriver(core, self.steps, mu, self.publish, self.finish,
                                         Inbox(self.agent_id, self.period_ns, horizon=4 * cv.LOCKSTEP_WINDOW))
        self.warn = ThrottledWarning(self.get_logger(), time.monotonic_ns)
        self.finished = False
        self.exit_code = 0
        self.published_samples = 0  # per topic: the state and the estimate topic each carry every sample
        self.dropped = 0
        self.started = False

        self.state_pub = self.create_publisher(JointState, cv.state_topic(self.agent_id), cv.SAMPLE_QOS)
        self.estimate_pub = self.create_publisher(JointState, cv.estimate_topic(self.agent_id), cv.SAMPLE_QOS)
        self.subs = []
        sources = sorted(set(self.sensing_sources) | set(self.estimate_sources) | {0})
        for j in sources:
            if j == 0:
                self.subs.append(self.create_subscription(JointState, cv.LEADER_TOPIC, self.on_leader, cv.SAMPLE_QOS,
                                                          raw=True))
                continue
            if j in self.sensing_sources:
                self.subs.append(self.create_subscription(
                    JointState, cv.state_topic(j), lambda m, j=j: self.on_state(j, m), cv.SAMPLE_QOS, raw=True))
            if j in self.estimate_sources:
                self.subs.append(self.create_subscription(
                    JointState, cv.estimate_topic(j), lambda m, j=j: self.on_estimate(j, m), cv.SAMPLE_QOS,
                    raw=True))
        self.subs.append(self.create_subscription(DiagnosticArray, cv.TOPOLOGY_TOPIC, self.on_topology,
                                                  cv.TOPOLOGY_QOS))
        self.tick_timer = None
        if self.driver.tick_period_ns is not None:
            self.subs.append(self.create_subscription(Header, cv.START_TOPIC, self.on_start, cv.START_QOS))
        self.sent: list[AgentSample] = []
        self.start_timer = self.create_timer(0.01, self.try_start)
        if self.samples_path:
            self.progress_path = Path(self.samples_path).with_suffix(".progress")
            self.create_timer(0.25, self.write_progress)

    # -- start: publish sample 0 only once every subscriber is matched, so nothing is lost --
    def try_start(self) -> None:
        if self.started:
            return
        if (self.state_pub.get_subscription_count() < self.expected_state_subscribers
                or self.estimate_pub.get_subscription_count() < self.expected_estimate_subscribers
                or any(s.get_publisher_count() == 0 for s in self.subs if s.topic_name != cv.TOPOLOGY_TOPIC)):
            return
        self.started = True
        self.start_timer.cancel()
        # Sample 0 tells the leader (the realtime start barrier) that this agent is matched.
        self.publish(self.core.sample())
        self.driver.begin()
        self.start_ticking()

    def on_start(self, msg: Header) -> None:
        try:
            epoch = cv.decode_start(msg)
        except cv.MessageError as exc:
            self.drop("malformed", f"on {cv.START_TOPIC}: {exc}")
            return
        self.driver.set_epoch(epoch)
        self.start_ticking()

    def start_ticking(self) -> None:
        if self.tick_timer is None and self.driver.ready_to_tick():
            self.tick_timer = self.create_timer(self.driver.tick_period_ns / 1e9, self.tick)

    def tick(self) -> None:
        # No more ticks after the last step: they would count in the achieved rate.
        if self.driver.tick(time.time_ns()):
            self.tick_timer.cancel()

    def publish(self, s: AgentSample) -> None:
        t_ns = s.k * self.period_ns
        # Serialized by el_msgs_shim.cdr: building JointState objects was a measured part of each step.
        self.state_pub.publish(cv.encode_joint_bytes(self.agent_id, t_ns, s.q, s.dq, s.effort))
        self.estimate_pub.publish(cv.encode_joint_bytes(self.agent_id, t_ns, s.r_hat, s.v_hat))
        self.published_samples += 1
        self.sent.append(s)

    def write_progress(self) -> None:
        self.progress_path.write_text(repr(self.core.k * self.period_ns / 1e9))

    def drop(self, kind: str, text: str) -> None:
        self.dropped += 1
        self.warn(kind, f"dropped a message: {text}")

    # -- message callbacks: decode and validate, then hand to the driver --
    def _decode(self, msg: bytes, sender: int, with_effort: bool, topic_of):
        try:
            sample = cv.decode_joint_bytes(msg, sender, with_effort)
            k = cv.step_of(sample.stamp_ns, self.period_ns)
        except cv.MessageError as exc:
            # The topic name is only formatted for the warning: this is run for every message.
            self.drop("malformed", f"on {topic_of(sender)}: {exc}")
            return None, None
        return sample, k

    def on_leader(self, msg: bytes) -> None:
        sample, k = self._decode(msg, 0, True, cv.state_topic)
        if sample is not None:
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
        except RejectedSample as exc:
            self.drop("rejected", str(exc))

    def on_topology(self, msg: DiagnosticArray) -> None:
        try:
            topo = topology_from_update(cv.decode_topology(msg, self.n_followers))
        except cv.MessageError as exc:
            self.drop("malformed", f"on {cv.TOPOLOGY_TOPIC}: {exc}")
            return
        self._hand(self.driver.on_topology, topo)

    def finish(self) -> None:
        self.finish_after_acks((self.state_pub, self.estimate_pub))

    def report(self) -> dict:
        published = {cv.state_topic(self.agent_id): self.published_samples,
                     cv.estimate_topic(self.agent_id): self.published_samples}
        return {"node": f"agent_{self.agent_id}", "published": published, "dropped": self.dropped,
                "steps": self.core.k, **self.driver.report()}

    def on_shutdown(self) -> None:
        if self.samples_path:
            np.savez(self.samples_path, k=np.array([s.k for s in self.sent], dtype=np.int64),
                     **{name: np.array([getattr(s, name) for s in self.sent]).reshape(-1, 2)
                        for name in ("q", "dq", "effort", "r_hat", "v_hat")})
            self.write_progress()
        doc = self.report()
        # The context may already be shut down (SIGINT): print, do not log to /rosout.
        print("published " + json.dumps(doc), flush=True)
        if self.report_path:
            Path(self.report_path).write_text(json.dumps(doc) + "\n")


def main(args=None) -> None:
    raise SystemExit(spin_node(AgentNode, args))


if __name__ == "__main__":
    main()
