"""A stand-in node for the teardown tests: a real rclpy node run by el_msgs_shim.runtime's
spin_node, which finishes at once, writes its report to its ``report_path`` parameter (none when it is
empty) and then hangs in its teardown as rclpy's destroy_publisher was seen to: in C,
holding the GIL, for a minute; or, with ``teardown_s`` > 0, tears down for that long with
SIGINT at its default action, as a process does once Python has finalized."""
import ctypes
import json
import signal
import time
from pathlib import Path

from rclpy.node import Node
from std_msgs.msg import Header

from el_msgs_shim.runtime import Finishable, spin_node


class TeardownProbe(Finishable, Node):
    exit_code = 0

    def __init__(self) -> None:
        super().__init__("teardown_probe")
        self.report_path = self.declare_parameter("report_path", "").value
        self.teardown_s = self.declare_parameter("teardown_s", 0.0).value
        self.pub = self.create_publisher(Header, "/el/probe", 1)
        self.finished = True

    def on_shutdown(self) -> None:
        if self.report_path:
            Path(self.report_path).write_text(json.dumps({"node": self.get_name()}) + "\n")

    def destroy_node(self) -> None:
        if self.teardown_s > 0:
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            time.sleep(self.teardown_s)
        else:
            # A C function called without releasing the GIL (ctypes.PyDLL keeps it).
            ctypes.PyDLL(None).sleep(60)
        super().destroy_node()


def main(args=None) -> None:
    raise SystemExit(spin_node(TeardownProbe, args))


if __name__ == "__main__":
    main()
