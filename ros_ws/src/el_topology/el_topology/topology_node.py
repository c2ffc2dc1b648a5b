"""The topology manager's ROS 2 node: decides which G_A and G_B edges exist and publishes each
change on /el/topology with the time from which, and until which, it holds.

Lockstep: it follows /clock and keeps the next change published before simulated time reaches
it. Realtime: it switches on the wall clock, from the epoch the leader announces on /el/start,
with a one-shot timer set for each next change.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header

from el_msgs_shim import conventions as cv
from el_msgs_shim.params import declare, declare_ranged
from el_msgs_shim.runtime import Finishable, process_usage, spin_node
from el_topology.graphs import NS_PER_S, TopologySchedule, schedule_from_parameters, segments


def schedule_updates(schedule: TopologySchedule, end_ns: int) -> list[cv.TopologyUpdate]:
    """Every topology change of [0, end] as the update message that announces it."""
    return [cv.TopologyUpdate(g.from_ns, g.until_ns, g.sigma, tuple((e.source, e.target, e.weight) for e in g.sensing),
                              tuple((e.source, e.target, e.weight) for e in g.estimate), g.sensing_outage,
                              g.estimate_outage) for g in segments(schedule, end_ns)]


class TopologyNode(Finishable, Node):
    def __init__(self) -> None:
        super().__init__("topology_manager")
        d = lambda *a, **k: declare(self, *a, **k)  # noqa: E731
        self.mode = d("mode", "lockstep", "lockstep (follows /clock) or realtime (wall clock)")
        d("scenario", "", "Scenario file the launcher built these parameters from (information only)")
        n = d("n_followers", 5, "Number of followers", 1, 100000)
        sensing = d("sensing_graphs", ["0->1:1.0"], "G_A,j as 'j->i:weight ...', one string per graph")
        estimate = d("estimate_graphs", ["0->1:1.0"], "G_B,j as 'j->i:weight ...', one string per graph")
        period = declare_ranged(self, "switch_period_s", 1.0, "switching.period_s")
        order = d("switch_order", [1], "sigma's cycle of graph indices (1-based)")
        start = declare_ranged(self, "switch_start_s", 0.0, "switching.start_s")
        outages = d("outages", [""], "'estimate|sensing start_s end_s' per outage")
        self.duration_s = declare_ranged(self, "duration_s", 40.0)
        self.start_wall_ns = d("start_wall_ns", 0, "Realtime: wall-clock epoch [ns] of t = 0; 0 = take it from "
                               "/el/start")
        self.expected_subscribers = d("expected_subscribers", 0, "Subscribers /el/topology must have first", 0, 100000)
        self.report_path = d("report_path", "", "File to write the final counts to (JSON)")
        self.schedule = schedule_from_parameters(n, sensing, estimate, period, order, start, outages)
        self.end_ns = round(self.duration_s * NS_PER_S)
        self.updates = schedule_updates(self.schedule, self.end_ns)
        self.next_update = 0
        self.pub = self.create_publisher(DiagnosticArray, cv.TOPOLOGY_TOPIC, cv.TOPOLOGY_QOS)
        self.published = {cv.TOPOLOGY_TOPIC: 0}
        self.finished = False
        self.exit_code = 0
        self.switch_timer = None
        if self.mode == "lockstep":
            self.create_subscription(Clock, cv.CLOCK_TOPIC, self.on_clock, cv.CLOCK_QOS)
        else:
            self.create_subscription(Header, cv.START_TOPIC, self.on_start, cv.START_QOS)
        self.matched = False
        self.start_timer = self.create_timer(0.01, self.try_start)

    def try_start(self) -> None:
        if self.pub.get_subscription_count() < self.expected_subscribers:
            return
        self.start_timer.cancel()
        self.matched = True
        self.publish_until(0)
        if self.mode == "realtime" and self.start_wall_ns > 0:
            self.switch_on_wall_clock()

    def on_start(self, msg: Header) -> None:
        try:
            epoch = cv.decode_start(msg)
        except cv.MessageError as exc:
            self.get_logger().warning(f"dropped a message on {cv.START_TOPIC}: {exc}")
            return
        if self.start_wall_ns <= 0:
            self.start_wall_ns = epoch
            if self.matched:
                self.switch_on_wall_clock()

    def switch_on_wall_clock(self) -> None:
        """Publish what is due now, then sleep (a one-shot timer) until the next change or the end."""
        if self.switch_timer is not None:
            self.destroy_timer(self.switch_timer)
            self.switch_timer = None
        t_ns = time.time_ns() - self.start_wall_ns
        self.publish_until(t_ns)
        if self.finished:
            return
        due = self.updates[self.next_update].from_ns if self.next_update < len(self.updates) else self.end_ns
        self.switch_timer = self.create_timer(max(due - t_ns, 100_000) / 1e9, self.switch_on_wall_clock)

    def publish_until(self, t_ns: int) -> None:
        """Publish every update that starts at or before t, and the one after it (one change ahead)."""
        lookahead = 1 if self.mode == "lockstep" else 0
        while self.next_update < len(self.updates):
            nxt = self.updates[self.next_update]
            prev_from = self.updates[self.next_update - 1].from_ns if self.next_update else -1
            if nxt.from_ns > t_ns and not (lookahead and prev_from <= t_ns):
                break
            if self.stopping:
                break  # asked to finish: an update sent now could leave unacknowledged
            self.pub.publish(cv.encode_topology(nxt))
            self.published[cv.TOPOLOGY_TOPIC] += 1
            self.next_update += 1
        if t_ns >= self.end_ns:
            self.finish_after_acks([self.pub])

    def on_clock(self, msg: Clock) -> None:
        self.publish_until(cv.time_to_ns(msg.clock))

    def stop_publishers(self) -> list:
        return [self.pub]

    def on_shutdown(self) -> None:
        doc = {"node": "topology_manager", "published": self.published, "usage": process_usage()}
        print("published " + json.dumps(doc), flush=True)
        if self.report_path:
            Path(self.report_path).write_text(json.dumps(doc) + "\n")


def main(args=None) -> None:
    raise SystemExit(spin_node(TopologyNode, args))


if __name__ == "__main__":
    main()
