"""A plant as a user would write one, with plain rclpy and numpy and nothing of this project: a
planar two-link arm on /el/agent_<i>/joint_states and /el/agent_<i>/effort_controller/commands,
following docs/protocol.md ("Plants"). Its own arm, its own integrator, its own initial state.

    python external_plant.py AGENT lockstep|realtime CONTROL_NS DT Q0 DQ0 M1,M2,L1,L2,LC1,LC2,I1,I2 [--bad]

lockstep: publishes state n stamped n CONTROL_NS, integrates the control period under the
command labelled t_ns=<that stamp>, publishes n + 1; sends its state again every 0.5 s while no
command answers it. realtime: every control period, integrates under the latest command (held by its brakes
until the first) and publishes its state stamped with the wall clock. --bad publishes, on the first command, a state
with wrong joint names and one with a NaN (the agent must refuse both). SIGUSR1 mutes it for 0.3 s (a stalled
driver). Ends on SIGTERM, printing its counts.
"""
import json
import math
import signal
import sys
import time

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)
NAMES = ["joint1", "joint2"]
G = 9.81
WATCHDOG_PERIODS = 3


class TwoLink:
    def __init__(self, m1, m2, l1, l2, lc1, lc2, i1, i2):
        self.a = i1 + i2 + m1 * lc1 ** 2 + m2 * (l1 ** 2 + lc2 ** 2)
        self.b, self.d = m2 * l1 * lc2, i2 + m2 * lc2 ** 2
        self.g1, self.g2 = (m1 * lc1 + m2 * l1) * G, m2 * lc2 * G

    def acceleration(self, q, dq, tau):
        c2, s2 = math.cos(q[1]), math.sin(q[1])
        m = np.array([[self.a + 2 * self.b * c2, self.d + self.b * c2], [self.d + self.b * c2, self.d]])
        h = -self.b * s2
        bias = np.array([h * dq[1] * dq[0] + h * (dq[0] + dq[1]) * dq[1] + self.g1 * math.cos(q[0])
                         + self.g2 * math.cos(q[0] + q[1]),
                         -h * dq[0] * dq[0] + self.g2 * math.cos(q[0] + q[1])])
        return np.linalg.solve(m, np.asarray(tau) - bias)


class Plant(Node):
    def __init__(self, agent, mode, control_ns, dt, q0, dq0, arm, bad):
        super().__init__(f"my_robot_{agent}")
        self.mode, self.control_ns, self.dt = mode, control_ns, dt
        self.steps = round(control_ns * 1e-9 / dt)
        self.arm, self.q, self.dq = arm, np.array(q0), np.array(dq0)
        self.n, self.tau, self.applied = 0, np.zeros(2), np.zeros(2)
        self.counts = {"states": 0, "commands": 0, "bad_sent": 0}
        self.pub = self.create_publisher(JointState, f"/el/agent_{agent}/joint_states", QOS)
        self.create_subscription(Float64MultiArray, f"/el/agent_{agent}/effort_controller/commands", self.on_command,
                                 QOS)
        self.bad, self.sent_at, self.mute_until, self.command_at = bad, 0.0, 0.0, 0.0
        self.counts["timed_out"] = 0
        self.create_timer(control_ns * 1e-9 if mode == "realtime" else 0.05, self.tick)

    def state(self, stamp_ns, names=None, q=None):
        if time.monotonic() < self.mute_until:
            return
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.name = names or NAMES
        msg.position = [float(x) for x in (self.q if q is None else q)]
        msg.velocity = [float(x) for x in self.dq]
        msg.effort = [float(x) for x in self.applied]
        self.pub.publish(msg)
        self.counts["states"] += 1
        self.sent_at = time.monotonic()

    def integrate(self):
        for _ in range(self.steps):
            self.dq = self.dq + self.dt * self.arm.acceleration(self.q, self.dq, self.tau)
            self.q = self.q + self.dt * self.dq
        self.applied = self.tau.copy()
        self.n += 1

    def on_command(self, msg):
        self.counts["commands"] += 1
        if self.bad:
            # The agent is there (it commands): now what it must refuse, before the answer.
            self.bad = False
            self.state(0, names=["shoulder", "elbow"])
            self.state(0, q=[math.nan, 0.0])
            self.counts["bad_sent"] += 2
        label = msg.layout.dim[0].label.partition("#")[0] if msg.layout.dim else ""
        if self.mode == "realtime":
            self.tau, self.command_at = np.array(msg.data), time.monotonic()
            return
        if label == f"t_ns={self.n * self.control_ns}":
            self.tau = np.array(msg.data)
            self.integrate()
            self.state(self.n * self.control_ns)

    def tick(self):
        if self.pub.get_subscription_count() == 0:
            return
        if self.mode == "realtime":
            if self.counts["commands"]:       # its brakes hold it until the first command
                if time.monotonic() - self.command_at > WATCHDOG_PERIODS * self.control_ns * 1e-9:
                    # A driver's watchdog: no effort from a command the controller stopped renewing.
                    self.tau = np.zeros(2)
                    self.counts["timed_out"] += 1
                self.integrate()
            self.state(time.time_ns())
        elif time.monotonic() - self.sent_at >= 0.5:
            self.state(self.n * self.control_ns)


def main():
    agent, mode, control_ns, dt = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    q0, dq0 = ([float(x) for x in sys.argv[k].split(",")] for k in (5, 6))
    arm = TwoLink(*(float(x) for x in sys.argv[7].split(",")))
    rclpy.init()
    node = Plant(agent, mode, control_ns, dt, q0, dq0, arm, "--bad" in sys.argv)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    # SIGUSR1: the driver stops publishing for 0.3 s (a stalled driver; it still integrates).
    signal.signal(signal.SIGUSR1, lambda *_: setattr(node, "mute_until", time.monotonic() + 0.3))
    while rclpy.ok() and not stop:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({**node.counts, "n": node.n}), flush=True)
    signal.alarm(15)   # a DDS teardown that hangs on a loaded machine must not hold the test
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
