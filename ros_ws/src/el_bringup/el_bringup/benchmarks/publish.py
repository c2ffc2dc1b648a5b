"""The processes of ``scripts/el bench publish``: what one publish of an agent's sample costs the
publishing process, with the project's QoS and Fast DDS profile, when its reader (another
process) is busy or idle and when the publisher itself slept in between.

``python -m el_bringup.benchmarks.publish reader SECONDS`` reads the sample topic until then;
``python -m el_bringup.benchmarks.publish writer READERS GAP SECONDS COUNT`` waits for READERS readers,
then publishes COUNT samples with GAP between them ("none", "spin" = busy-wait SECONDS, "sleep" =
sleep SECONDS) and prints one JSON line: the wall and CPU time of the publish calls [us].
Run by el_bringup.benchmarks with the domain and environment of a run; no project node is involved.
"""
from __future__ import annotations

import json
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from el_msgs_shim import conventions as cv

TOPIC = "/el/bench/publish"
MATCH_TIMEOUT_S = 30.0


def reader(seconds: float) -> int:
    rclpy.init()
    node = Node("bench_publish_reader")
    count = [0]
    node.create_subscription(JointState, TOPIC, lambda data: count.__setitem__(0, count[0] + 1),
                             cv.SAMPLE_READER_QOS, raw=True)
    executor = EventsExecutor()   # the executor of every project node
    executor.add_node(node)
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass   # the bench ends a reader with SIGTERM once its writer is done
    print(json.dumps({"received": count[0]}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def writer(readers: int, gap: str, gap_s: float, count: int) -> int:
    rclpy.init()
    node = Node("bench_publish_writer")
    pub = node.create_publisher(JointState, TOPIC, cv.SAMPLE_QOS)
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while pub.get_subscription_count() < readers:
        if time.monotonic() > deadline:
            print(json.dumps({"error": f"{pub.get_subscription_count()} of {readers} readers matched"}), flush=True)
            return 1
        time.sleep(0.05)
    time.sleep(0.5)   # let discovery settle: its traffic is not what is measured
    data = cv.encode_joint_bytes(1, 0, (0.1, 0.2), (0.3, 0.4), (0.5, 0.6))
    walls, cpus = [], []
    for _ in range(count):
        w0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        pub.publish(data)
        c1, w1 = time.thread_time_ns(), time.perf_counter_ns()
        walls.append(w1 - w0)
        cpus.append(c1 - c0)
        if gap == "sleep":
            time.sleep(gap_s)
        elif gap == "spin":
            until = time.perf_counter() + gap_s
            while time.perf_counter() < until:
                pass
    walls.sort()
    print(json.dumps({"wall_p50_us": walls[len(walls) // 2] / 1e3, "wall_p90_us": walls[len(walls) * 9 // 10] / 1e3,
                      "cpu_mean_us": sum(cpus) / len(cpus) / 1e3}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["reader"] and len(argv) == 2:
        return reader(float(argv[1]))
    if argv[:1] == ["writer"] and len(argv) == 5 and argv[2] in ("none", "spin", "sleep"):
        return writer(int(argv[1]), argv[2], float(argv[3]), int(argv[4]))
    print("usage: python -m el_bringup.benchmarks.publish reader SECONDS | writer READERS none|spin|sleep SECONDS "
          "COUNT", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
