"""Run in its own process on a run's domain: what ros2cli would show (topics, types, QoS, rates).

`--paused PID TOPICS`: the caller stopped the run's leader (SIGSTOP) before starting this probe,
so that a short lockstep run cannot end while a busy machine starts it; the probe lets it go on
(SIGCONT) once its own node is up, and looks at the graph while the run goes."""
import json
import sys
import time

import probe_exit
import rclpy

from sysutil import resume

args = sys.argv[1:]
paused = None
if args[:1] == ["--paused"]:
    paused, args = int(args[1]), args[2:]
rclpy.init()
node = rclpy.create_node("graph_probe")
resume(paused)
want = set(args[0].split(","))
deadline = time.monotonic() + 30
seen = {}
while time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
    seen = dict(node.get_topic_names_and_types())
    if want <= set(seen) and all(node.count_publishers(t) > 0 for t in want) and not any(
            i.node_name.startswith("_NODE_NAME_UNKNOWN") for t in want for i in node.get_publishers_info_by_topic(t)):
        break
out = {}
for topic in sorted(want & set(seen)):
    infos = node.get_publishers_info_by_topic(topic)
    out[topic] = {"types": seen[topic], "publishers": [i.node_name for i in infos],
                  "qos": [{"reliability": i.qos_profile.reliability.name, "durability": i.qos_profile.durability.name,
                           "history": i.qos_profile.history.name, "depth": i.qos_profile.depth} for i in infos]}
print(json.dumps(out))

probe_exit.end(node)
