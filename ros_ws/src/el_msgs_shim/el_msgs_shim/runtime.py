"""The Jazzy main form shared by every node: build, spin on the events executor, shut down."""
from __future__ import annotations

import json
import math
import os
import resource
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from el_core.control_laws import LawError
from el_msgs_shim import conventions as cv


class Finishable:
    """Mixin for a node: ``self.finished = True`` ends :func:`spin_node`'s spin; ``stopping``
    is set once SIGINT/SIGTERM asked the node to finish (it then publishes nothing new).

    Backed by a Future so that the executor waits in C++ for it, instead of a Python loop
    calling ``spin_once`` for every event (measured: that loop was a visible share of a step).
    """

    if TYPE_CHECKING:   # what the mixin uses of the rclpy Node it is mixed into
        exit_code: int

        def create_timer(self, *args: Any, **kwargs: Any) -> Any: ...

        def get_subscriptions_info_by_topic(self, *args: Any, **kwargs: Any) -> Any: ...

        def get_name(self) -> str: ...

    @property
    def finished(self) -> bool:
        return self.finish_future().done()

    @finished.setter
    def finished(self, value: bool) -> None:
        if value and not self.finish_future().done():
            self.finish_future().set_result(True)

    def finish_after_acks(self, publishers, timeout_s: float = cv.STOP_ACK_TIMEOUT_S,
                          recorded: bool = False) -> None:
        """Finish once every subscriber (the recorder too) has acknowledged everything these
        publishers sent, or after ``timeout_s``: a writer that leaves early takes its unacknowledged
        samples with it. ``recorded``: the run is recorded, and a recorder that is not reading
        (being started again) is waited for first, at most RECORDER_RETURN_WAIT_S: without it a
        writer's acknowledgements say nothing of the bag. Polled from a timer, so the executor
        keeps serving meanwhile."""
        if self.finished or getattr(self, "_ack_deadline", None) is not None:
            return
        now = time.monotonic()
        self._ack_deadline = now + timeout_s
        recorder_deadline = now + cv.RECORDER_RETURN_WAIT_S if recorded else now
        zero = Duration(seconds=0)

        held_since = [None]

        def poll():
            now = time.monotonic()
            if now < recorder_deadline and not self.recorder_reads(publishers):
                self._ack_deadline = now + timeout_s
                held_since[0] = None
                return
            if now > self._ack_deadline:
                self.finished = True
            elif not all(p.wait_for_all_acked(zero) for p in publishers):
                held_since[0] = None
            elif not recorded or now - (held_since[0] or now) >= cv.RECORDER_SETTLE_S:
                self.finished = True
            elif held_since[0] is None:
                # A dead recorder leaves the writers' matches a moment before the graph: its
                # reader gone, everything counts as acknowledged while the graph still names it.
                held_since[0] = now
        self.create_timer(0.005, poll)

    def recorder_reads(self, publishers) -> bool:
        """Whether the recorder node has a reader of every one of these publishers' topics."""
        return all(any(i.node_name == cv.RECORDER_NODE for i in self.get_subscriptions_info_by_topic(p.topic_name))
                   for p in publishers)

    stopping = False

    def stop_publishers(self) -> list:
        """The publishers whose last samples must reach their subscribers before the node leaves
        on SIGINT/SIGTERM (the recorder above all); nodes override it."""
        return []

    def on_stop_request(self) -> None:
        """SIGINT or SIGTERM: finish as at the end of a run, after the acknowledgements (a node
        that left at once took its last samples with it: measured, 10 leader and clock messages
        missing from the bag after a SIGINT of the launcher)."""
        # From now on nothing new is published: what was is then all acknowledged before leaving.
        self.stopping = True
        publishers = self.stop_publishers()
        if publishers:
            self.finish_after_acks(publishers)
        else:
            self.finished = True

    def write_report(self, doc: dict, path: str, verb: str = "published",
                     on_error: Callable[[OSError, Path], None] | None = None) -> None:
        """The node's last word: ``VERB {json}`` in its log, and the same document in ``path``
        (DIR/reports/NAME.json, when given), which the launcher reads. A report that cannot be
        written is one error line (``on_error``, or the generic one) and exit code 1; the log
        line above still holds the counts."""
        # The context may already be shut down (SIGINT): print, do not log to /rosout.
        print(f"{verb} " + json.dumps(doc), flush=True)
        if not path:
            return
        try:
            Path(path).write_text(json.dumps(doc) + "\n")
        except OSError as exc:
            if on_error is not None:
                on_error(exc, Path(path))
                return
            print(f"error: {self.get_name()}: cannot write {path}: {exc.strerror or exc}", flush=True)
            self.exit_code = 1

    def status(self) -> dict:
        """What :func:`write_status` writes: the node's report so far (nodes with a ``report``)."""
        report = getattr(self, "report", None)
        return report() if report is not None else {}

    def finish_future(self) -> Future:
        fut = getattr(self, "_finish_future", None)
        if fut is None:
            fut = self._finish_future = Future()
        return fut


def _status_kb(field: str) -> float | None:
    """A memory field of /proc/self/status (``VmHWM``, ``VmRSS``) [kB], None if unreadable."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return float(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return None


def _peak_rss_kb() -> float:
    """Peak resident memory of this process [kB]: VmHWM belongs to the address space made at
    exec, while getrusage's ru_maxrss carries over the parent's peak across fork and exec (a node
    started by a launcher that had analysed a bag reported the launcher's 190 MB, not its 89)."""
    peak = _status_kb("VmHWM")
    return peak if peak is not None else float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def process_usage() -> dict:
    """This process's CPU time [s] (user + system) and peak resident memory [MB], for its report."""
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return {"cpu_s": round(ru.ru_utime + ru.ru_stime, 3), "max_rss_mb": round(_peak_rss_kb() / 1024, 1)}


def write_status(node, path: Path) -> None:
    """The node's status, with its current resident memory and CPU time, written whole (a reader
    never sees half a file). A status that cannot be written is skipped: it is an observation of
    the run, not a part of it."""
    rss = _status_kb("VmRSS")
    doc = {"wall_ns": time.time_ns(), "rss_mb": round(rss / 1024, 2) if rss is not None else None, **node.status()}
    write_whole(path, json.dumps(doc) + "\n")


def write_whole(path: Path, text: str) -> None:
    """``text`` into ``path`` by a rename, so a reader never sees half of it; an observation of
    the run that cannot be written is skipped."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(text)
        tmp.replace(path)
    except OSError:
        pass


def _start_status(node) -> None:
    """A timer for :func:`write_status` when the launcher asked for statuses (cv.STATUS_*_ENV)."""
    where = os.environ.get(cv.STATUS_DIR_ENV)
    try:
        period_s = float(os.environ.get(cv.STATUS_PERIOD_ENV) or 0)
    except ValueError:
        period_s = 0.0
    if where and period_s > 0:
        path = Path(where) / f"{node.get_name()}.json"
        node.create_timer(period_s, lambda: write_status(node, path))


def _stop_on_signals(node, poll_s: float = 0.05) -> None:
    """SIGINT and SIGTERM finish ``node`` between two callbacks instead of raising in one.

    rclpy's own handler ends in KeyboardInterrupt, raised wherever the main thread is: inside a
    callback it can cut a step or a bag write in two (measured: a SIGINTed recorder's
    metadata.yaml counted one message fewer than its MCAP file, because the interrupt landed
    between writing a message and counting it). Here the handler only sets a flag, and a timer
    finishes the node from the executor, after whatever callback was running. Not a guard
    condition (rclpy 7.1.6's events executor refuses them) and not the finish Future itself
    (its lock is not reentrant, and the handler may run while that lock is held).
    """
    requested: list[int] = []
    handled: list[bool] = []

    def handler(signum, frame):
        requested.append(signum)

    def poll():
        # Repeated signals mean nothing more: a parent-death SIGTERM comes once per exiting
        # thread of the launcher (measured: two for some nodes after a SIGKILL of the launcher),
        # and the launcher itself escalates to SIGKILL when a node does not leave.
        if requested and not handled:
            handled.append(True)
            node.on_stop_request()

    node.create_timer(poll_s, poll)
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


TEARDOWN_S = 4.0  # once a node's files are written, its DDS teardown may take this long [s]
TEARDOWN_ALARM_S = math.ceil(TEARDOWN_S) + 2  # the kernel's guard behind TEARDOWN_S [s]


def _bound_teardown(exit_code: int) -> None:
    """Leave with ``exit_code`` if destroying the node and the context takes longer than
    TEARDOWN_S: everything the node had to write is written by now, and a teardown that hangs
    (Fast DDS can, with tens of participants on two cores) must not turn a finished run into a
    failed one.

    Two guards: a Python timer, and, for a teardown that hangs holding the GIL (rclpy's
    destroy_publisher waiting in Fast DDS for its event thread, so the timer can never run),
    the kernel's SIGALRM a little later (cv.TEARDOWN_SIGNAL, default action:
    the process ends). The launcher takes that end, after the node's report, as a clean one."""
    def leave():
        print(f"teardown did not finish within {TEARDOWN_S:g} s: leaving without it", file=sys.stderr, flush=True)
        os._exit(exit_code)
    timer = threading.Timer(TEARDOWN_S, leave)
    timer.daemon = True
    timer.start()
    if exit_code == 0:
        # A failed node must keep its exit code: it is left to the timer (and the launcher).
        signal.signal(cv.TEARDOWN_SIGNAL, signal.SIG_DFL)
        signal.alarm(TEARDOWN_ALARM_S)


def import_message_type(type_name: str):
    """The Python class of a ROS type name ``pkg/msg/Name``; ImportError or AttributeError when
    it is not installed here."""
    pkg, sub, name = type_name.split("/")
    module = __import__(f"{pkg}.{sub}", fromlist=[name])
    return getattr(module, name)


EXIT_WILL_NOT_RECOVER = 2
"""A node's exit code when it would fail the same way if started again: a parameter out of its
range, a journal that is not its own, an arm that diverged. The launcher does not respawn it."""


def spin_node(factory, args=None) -> int:
    """Run the node ``factory()`` until it finishes, Ctrl-C or external shutdown; returns an exit code."""
    # The node installs its own SIGINT/SIGTERM handling once it exists (_stop_on_signals); until
    # then Python's default applies (KeyboardInterrupt, nothing to lose yet).
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = executor = None
    try:
        try:
            node = factory()
        except (ValueError, ParameterException) as exc:
            # A parameter outside its range: one line, not a traceback (the launcher shows the log).
            print(f"error: {exc}", flush=True)
            return EXIT_WILL_NOT_RECOVER
        _stop_on_signals(node)
        _start_status(node)
        # The events executor (C++ event queue) makes about three times the steps/s of the
        # default executor in lockstep (measured, docs/benchmarks.md).
        executor = EventsExecutor()
        executor.add_node(node)
        done = node.finish_future()
        # With no timeout the events executor of rclpy 7.1.6 busy-waits (measured: 100 % CPU per
        # node); with one it sleeps in its event queue.
        while rclpy.ok() and not done.done():
            executor.spin_until_future_complete(done, timeout_sec=1.0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except LawError as exc:
        # A plugin law that raised or gave a bad torque: one line naming it, and the node stops
        # as it is (its journal and files kept); started again it would fail the same way.
        print(f"error: {node.get_name() if node is not None else 'node'}: {exc}", flush=True)
        if node is not None:
            node.exit_code = EXIT_WILL_NOT_RECOVER
    finally:
        if node is not None:
            node.on_shutdown()
            _bound_teardown(node.exit_code)
            if executor is not None:
                # Detach the node from the executor before it is destroyed, so no timer or
                # subscription of a destroyed node is left registered in the event queue.
                executor.remove_node(node)
                executor.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    # After on_shutdown: writing the node's last files can fail too (a full disk). A Ctrl-C
    # before the node existed leaves nothing to report.
    return node.exit_code if node is not None else 0
