"""The Jazzy main form shared by every node: build, spin on the events executor, shut down."""
from __future__ import annotations

import time

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.task import Future


class Finishable:
    """Mixin for a node: ``self.finished = True`` ends :func:`spin_node`'s spin.

    Backed by a Future so that the executor waits in C++ for it, instead of a Python loop
    calling ``spin_once`` for every event (measured: that loop was a visible share of a step).
    """

    @property
    def finished(self) -> bool:
        return self.finish_future().done()

    @finished.setter
    def finished(self, value: bool) -> None:
        if value and not self.finish_future().done():
            self.finish_future().set_result(True)

    def finish_after_acks(self, publishers, timeout_s: float = 2.0) -> None:
        """Finish once every subscriber (the recorder too) has acknowledged everything these
        publishers sent, or after ``timeout_s``: a writer that leaves early takes its unacknowledged
        samples with it. Polled from a timer, so the executor keeps serving meanwhile."""
        if self.finished or getattr(self, "_ack_deadline", None) is not None:
            return
        self._ack_deadline = deadline = time.monotonic() + timeout_s
        zero = Duration(seconds=0)

        def poll():
            if all(p.wait_for_all_acked(zero) for p in publishers) or time.monotonic() > deadline:
                self.finished = True
        self.create_timer(0.005, poll)

    def finish_future(self) -> Future:
        fut = getattr(self, "_finish_future", None)
        if fut is None:
            fut = self._finish_future = Future()
        return fut


def spin_node(factory, args=None) -> int:
    """Run the node ``factory()`` until it finishes, Ctrl-C or external shutdown; returns an exit code."""
    rclpy.init(args=args)
    node = executor = None
    try:
        node = factory()
        # The events executor (C++ event queue) makes about three times the steps/s of the
        # default executor in lockstep (measured, README 'Speed').
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
        executor.add_node(node)
        done = node.finish_future()
        # With no timeout the events executor of rclpy 7.1.6 busy-waits (measured: 100 % CPU per
        # node); with one it sleeps in its event queue.
        while rclpy.ok() and not done.done():
            executor.spin_until_future_complete(done, timeout_sec=1.0)
        return node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            node.on_shutdown()
            if executor is not None:
                # Detach the node from the executor before it is destroyed, so no timer or
                # subscription of a destroyed node is left registered in the event queue.
                executor.remove_node(node)
                executor.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
