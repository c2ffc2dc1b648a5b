"""Publishes malformed messages on an agent's input topics while a run goes on: prints ``ready``
once its publishers exist, then, at the end, how many it sent."""
import math
import sys
import time

import probe_exit
import rclpy
from sensor_msgs.msg import JointState

from el_msgs_shim import conventions as cv

rclpy.init()
node = rclpy.create_node("malformed_injector")
pubs = [node.create_publisher(JointState, cv.state_topic(1), cv.SAMPLE_QOS),
        node.create_publisher(JointState, cv.estimate_topic(1), cv.SAMPLE_QOS),
        node.create_publisher(JointState, cv.LEADER_TOPIC, cv.SAMPLE_QOS)]
# Up before the run is started (the caller waits for this line), then from the moment every topic
# has a reader of the run: on a busy machine a run started beside this process may otherwise be
# over before it is up, and its messages would reach nobody.
print("ready", flush=True)
matched_by = time.monotonic() + 45.0
while time.monotonic() < matched_by and any(pub.get_subscription_count() == 0 for pub in pubs):
    rclpy.spin_once(node, timeout_sec=0.05)
start = time.monotonic()
deadline = start + float(sys.argv[1])
sent = 0
while time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.02)
    for pub in pubs:
        frame = 0 if pub.topic_name == cv.LEADER_TOPIC else 1
        bad = [cv.encode_joint(frame, 0, (math.nan, 0.0), (0.0, 0.0), (0.0, 0.0)),
               cv.encode_joint(frame, 1_000_000, (1.0,), (0.0, 0.0), (0.0, 0.0)),
               cv.encode_joint(frame, 1_500_000, (1.0, 1.0), (0.0, 0.0), (0.0, 0.0)),
               cv.encode_joint(7, 2_000_000, (1.0, 1.0), (0.0, 0.0), (0.0, 0.0))]
        if time.monotonic() - start > 5.0:
            # A well-formed repeat of step 0, sent only once the run is past it: the receivers must
            # refuse it as a repeat. (Before the real sample it would be indistinguishable from it.)
            bad.append(cv.encode_joint(frame, 0, (9.0, 9.0), (9.0, 9.0), (9.0, 9.0)))
        for m in bad:
            pub.publish(m)
            sent += 1
print(sent)

probe_exit.end(node)
