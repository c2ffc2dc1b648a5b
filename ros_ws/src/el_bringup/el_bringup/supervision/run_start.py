"""Which start of its run a launcher's nodes join (el_msgs_shim.starts).

The launcher that runs the leader decides: a run directory that holds a start of this run file
which never ended (its launcher was killed, or its machine went down) is rejoined, and anything
else is a new start with a fresh identity. Every other launcher asks the leader over DDS and
joins that start; it resumes its nodes from their journals when its directory holds the same
start, starts afresh when its directory holds none (or one that ended), and refuses a directory
of another start that never ended, whose journals belong to that one.
"""
from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from el_bringup.supervision.processes import LaunchError
from el_experiment.run_dir import RunDir
from el_msgs_shim.conventions import RUN_KEY_ENV
from el_msgs_shim.starts import START_ENV, StartError, check_start_id, new_start_id, start_key

ASK_SLACK_S = 30.0   # the asking process's own start-up and teardown, beyond its wait for an answer


@dataclass(frozen=True)
class Start:
    """The start a launcher's nodes join: its identity, and whether they resume into it."""

    start_id: str
    rejoined: bool

    def node_env(self, run_key: str) -> dict[str, str]:
        """What the nodes' environment holds of it: the start's key (never the run file's) and identity."""
        return {RUN_KEY_ENV: start_key(run_key, self.start_id), START_ENV: self.start_id}


def unended_start(out: Path, run_id: str | None) -> str | None:
    """The start of run ``run_id`` that DIR/run.json names, if its launcher never ended it."""
    try:
        info = RunDir(out).read_run_info()
    except (OSError, ValueError):
        return None
    if not isinstance(info, dict) or run_id is None or info.get("run_id") != run_id or info.get("ended"):
        return None
    try:
        return check_start_id(info.get("start_id"), f"{out}/run.json")
    except StartError:
        return None


def ask_leader(env: dict[str, str], run_key: str, timeout_s: float) -> str:
    """The start the run's leader is in, asked from a process of its own in the run's domain."""
    cmd = [sys.executable, "-m", "el_msgs_shim.start_rendezvous", f"{timeout_s:g}"]
    try:
        res = subprocess.run(cmd, env={**env, RUN_KEY_ENV: run_key}, capture_output=True, text=True,
                             timeout=timeout_s + ASK_SLACK_S)
    except subprocess.TimeoutExpired:
        raise LaunchError(f"the run's leader did not say which start it is in within {timeout_s:g} s") from None
    if res.returncode != 0:
        lines = (res.stderr or res.stdout).strip().splitlines()
        raise LaunchError(lines[-1].removeprefix("error: ") if lines else f"start query exited {res.returncode}")
    try:
        return check_start_id(res.stdout.strip(), "the run's leader")
    except StartError as exc:
        raise LaunchError(str(exc)) from None


def choose_start(out: Path, run_id: str | None, leads: bool, ask: Callable[[], str]) -> Start:
    """The start this launcher's nodes join (module docstring); ``leads``: it runs the leader;
    ``ask`` asks the leader (:func:`ask_leader`)."""
    earlier = unended_start(out, run_id)
    if leads:
        return Start(earlier or new_start_id(), earlier is not None)
    current = ask()
    if earlier is not None and earlier != current:
        raise LaunchError(f"{out} holds start {earlier[:8]} of this run file, which never ended, and its nodes' "
                          f"journals; the run's leader is in start {current[:8]}: give this launcher a fresh --out")
    return Start(current, earlier == current)
