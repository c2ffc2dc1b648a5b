"""A run going on: view (Foxglove) and ctl (its parameters and topology services).
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

from el_bringup.cli.args import port_type
from el_bringup.launcher import LaunchError
from el_bringup.project import Project
from el_bringup.runinfo import CtlError, ctl_command, gone, run_file_info, run_info, view_command
from el_bringup.supervision.processes import interface_address, profile_on_interfaces
from el_core.helper_config import BridgeConfig
from el_experiment.run_dir import RunDir


def _ctl_target(project: Project, args, scratch: Path) -> tuple[dict, list[str]]:
    """(what reaches the run, the words of the request): from RUN_DIR (the first word) or from
    --run-file FILE on a machine that has only the run file."""
    words = list(args.words)
    if args.run_file is None:
        if len(words) < 2:
            raise CtlError("ctl: expected RUN_DIR param|topology ..., or --run-file FILE param|topology ...")
        return run_info(Path(words[0])), words[1:]
    profile = project.fastdds_profile(network=True)
    info = run_file_info(Path(args.run_file), profile)
    if info["interfaces"]:
        addresses = [interface_address(n) for n in info["interfaces"]]
        info["fastdds_profile"] = str(profile_on_interfaces(profile, addresses, scratch / "fastdds_interfaces.xml"))
    return info, words


def cmd_ctl(project: Project, args) -> int:
    with tempfile.TemporaryDirectory(prefix="el-ctl-") as scratch:
        try:
            info, words = _ctl_target(project, args, Path(scratch))
            cmd, env = ctl_command(info)
        except (CtlError, LaunchError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        what, words = words[0], words[1:]
        if what not in ("param", "topology"):
            print(f"error: ctl: {what!r}: expected param or topology", file=sys.stderr)
            return 2
        if what == "param" and (not words or words[0] not in ("get", "set", "list", "describe")):
            print("error: ctl param: expected get|set|list|describe NODE [NAME [VALUE]]", file=sys.stderr)
            return 2
        # The topology's words are checked by el_bringup.ctl itself, before this would name the manager.
        node = words[1] if what == "param" and len(words) > 1 else None
        pid = gone(info, node) if node else None
        if pid is not None:
            # Without this a request to a finished run waits for a service that never comes.
            print(f"error: {node} (pid {pid}) is not running: the run is over or the node is gone", file=sys.stderr)
            return 1
        # Its own process: a DDS participant in the run's domain (and host), not in this one.
        return subprocess.run([*cmd, *(["topology"] if what == "topology" else []), *words], env=env).returncode


def cmd_view(project: Project, args) -> int:
    """The Foxglove bridge in the run's domain, as its own DDS participant, until the run ends."""
    try:
        info = run_info(Path(args.run_dir))
        cmd, env = view_command(info, Path(args.run_dir), args.port)
    except CtlError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.run_dir}: serving the run on ws://127.0.0.1:{args.port} until it ends (Ctrl-C to stop); "
          f"layout {RunDir(args.run_dir).foxglove_layout}", flush=True)
    try:
        return subprocess.run(cmd, env=env).returncode
    except KeyboardInterrupt:
        return 130




def _add_view(sub) -> None:
    s = sub.add_parser("view", help="serve a running run live to Foxglove (ws://127.0.0.1:PORT) until it ends")
    s.add_argument("run_dir", metavar="RUN_DIR")
    s.add_argument("--port", type=port_type, default=BridgeConfig.port,
                   help=f"TCP port of the WebSocket server (default {BridgeConfig.port})")
    s.set_defaults(func=cmd_view)


def _add_ctl(sub) -> None:
    s = sub.add_parser("ctl", help="live control of a running run: 'param get|set|list|describe NODE ...' (what "
                       "ros2 param does, for a user without ros2cli); 'topology outage sensing|estimate on|off', "
                       "'topology hold on|off', 'topology switch J' (the topology manager's services)")
    s.add_argument("--run-file", metavar="FILE", help="reach the run its run file describes, from any machine "
                   "that has the file (instead of RUN_DIR)")
    s.add_argument("words", nargs="+", metavar="RUN_DIR param|topology ...",
                   help="param: VERB NODE [NAME [VALUE]]; topology: outage F on|off, hold on|off, switch J")
    s.set_defaults(func=cmd_ctl)


def add_commands(sub) -> None:
    """This family's commands, on the command line's subparsers."""
    _add_view(sub)
    _add_ctl(sub)
