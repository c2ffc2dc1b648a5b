"""How the tests' probes (stand-alone rclpy scripts) end once their result is printed: DDS's
graceful teardown, so the run's participants see them leave at once rather than at their lease's
end, but bounded. Fast DDS's teardown can hang on two loaded cores (el_msgs_shim.runtime bounds
the nodes' own for that reason), and a probe that has done its work must not fail its test."""
import os
import signal
import sys

import rclpy

TEARDOWN_BOUND_S = 15


def _leave(_signum, _frame) -> None:
    print(f"probe: DDS teardown exceeded {TEARDOWN_BOUND_S} s; leaving without it",
          file=sys.stderr, flush=True)
    os._exit(0)


def end(node) -> None:
    """Destroy ``node`` and shut rclpy down, leaving after TEARDOWN_BOUND_S at most."""
    sys.stdout.flush()
    signal.signal(signal.SIGALRM, _leave)
    signal.alarm(TEARDOWN_BOUND_S)
    node.destroy_node()
    rclpy.try_shutdown()
    signal.alarm(0)
