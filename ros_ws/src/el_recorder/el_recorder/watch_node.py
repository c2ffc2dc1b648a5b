"""The launcher's eyes on the part of a run that other machines run.

A launcher of a run split over machines (``scripts/el run --run-file FILE --nodes NAMES``) starts
its own nodes and this one. It learns over DDS, never from another machine's files, what the
launcher needs: how far the run has got (the recorder's progress in a recorded lockstep run, the
leader's samples in one without a recorder, the wall clock from /el/start in realtime; each
tagged with the run's key, so a stranger cannot fake it) and which nodes of the run are on the
graph. It writes both, whole and renamed, every ``period_s``: DIR/samples/watch.progress
(simulated seconds) and DIR/samples/watch.graph (JSON: the run's nodes seen now, and those seen
once and gone since). In realtime it also estimates this machine's clock against the leader's
from the leader's samples (el_core.clock.OffsetEstimate) into DIR/samples/watch.clock (JSON). It
publishes nothing and leaves when the launcher stops it.
"""
from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from el_core.clock import OffsetEstimate, wall_clock_ns
from el_core.helper_config import WatchConfig
from el_core.stamps import StampError, run_time_of
from el_msgs_shim import conventions as cv
from el_msgs_shim.auth import Authenticator
from el_msgs_shim.params import declare_all
from el_msgs_shim.runtime import Finishable, spin_node, write_whole


class WatchNode(Finishable, Node):
    def __init__(self) -> None:
        super().__init__("watch_" + (os.uname().nodename.replace("-", "_").replace(".", "_") or "host"))
        cfg = WatchConfig.from_parameters(declare_all(self, WatchConfig.table()))
        self.mode, recorded, self.nodes = cfg.mode, cfg.recorded, set(cfg.run_nodes)
        self.period_ns = round(cfg.communication_period_s * 1e9)
        self.progress_path, self.graph_path = Path(cfg.progress_path), Path(cfg.graph_path)
        self.clock_path = Path(cfg.clock_path)
        self.offset = OffsetEstimate()
        every_s = cfg.write_period_s
        self.auth = Authenticator(os.environ.get(cv.RUN_KEY_ENV) or None)
        self.t_ns = -1
        self.epoch_ns = 0
        self.seen: set[str] = set()
        self.exit_code = 0
        self.finished = False
        if self.mode == "realtime":
            self.create_subscription(Header, cv.START_TOPIC, self.on_start, cv.START_QOS, raw=True)
            self.create_subscription(JointState, cv.LEADER_TOPIC, self.on_leader_clock, cv.SAMPLE_LATE_READER_QOS,
                                     raw=True)
        elif recorded:
            self.create_subscription(Header, cv.RECORDER_PROGRESS_TOPIC, self.on_progress,
                                     cv.RECORDER_PROGRESS_QOS, raw=True)
        else:
            self.create_subscription(JointState, cv.LEADER_TOPIC, self.on_leader, cv.SAMPLE_LATE_READER_QOS,
                                     raw=True)
        self.create_timer(every_s, self.write)

    def _time(self, topic: str, msg: bytes, frame: str) -> int:
        self.auth.check(topic, msg)
        return cv.decode_header_bytes(msg, frame) if frame else cv.decode_joint_header(msg, 0)

    def on_progress(self, msg: bytes) -> None:
        with contextlib.suppress(cv.MessageError):
            self.t_ns = max(self.t_ns, self._time(cv.RECORDER_PROGRESS_TOPIC, msg, cv.RECORDER_FRAME))

    def on_leader(self, msg: bytes) -> None:
        with contextlib.suppress(cv.MessageError):
            self.t_ns = max(self.t_ns, self._time(cv.LEADER_TOPIC, msg, ""))

    def on_leader_clock(self, msg: bytes) -> None:
        """Realtime: a leader sample's stamp (the leader's clock) against its arrival (this one)."""
        arrival = wall_clock_ns()
        try:
            stamp = self._time(cv.LEADER_TOPIC, msg, "")
        except cv.MessageError:
            return
        if stamp > 0:   # sample 0 goes before the epoch exists, stamped 0
            self.offset.add(arrival, stamp)

    def on_start(self, msg: bytes) -> None:
        with contextlib.suppress(cv.MessageError):
            self.epoch_ns = self._time(cv.START_TOPIC, msg, cv.START_FRAME)

    def write(self) -> None:
        if self.mode == "realtime" and self.epoch_ns > 0:
            try:
                self.t_ns = max(0, run_time_of(wall_clock_ns(), self.epoch_ns))
            except StampError:
                self.t_ns = 0
        if self.t_ns >= 0:
            write_whole(self.progress_path, f"{self.t_ns / 1e9!r}\n")
        now = set(self.get_node_names()) & self.nodes
        self.seen |= now
        write_whole(self.graph_path, json.dumps({"present": sorted(now), "gone": sorted(self.seen - now)}) + "\n")
        if self.offset.samples:
            write_whole(self.clock_path, json.dumps(self.offset.summary()) + "\n")

    def on_shutdown(self) -> None:
        pass


def main(args=None) -> None:
    raise SystemExit(spin_node(WatchNode, args))


if __name__ == "__main__":
    main()
