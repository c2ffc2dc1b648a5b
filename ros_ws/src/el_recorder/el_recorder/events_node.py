"""The run's events on a topic: the launcher writes each partition, reconnection and kill of a
deployed run to DIR/events.jsonl as it happens; this node publishes every new line on
``/el/events`` (diagnostic_msgs/DiagnosticArray, reliable, transient local), so that the recorder
records it beside the samples and ``ros2 topic echo /el/events`` shows it live.

It runs on the deployment's first host; it reads the file as the launcher appends to it and
leaves when asked to stop, once the recorder has acknowledged every event.
"""
from __future__ import annotations

import json
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from el_core.helper_config import EventsConfig
from el_msgs_shim import conventions as cv
from el_msgs_shim import diagnostics as diag
from el_msgs_shim.params import declare_all
from el_msgs_shim.runtime import Finishable, spin_node

MAX_LINE_BYTES = 64 * 1024


class EventsNode(Finishable, Node):
    def __init__(self) -> None:
        super().__init__("events")
        cfg = EventsConfig.from_parameters(declare_all(self, EventsConfig.table()))
        self.path, self.report_path, poll_s = Path(cfg.events_path), cfg.report_path, cfg.poll_period_s
        self.pub = self.create_publisher(DiagnosticArray, cv.EVENTS_TOPIC, cv.EVENTS_QOS)
        self.published = {cv.EVENTS_TOPIC: 0}
        self.offset = 0
        self.exit_code = 0
        self.finished = False
        self.create_timer(poll_s, self.poll)

    def poll(self) -> None:
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self.offset)
                chunk = fh.read(MAX_LINE_BYTES * 16)
        except OSError:
            return
        # Only whole lines: the launcher may be in the middle of one.
        end = chunk.rfind(b"\n") + 1
        for line in chunk[:end].splitlines():
            try:
                event = json.loads(line)
            except ValueError:
                self.get_logger().warning(f"{self.path}: a line that is not JSON was skipped")
                continue
            if isinstance(event, dict):
                self.pub.publish(diag.encode_event(event))
                self.published[cv.EVENTS_TOPIC] += 1
        self.offset += end

    def stop_publishers(self) -> list:
        self.poll()
        return [self.pub]

    def on_shutdown(self) -> None:
        doc = {"node": "events", "published": self.published}
        self.write_report(doc, self.report_path)


def main(args=None) -> None:
    raise SystemExit(spin_node(EventsNode, args))


if __name__ == "__main__":
    main()
