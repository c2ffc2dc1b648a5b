"""Where a run is and how to reach it (DIR/run.json), without ROS: what the command line needs to
start ``el_bringup.ctl`` in the run's domain, host and profile."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from el_bringup.supervision.processes import MAX_DOMAIN_ID, ros_env
from el_experiment.run_dir import RunDir
from el_experiment.runfile import RunFile, RunFileError, read_run_file
from el_msgs_shim.conventions import RUN_KEY_ENV
from el_msgs_shim.starts import START_ENV, StartError, check_start_id


class CtlError(RuntimeError):
    """A request that could not be made or was refused; the message is one line."""


def run_info(run_dir: Path) -> dict:
    """DIR/run.json, written by the launcher: the run's domain, Fast DDS profile, and where to reach it."""
    try:
        info = RunDir(run_dir).read_run_info()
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


def gone(info: dict, node: str) -> int | None:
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


def run_file_info(path: Path, profile: Path) -> dict:
    """What reaches a run from a machine that has only its run file (``scripts/el ctl --run-file``):
    its domain and discovery server, and ``profile`` (the network profile, on the run file's
    interfaces when it names some)."""
    rf = _read(path)
    return {"domain_id": rf.domain_id, "fastdds_profile": str(profile), "discovery_server": rf.discovery_server,
            "run_file": str(path), "interfaces": list(rf.interfaces)}


def _read(path: Path) -> RunFile:
    try:
        return read_run_file(Path(path))
    except RunFileError as exc:
        raise CtlError(str(exc)) from None


def ctl_command(info: dict) -> tuple[list[str], dict]:
    """The command prefix and the environment that reach the run's nodes, with the run's key
    (from the run file run.json names) to seal the operator's changes with."""
    # The nodes' own environment (processes.ros_env), with the profile they used.
    env = ros_env(info["domain_id"], Path(info["fastdds_profile"]))
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = info["fastdds_profile"]
    env.pop(RUN_KEY_ENV, None)
    env.pop(START_ENV, None)
    if info.get("run_file"):
        env[RUN_KEY_ENV] = _read(Path(info["run_file"])).key
    if info.get("start_id"):
        # The start run.json names: its nodes take seals made with that start's key alone.
        try:
            env[START_ENV] = check_start_id(info["start_id"], "run.json: start_id")
        except StartError as exc:
            raise CtlError(str(exc)) from None
    if info.get("discovery_server"):
        env["ROS_DISCOVERY_SERVER"] = info["discovery_server"]
        env["ROS_SUPER_CLIENT"] = "TRUE"
    prefix = ["ip", "netns", "exec", info["namespace"]] if info.get("namespace") else []
    return [*prefix, sys.executable, "-m", "el_bringup.ctl"], env


def view_command(info: dict, run_dir: Path, port: int) -> tuple[list[str], dict]:
    """The Foxglove bridge's command and environment for a run on this machine: in the run's
    domain, watching the run's processes (it leaves when they are gone)."""
    if info.get("namespace"):
        raise CtlError(f"{run_dir}: a deployed run's nodes live in network namespaces; their loopback is not "
                       "this machine's, so no viewer here can reach a bridge there")
    pids = {n: p for n, p in (info.get("pids") or {}).items()
            if isinstance(p, int) and not isinstance(p, bool) and p > 0}
    if not pids or all(gone(info, n) for n in pids):
        raise CtlError(f"{run_dir}: the run is not going on (none of the processes run.json names is alive)")
    agents = sorted(int(n.split("_", 1)[1]) for n in pids if n.startswith("agent_") and n[6:].isdigit())
    cmd, env = ctl_command(info)
    params = {"port": port, "mode": info.get("mode", "lockstep"), "watch_pids": sorted(pids.values()),
              "agent_ids": agents or [0], "layout_path": str(RunDir(run_dir).foxglove_layout)}
    if isinstance(info.get("world_cell"), (int, float)):
        params["world_cell"] = float(info["world_cell"])
    if isinstance(info.get("joints"), int) and 1 <= info["joints"] <= 64:
        params["joints"] = info["joints"]
    args = [a for k, v in params.items() for a in ("-p", f"{k}:={json.dumps(v)}")]
    return [*cmd[:-2], "-m", "el_foxglove.bridge_node", "--ros-args", "-r", "__node:=foxglove_view", *args], env
