"""The run live in Foxglove: a node of the run that serves its drawing, errors, graphs, events
and log over the Foxglove WebSocket protocol, with the Foxglove SDK's in-process server.

Each served topic (:data:`el_foxglove.layout.SERVED`) is forwarded as it comes, under its ROS
name, as CDR with its ``ros2msg`` schema: exactly what a recorded bag holds, so one layout opens
both. The bridge reads best effort and keeps nothing: it never holds a writer back, is never
waited for and never acknowledges, so a viewer can slow neither the run nor its end. In lockstep
it advertises the Time capability and broadcasts the simulated time of ``/clock``; messages are
logged at that time (in realtime at the wall clock).
"""
from __future__ import annotations

import functools
import os
import time
from pathlib import Path

import foxglove
from foxglove.websocket import Capability
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from el_bag.definitions import full_definition
from el_core.helper_config import BridgeConfig
from el_foxglove.layout import run_layout, served
from el_msgs_shim import conventions as cv
from el_msgs_shim.params import declare_all
from el_msgs_shim.runtime import Finishable, import_message_type, process_usage, spin_node


class BridgeError(ValueError):
    """The bridge cannot serve (its port is taken, its address is not this machine's)."""


class FoxgloveBridge(Finishable, Node):
    def __init__(self) -> None:
        super().__init__("foxglove_bridge")
        cfg = BridgeConfig.from_parameters(declare_all(self, BridgeConfig.table()))
        host, port, self.mode, self.discovery_s = cfg.host, cfg.port, cfg.mode, cfg.discovery_period_s
        self.report_path, self.layout_path = cfg.report_path, cfg.layout_path
        self.watch_pids = [p for p in cfg.watch_pids if p > 0]
        agents = [i for i in cfg.agent_ids if i > 0]
        cell, joints = cfg.world_cell, cfg.joints
        self.exit_code = 0
        self.finished = False
        self.forwarded: dict[str, int] = {}
        self.channels: dict[str, foxglove.Channel] = {}
        self.subscriptions_by_topic: dict[str, object] = {}
        self.now_ns = 0
        try:
            self.server = foxglove.start_server(
                name="el leader-tracking run", host=host, port=port,
                capabilities=[Capability.Time] if self.mode == "lockstep" else [])
        except Exception as exc:  # the SDK raises its own RuntimeError kinds
            raise BridgeError(f"foxglove_bridge: cannot serve on {host}:{port}: {exc}") from None
        self.port = self.server.port
        if self.layout_path and agents:
            try:
                Path(self.layout_path).write_text(run_layout(agents, joints, cell).to_json() + "\n")
            except OSError as exc:
                self.get_logger().warning(f"the layout cannot be written to {self.layout_path}: {exc.strerror}")
        self.get_logger().info(f"serving the run on ws://{host}:{self.port} (Foxglove: Open connection)")
        print(f"foxglove: ws://{host}:{self.port}", flush=True)
        if self.mode == "lockstep":
            self.create_subscription(Clock, cv.CLOCK_TOPIC, self.on_clock, cv.VIEW_READER_QOS)
        self.discovery_timer = self.create_timer(self.discovery_s, self.discover)
        if self.watch_pids:
            self.create_timer(0.5, self.check_run)

    def discover(self) -> None:
        """Serve every new served topic. Topics appear as the nodes start: once none is new, the
        graph is asked less and less often (each query is a visible share of the bridge's CPU)."""
        found = False
        for topic, types in self.get_topic_names_and_types():
            if topic in self.channels or len(types) != 1 or not served(topic):
                continue
            found = True
            try:
                msg_type = import_message_type(types[0])
                schema = foxglove.Schema(name=types[0], encoding="ros2msg",
                                         data=full_definition(types[0]).encode())
            except (ImportError, AttributeError, ValueError, OSError) as exc:
                self.get_logger().warning(f"not serving {topic}: type {types[0]} is not installed here ({exc})")
                self.channels[topic] = None  # type: ignore[assignment]  # looked at once
                continue
            channel = self.channels[topic] = foxglove.Channel(topic, message_encoding="cdr", schema=schema)
            self.forwarded[topic] = 0
            self.subscriptions_by_topic[topic] = self.create_subscription(
                msg_type, topic, functools.partial(self.forward, topic, channel),
                cv.VIEW_READER_QOS, raw=True)
        period_ns = round(self.discovery_s * 1e9) if found else min(2 * 10**9, 2 * self.discovery_timer.timer_period_ns)
        if period_ns != self.discovery_timer.timer_period_ns:
            self.discovery_timer.timer_period_ns = period_ns

    def forward(self, topic: str, channel: foxglove.Channel, data: bytes) -> None:
        channel.log(data, log_time=self.now_ns if self.mode == "lockstep" else time.time_ns())
        self.forwarded[topic] += 1

    def on_clock(self, msg: Clock) -> None:
        t = cv.time_to_ns(msg.clock)
        if t > self.now_ns:
            self.now_ns = t
            self.server.broadcast_time(t)

    def check_run(self) -> None:
        """Attached to a run (``el view``): leave once none of its processes is left."""
        if not any(_alive(pid) for pid in self.watch_pids):
            self.get_logger().info("the run is over: the bridge leaves")
            self.finished = True

    def on_shutdown(self) -> None:
        self.server.stop()
        self.write_report({"node": "foxglove_bridge", "port": self.port, "forwarded": self.forwarded,
                           "usage": process_usage()},
                          self.report_path, verb="forwarded")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def main(args: list | None = None) -> None:
    raise SystemExit(spin_node(FoxgloveBridge, args))


if __name__ == "__main__":
    main()

