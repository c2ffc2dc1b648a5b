"""Where a run is and how to reach it (DIR/run.json), without ROS: what the command line needs to
start ``el_bringup.ctl`` in the run's domain, host and profile."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Optional

from el_bringup.processes import MAX_DOMAIN_ID, ros_env


class CtlError(RuntimeError):
    """A request that could not be made or was refused; the message is one line."""


def run_info(run_dir: Path) -> dict:
    """DIR/run.json, written by the launcher: the run's domain, Fast DDS profile, and where to reach it."""
    try:
        info = json.loads((Path(run_dir) / "run.json").read_text())
    except (OSError, ValueError) as exc:
        raise CtlError(f"{run_dir}: not a run directory of a running or finished run (no readable run.json: "
                       f"{getattr(exc, 'strerror', None) or exc})") from None
    if not isinstance(info, dict) or not isinstance(info.get("domain_id"), int):
        raise CtlError(f"{run_dir}/run.json: no domain_id in it")
    if isinstance(info["domain_id"], bool) or not 0 <= info["domain_id"] <= MAX_DOMAIN_ID:
        raise CtlError(f"{run_dir}/run.json: domain_id {info['domain_id']!r} is not a ROS_DOMAIN_ID in "
                       f"0..{MAX_DOMAIN_ID}")
    if not isinstance(info.get("fastdds_profile"), str):
        raise CtlError(f"{run_dir}/run.json: no fastdds_profile in it")
    return info


def gone(info: dict, node: str) -> Optional[int]:
    """The pid run.json names for ``node`` when that process is no longer alive, else None (the
    node is alive, or run.json names no pid for it: a node started on another machine)."""
    pid = (info.get("pids") or {}).get(node)
    if not isinstance(pid, int) or isinstance(pid, bool) or pid <= 0:
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return pid
    except PermissionError:
        return None   # alive, another user's
    return None


def ctl_command(info: dict) -> tuple[list[str], dict]:
    """The command prefix and the environment that reach the run's nodes."""
    # The nodes' own environment (processes.ros_env), with the profile they used.
    env = ros_env(info["domain_id"], Path(info["fastdds_profile"]))
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = info["fastdds_profile"]
    if info.get("discovery_server"):
        env["ROS_DISCOVERY_SERVER"] = info["discovery_server"]
        env["ROS_SUPER_CLIENT"] = "TRUE"
    prefix = ["ip", "netns", "exec", info["namespace"]] if info.get("namespace") else []
    return [*prefix, sys.executable, "-m", "el_bringup.ctl"], env
