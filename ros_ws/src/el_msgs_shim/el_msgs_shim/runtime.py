"""The Jazzy main form shared by every node: build, spin on the events executor, shut down."""
from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException


def spin_node(factory, args=None) -> int:
    """Run the node ``factory()`` until it finishes, Ctrl-C or external shutdown; returns an exit code."""
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        # The events executor (C++ event queue) makes about three times the steps/s of the
        # default executor in lockstep (measured, README 'Speed').
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.finished:
            executor.spin_once(timeout_sec=0.2)
        return node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            node.on_shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
