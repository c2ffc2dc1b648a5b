"""Run in its own process on a run's domain: which nodes subscribe to TOPIC as simulated time
goes (what `ros2 topic info -v TOPIC` shows), sampled until the run's agents pass END_S.

    subscription_probe.py RUN_DIR TOPIC END_S NODES   prints [[t_s, [node, ...]], ...] as JSON

Sampling begins once every node of NODES (comma-separated) is discovered, and a sample with a
subscriber not known by name yet is left out: a participant that just joined knows only part
of the graph for a while (on 2 cores with the run's 8 processes starting, seconds).
"""
import json
import sys
import time
from pathlib import Path

import probe_exit
import rclpy

from el_experiment.run_dir import RunDir

run_dir, topic, end_s, nodes = Path(sys.argv[1]), sys.argv[2], float(sys.argv[3]), set(sys.argv[4].split(","))
rclpy.init()
node = rclpy.create_node("subscription_probe")


def simulated_time():
    try:
        return min(float(p.read_text()) for p in (RunDir(run_dir).samples).glob("agent_*.progress"))
    except (OSError, ValueError):
        return None


seen = []
known = False
deadline = time.monotonic() + 120
while time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.02)
    known = known or nodes <= set(node.get_node_names())
    t = simulated_time()
    if t is None or not known:
        continue
    names = sorted(i.node_name for i in node.get_subscriptions_info_by_topic(topic))
    if any(n.startswith("_NODE_NAME_UNKNOWN") for n in names):
        continue
    seen.append([t, names])
    if t > end_s:
        break
print(json.dumps(seen))

probe_exit.end(node)
