"""A stranger on the run's domain: well-formed but stray messages, as an adversarial user sends them.

    inject_stray.py KIND [KIND ...]     KIND: future | ahead | flood | topology | plausible

future: one JointState on /el/agent_2/state stamped t = 1e6 s (on the sample grid);
ahead: one stamped further ahead of agent_2's latest sample than any receiver's horizon;
flood: 5000 junk samples on /el/agent_2/state within about 1 s (NaN values and stale stamps);
topology: a forged /el/topology update: every agent hears only the leader for t in [2, 3) s;
plausible: for 1.5 s (and 1000 samples at least), well-formed samples of agent_2 for each of the 40 steps after its latest,
near its genuine values, each with a made-up authentication tag (the writer has no run key).
Each is sent once agent_2 is past t = 0.3 s and this script's writers reach every reader of their
topics. Prints what it sent as JSON.
"""
import contextlib
import json
import math
import secrets
import sys
import time

import probe_exit
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from el_msgs_shim import conventions as cv
from el_msgs_shim import diagnostics as diag

NS = 1_000_000_000
PERIOD_NS = 1_000_000

rclpy.init()
node = rclpy.create_node("stranger")
state_pub = node.create_publisher(JointState, cv.state_topic(2), cv.SAMPLE_QOS)
topo_pub = node.create_publisher(DiagnosticArray, cv.TOPOLOGY_TOPIC, cv.TOPOLOGY_QOS)
latest = [-1]


def on_state(buf: bytes) -> None:
    with contextlib.suppress(cv.MessageError):  # this script's own junk comes back to it
        latest[0] = max(latest[0], cv.decode_joint_bytes(buf, 2, True).stamp_ns // PERIOD_NS)


node.create_subscription(JointState, cv.state_topic(2), on_state, cv.SAMPLE_READER_QOS, raw=True)
deadline = time.monotonic() + 60
while latest[0] < 300 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
# Then until this writer reaches every reader of the topic (the recorder, agent_2's out-neighbours
# in force, this script's own): a stray sample that goes out before a neighbour's reader matched
# could leave this writer's history (the flood follows) before that reader got it, and nobody
# would refuse it (under load, this happens).
deadline = time.monotonic() + 10
while time.monotonic() < deadline and not (
        state_pub.get_subscription_count() >= max(3, node.count_subscribers(cv.state_topic(2)))
        and topo_pub.get_subscription_count() >= node.count_subscribers(cv.TOPOLOGY_TOPIC) >= 6):
    rclpy.spin_once(node, timeout_sec=0.05)
sent = {}
for kind in sys.argv[1:]:
    if kind == "future":
        state_pub.publish(cv.encode_joint(2, 1_000_000 * NS, (0.3, 0.3), (0.0, 0.0), (0.0, 0.0)))
        sent[kind] = 1
    elif kind == "ahead":
        # Further ahead than any receiver's horizon: a receiver may itself run up to the lockstep
        # window and the recorder's cadence ahead of agent_2, and this script's view of agent_2's
        # latest sample lags: by up to the writer's whole history (200 samples, which a reader
        # too slow to keep up falls behind by), so latest + 200 can be exactly the step a receiver
        # takes next (the genuine sample is then a conflict; seen twice on a loaded machine).
        history = cv.SAMPLE_QOS.depth
        ahead = 2 * history + 2 * cv.lockstep_horizon() + cv.LOCKSTEP_WINDOW
        assert ahead > history + 2 * cv.lockstep_horizon() + cv.LOCKSTEP_WINDOW
        state_pub.publish(cv.encode_joint(2, (latest[0] + ahead) * PERIOD_NS, (0.3, 0.3), (0.0, 0.0), (0.0, 0.0)))
        sent[kind] = 1
    elif kind == "flood":
        t0 = time.monotonic()
        for n in range(5000):
            stamp = 0 if n % 2 else latest[0] * PERIOD_NS
            q = (math.nan, 0.0) if n % 2 == 0 else (0.1, 0.2)
            state_pub.publish(cv.encode_joint(2, stamp, q, (0.0, 0.0), (0.0, 0.0)))
        sent[kind] = 5000
        sent["flood_s"] = time.monotonic() - t0
    elif kind == "topology":
        only_leader = tuple((0, i, 5.0) for i in range(1, 6))
        topo_pub.publish(diag.encode_topology(diag.TopologyUpdate(2 * NS, 3 * NS, 3, only_leader, only_leader)))
        sent[kind] = 1
    elif kind == "plausible":
        # At least 1.5 s and 1000 samples (a loaded machine publishes slowly), at most 15 s.
        n, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < 15 and (time.monotonic() - t0 < 1.5 or n < 1000):
            rclpy.spin_once(node, timeout_sec=0.0)
            for k in range(latest[0] + 1, latest[0] + 41):
                msg = cv.encode_joint(2, k * PERIOD_NS, (0.3, 0.9), (0.1, -0.1), (1.0, 1.0))
                msg.header.frame_id = f"agent_2#{secrets.token_hex(16)}"
                state_pub.publish(msg)
                n += 1
        sent[kind] = n
    rclpy.spin_once(node, timeout_sec=0.2)
sent["agent_2_step_seen"] = latest[0]
# Stay until the messages are acknowledged (a reliable writer that leaves early takes them along).
for pub in (state_pub, topo_pub):
    pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
print(json.dumps(sent), flush=True)

probe_exit.end(node)
