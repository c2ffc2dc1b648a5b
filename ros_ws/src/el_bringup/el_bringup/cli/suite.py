"""``scripts/el test``: pytest over the project's tests, on two workers where the machine has them.
"""
from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from el_bringup.project import Project

QUICK_MARKERS = "not cli and not system and not slow"


TEST_WORKERS = 2


def workers(args: Sequence[str]) -> list[str]:
    """pytest-xdist's options for the suite or a tier: two workers, a module's tests on one
    (``--dist loadgroup``), unless the arguments choose (``-n``, ``--dist``, ``-p no:xdist``) or
    the machine has a single core. On two cores the serial suite keeps them about 60 % busy (its
    runs wait on discovery, the wall clock, timeouts); two workers fill the rest
    (docs/benchmarks.md, "Test suite")."""
    chosen = any(a in ("--numprocesses", "--dist", "no:xdist") or a.startswith(("-n", "--numprocesses=", "--dist="))
                 for a in args)
    if chosen or (os.cpu_count() or 1) < TEST_WORKERS:
        return []
    return ["-n", str(TEST_WORKERS), "--dist", "loadgroup"]


def cmd_test(project: Project, pytest_args: Sequence[str]) -> int:
    """pytest over tests/ (or over the paths among ``pytest_args``); ``--quick``: the pure tier only."""
    if project.source_tree is None:
        print("el test: the tests are in a clone of the project (set EL_ROOT or run inside one)", file=sys.stderr)
        return 2
    args = list(pytest_args)
    quick = "--quick" in args
    args = [a for a in args if a != "--quick"]
    root = project.source_tree
    picked = any(not a.startswith("-") and Path(a.split("::")[0]).exists() for a in args)
    cmd = [sys.executable, "-m", "pytest", *([] if picked else [str(root / "tests")]), "-p", "no:cacheprovider",
           *(["-m", QUICK_MARKERS] if quick else []), *([] if picked else workers(args)), *args]
    env = dict(os.environ, EL_ROOT=str(root))
    # Every test leases a free domain of its own; a shell's ROS_DOMAIN_ID would put them all on one.
    env.pop("ROS_DOMAIN_ID", None)
    rc = subprocess.call(cmd, cwd=root, env=env)
    if rc == 5:
        print("scripts/el test: pytest collected no tests", file=sys.stderr)
        return 1
    return rc




def _add_test(sub) -> None:
    sub.add_parser("test", help="run the test suite (--quick: the pure tier; other arguments go to pytest)")


def add_commands(sub) -> None:
    """This family's commands, on the command line's subparsers."""
    _add_test(sub)
