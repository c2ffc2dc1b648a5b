"""What the supervision and the deployment rooms both stand on: the launcher's error, where the
domain locks live, and the prctl calls that tie a child process to the launcher."""
from __future__ import annotations

import ctypes
import signal
from pathlib import Path

DOMAIN_LOCK_DIR = Path("/tmp/el-ros-domains")
"""One lock file per ROS_DOMAIN_ID a run of this machine holds (el_bringup.supervision.processes)."""

PR_SET_NAME = 15
PR_SET_PDEATHSIG = 1
PR_SET_CHILD_SUBREAPER = 36

_libc = ctypes.CDLL("libc.so.6", use_errno=True)


class LaunchError(RuntimeError):
    """The run could not be started or a node failed."""


def die_with_parent() -> None:
    """Get SIGTERM when the parent dies, even by SIGKILL, so no node is left behind."""
    _libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def become_child_subreaper() -> None:
    """Orphaned descendants of this process become its children (the forked nodes, once their
    middle process has exited), so it can wait for them and read their exit codes."""
    _libc.prctl(PR_SET_CHILD_SUBREAPER, 1)


def set_process_name(name: str) -> None:
    """The name ps and top show for this process (15 bytes at most)."""
    _libc.prctl(PR_SET_NAME, ctypes.c_char_p(name.encode()[:15]))
