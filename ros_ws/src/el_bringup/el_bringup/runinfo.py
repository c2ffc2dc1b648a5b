"""Where a run is and how to reach it (DIR/run.json), without ROS: what the command line needs to
start ``el_bringup.ctl`` in the run's domain, host and profile."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from el_bringup.processes import ros_env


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
    return info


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
