"""A stranger on a run's domain (no key) who recorded an earlier start of the same run file.

    inject_replay.py BAG_DIR SEAL

Prints "ready" once its node is up. Once agent_3 of the run now going is past t = 0.3 s it sends
the seal SEAL, which it saw go by in the earlier start as agent_3's change of mu to 4.0, to
agent_3 again (SetParametersAtomically, word for word); then, for at least 1.5 s and 1000 samples,
publishes the earlier start's own recorded samples of agent_3 (state and estimate, as recorded in
BAG_DIR) for each of the 40 steps after agent_3's latest. Prints what it sent and the answer to
the seal as JSON. Reads the bag with the mcap library alone.
"""
import contextlib
import glob
import json
import sys
import time

import probe_exit
import rclpy
from mcap.reader import make_reader
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParametersAtomically
from sensor_msgs.msg import JointState

from el_msgs_shim import conventions as cv
from el_msgs_shim.cdr import unpack_header_prefix

PERIOD_NS = 1_000_000
TOPICS = (cv.state_topic(3), cv.estimate_topic(3))

recorded: dict[str, dict[int, bytes]] = {t: {} for t in TOPICS}
for path in sorted(glob.glob(f"{sys.argv[1]}/*.mcap")):
    with open(path, "rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages(topics=list(TOPICS)):
            sec, nanosec, _ = unpack_header_prefix(message.data)
            recorded[channel.topic][(sec * 1_000_000_000 + nanosec) // PERIOD_NS] = message.data
seal = sys.argv[2]

rclpy.init()
node = rclpy.create_node("stranger")
pubs = {t: node.create_publisher(JointState, t, cv.SAMPLE_QOS) for t in TOPICS}
latest = [-1]


def on_state(buf: bytes) -> None:
    with contextlib.suppress(cv.MessageError):
        latest[0] = max(latest[0], cv.decode_joint_bytes(buf, 3, True).stamp_ns // PERIOD_NS)


node.create_subscription(JointState, cv.state_topic(3), on_state, cv.SAMPLE_READER_QOS, raw=True)
print("ready", flush=True)
deadline = time.monotonic() + 90
while latest[0] < 300 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
sent: dict = {"agent_3_step_seen": latest[0]}

client = node.create_client(SetParametersAtomically, "/agent_3/set_parameters_atomically")
if client.wait_for_service(timeout_sec=30):
    params = [Parameter(name="mu", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=4.0)),
              Parameter(name="operator_token", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                                    string_value=seal))]
    future = client.call_async(SetParametersAtomically.Request(parameters=params))
    rclpy.spin_until_future_complete(node, future, timeout_sec=30)
    result = future.result()
    sent["seal"] = {"ok": result.result.successful, "reason": result.result.reason} if result else None

# Until its writers reach agent_3's readers (the recorder and a neighbour at least).
deadline = time.monotonic() + 10
while time.monotonic() < deadline and not all(p.get_subscription_count() >= 2 for p in pubs.values()):
    rclpy.spin_once(node, timeout_sec=0.05)
n, t0 = 0, time.monotonic()
while time.monotonic() - t0 < 15 and (time.monotonic() - t0 < 1.5 or n < 1000):
    rclpy.spin_once(node, timeout_sec=0.0)
    for k in range(latest[0] + 1, latest[0] + 41):
        for topic, pub in pubs.items():
            if k in recorded[topic]:
                pub.publish(recorded[topic][k])
                n += 1
sent["samples"] = n
for pub in pubs.values():
    pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
print(json.dumps(sent), flush=True)

probe_exit.end(node)
