"""The distributed run: run-file, run (on this machine, on emulated hosts, over ssh), soak.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from el_bringup.cli.args import (
    OPEN_CONTROL_HELP,
    SET_HELP,
    bag_mib_type,
    domain_id_type,
    duration_type,
    host_count_type,
    host_port_type,
    interval_type,
    load,
    minutes_type,
    port_type,
    run_domain,
    run_file_domain,
    settle_type,
)
from el_bringup.console import print_run
from el_bringup.deployment.remote import RemoteOptions, deploy_over_ssh
from el_bringup.launcher import MODES, LaunchError, RunOptions, recorded_requests, run
from el_bringup.nodes import node_names
from el_bringup.project import Project, locate
from el_bringup.studies.soak import SoakError, SoakOptions, soak, soak_lines
from el_core.helper_config import BridgeConfig
from el_experiment.deployment import Deployment, load_deployment, spread
from el_experiment.run_dir import RunDir
from el_experiment.runfile import new_run_file, read_run_file, write_run_file
from el_experiment.scenario import Scenario


def load_run_deployment(project: Project, sc: Scenario, deploy: str | None, hosts: int | None,
                        record: bool) -> Deployment | None:
    """The deployment of ``--deploy FILE`` or ``--hosts N`` (raises DeploymentError), or None."""
    nodes, agents = node_names(sc, record)
    if deploy:
        return load_deployment(project.deployment_path(deploy), nodes, agents, sc.duration_s)
    if hosts:
        return spread(hosts, nodes, agents)
    return None


def _respawn_nodes(sc, value: str | None, record: bool) -> tuple[str, ...]:
    """``--respawn`` (every node) or ``--respawn NODE,NODE``, checked against the run's nodes."""
    if value is None:
        return ()
    if value == "all":
        return ("all",)
    names = tuple(n for n in value.split(",") if n)
    known = node_names(sc, record)[0]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise SystemExit(f"el run: error: --respawn: {', '.join(unknown)} is not a node of this run "
                         f"({', '.join(known)})")
    return names


def _storm_period(sc, value: float | None) -> float | None:
    """--fault-storm SECONDS: positive, finite, and shorter than the run (else one line, exit 2)."""
    if value is None:
        return None
    if not (math.isfinite(value) and 0 < value < sc.duration_s):
        raise SystemExit(f"el run: error: --fault-storm: {value:g} s must be positive and shorter than the run "
                         f"({sc.duration_s:g} s)")
    return value


def _positive_storm(value: float | None) -> float | None:
    """soak --fault-storm SECONDS: positive and finite (the soak's length is known only later)."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise SystemExit(f"el soak: error: --fault-storm: {value:g} s must be positive")
    return value


def _fault_group(args) -> int:
    """--fault-group N: with --fault-storm only, and at least 1 (else one line, exit 2)."""
    if args.fault_group is None:
        return 1
    if args.fault_storm is None:
        raise SystemExit("el run: error: --fault-group goes with --fault-storm SECONDS")
    if args.fault_group < 1:
        raise SystemExit(f"el run: error: --fault-group: {args.fault_group} must be at least 1")
    return args.fault_group


def cmd_run_file(project: Project, args) -> int:
    sc = load(project, args.scenario, args.duration, args.set)
    domain = run_file_domain(args.domain_id)
    rf = new_run_file(sc, domain, args.mode, args.duration, args.discovery_server, tuple(args.interface),
                      open_control=args.open_control)
    write_run_file(rf, Path(args.file))
    print(f"{args.file}: run {rf.run_id[:12]} of {sc.name} ({rf.mode}, {rf.duration_s:g} s) on ROS_DOMAIN_ID={domain}; "
          f"copy it to every machine of the run (it holds the run's key: mode 0600, keep it so), then on each: "
          f"scripts/el run --run-file FILE --nodes NAMES --out DIR")
    return 0


def _run_file_scenario(project: Project, args):
    """--run-file: the run file and its scenario (written to DIR/scenario.yaml). A SCENARIO or a
    --mode given beside it must be the run file's: otherwise one line and exit 2."""
    rf = read_run_file(Path(args.run_file))
    if args.scenario and not rf.same_scenario(load(project, args.scenario)):
        print(f"error: {args.scenario} is not the scenario of the run file {args.run_file} ({rf.scenario_name}, "
              f"from {rf.scenario_source}): give the same one, or none", file=sys.stderr)
        raise SystemExit(2)
    if args.mode_given is not None and args.mode_given != rf.mode:
        print(f"error: --mode {args.mode_given}: the run file {args.run_file} is a {rf.mode} run", file=sys.stderr)
        raise SystemExit(2)
    out = Path(args.out) if args.out else project.runs / f"{rf.scenario_name}-{rf.run_id[:12]}"
    out.mkdir(parents=True, exist_ok=True)
    return rf, rf.scenario(RunDir(out).scenario_copy), out


def cmd_run(project: Project, args) -> int:
    if args.run_file:
        return _run_with_file(project, args)
    if not args.scenario:
        print("error: el run: give a SCENARIO, or --run-file FILE", file=sys.stderr)
        return 2
    sc = load(project, args.scenario, args.duration, args.set)
    if args.deploy and args.hosts:
        print("error: --deploy and --hosts: give one of them", file=sys.stderr)
        return 2
    dep = load_run_deployment(project, sc, args.deploy, args.hosts, not args.no_record)
    if dep is not None and dep.remote:
        return _run_over_ssh(sc, dep, args)
    if args.ssh_config:
        print("error: --ssh-config is for a deployment of machines reached over ssh (hosts with ssh: USER@ADDRESS)",
              file=sys.stderr)
        return 2
    try:
        requests = recorded_requests(Path(args.replay_requests)) if args.replay_requests else ()
        options = RunOptions(mode=args.mode_given or "lockstep", domain_id=run_domain(args.domain_id),
                             nodes=tuple(args.nodes.split(",")) if args.nodes else None, network=args.network,
                             record=not args.no_record, stall_timeout_s=args.stall_timeout, deployment=dep,
                             respawn=_respawn_nodes(sc, args.respawn, not args.no_record),
                             topology_requests=requests, forkserver=not args.exec_nodes,
                             foxglove_port=args.foxglove, fault_storm_s=_storm_period(sc, args.fault_storm),
                             fault_seed=args.fault_seed, fault_group=_fault_group(args),
                             max_bagfile_size=int(args.max_bag_size * 2 ** 20),
                             open_control=args.open_control)
        result = run(sc, Path(args.out) if args.out else None, options)
    except LaunchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print_run(sc, result)
    return result.exit_code


def cmd_soak(project: Project, args) -> int:
    sc = load(project, args.scenario)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else project.runs / f"{sc.name}-soak-{args.mode}-{stamp}"
    options = SoakOptions(minutes=args.minutes, mode=args.mode, interval_s=args.interval, settle_s=args.settle,
                          max_bag_mb=args.max_bag_size, domain_id=run_domain(args.domain_id),
                          fault_storm_s=_positive_storm(args.fault_storm), fault_group=_fault_group(args),
                          fault_seed=args.fault_seed)
    try:
        doc = soak(sc, out, options)
    except (LaunchError, SoakError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for line in soak_lines(doc):
        print(line)
    return 0 if doc["flat"] else 1


def _run_over_ssh(sc: Scenario, dep: Deployment, args) -> int:
    """``el run SCENARIO --deploy FILE`` whose hosts are machines reached over ssh (el_bringup.deployment.remote)."""
    local_only = [flag for flag, given in (("--nodes", args.nodes), ("--network", args.network),
                                           ("--foxglove", args.foxglove is not None),
                                           ("--fault-storm", args.fault_storm is not None),
                                           ("--replay-requests", args.replay_requests),
                                           ("--exec-nodes", args.exec_nodes))
                  if given]
    if local_only:
        print(f"error: --deploy {args.deploy}: {', '.join(local_only)} cannot go with machines reached over ssh "
              f"(each host's launcher runs its own nodes)", file=sys.stderr)
        return 2
    rf = new_run_file(sc, run_file_domain(args.domain_id), args.mode_given or "lockstep", sc.duration_s,
                      open_control=args.open_control)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else locate().runs / f"{sc.name}-{dep.name}-{stamp}"
    options = RemoteOptions(ssh_config=Path(args.ssh_config) if args.ssh_config else None,
                            respawn=_respawn_nodes(sc, args.respawn, not args.no_record),
                            stall_timeout_s=args.stall_timeout, max_bag_mib=args.max_bag_size,
                            record=not args.no_record)
    return deploy_over_ssh(sc, dep, rf, out, options)


def _run_with_file(project: Project, args) -> int:
    """``el run --run-file FILE --nodes NAMES``: this machine's nodes of a run of several machines."""
    if args.deploy or args.hosts or args.duration is not None or args.open_control or args.set:
        print("error: --run-file: the run file fixes the run; --deploy, --hosts, --duration, --set and "
              "--open-control cannot go with it", file=sys.stderr)
        return 2
    rf, sc, out = _run_file_scenario(project, args)
    nodes = tuple(args.nodes.split(",")) if args.nodes else None
    options = RunOptions(mode=rf.mode, domain_id=rf.domain_id, nodes=nodes, network=True, record=not args.no_record,
                         stall_timeout_s=args.stall_timeout,
                         respawn=_respawn_nodes(sc, args.respawn, not args.no_record), forkserver=not args.exec_nodes,
                         max_bagfile_size=int(args.max_bag_size * 2 ** 20), run_key=rf.key, run_id=rf.run_id,
                         interfaces=tuple(args.interface) or rf.interfaces, discovery_server=rf.discovery_server,
                         open_control=rf.open_control, run_file=Path(args.run_file),
                         fault_storm_s=_storm_period(sc, args.fault_storm), fault_seed=args.fault_seed,
                         fault_group=_fault_group(args))
    try:
        result = run(sc, out, options)
    except LaunchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print_run(sc, result)
    return result.exit_code




def _add_run_file(sub) -> None:
    s = sub.add_parser("run-file", help="write the run file of a run split over machines (its scenario, domain, "
                       "mode, duration and key), for 'el run --run-file' on each")
    s.add_argument("scenario")
    s.add_argument("file")
    s.add_argument("--duration", type=duration_type, help="cut the scenario to S seconds")
    s.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help=SET_HELP)
    s.add_argument("--mode", choices=MODES, default="lockstep")
    s.add_argument("--domain-id", type=domain_id_type, help="ROS_DOMAIN_ID 0..101 (default: ROS_DOMAIN_ID from the "
                   "environment, else one drawn at random)")
    s.add_argument("--discovery-server", type=host_port_type, metavar="HOST:PORT",
                   help="discover through this Fast DDS discovery server instead of multicast")
    s.add_argument("--interface", action="append", default=[], metavar="NAME",
                   help="a network interface the nodes may use (repeatable; default: every one)")
    s.add_argument("--open-control", action="store_true", help=OPEN_CONTROL_HELP)
    s.set_defaults(func=cmd_run_file)


def _add_run(sub) -> None:
    s = sub.add_parser("run", help="run a scenario as a distributed ROS 2 system")
    s.add_argument("scenario", nargs="?")
    s.add_argument("--run-file", metavar="FILE", help="start this machine's nodes (--nodes) of the run the run "
                   "file describes (scripts/el run-file)")
    s.add_argument("--interface", action="append", default=[], metavar="NAME",
                   help="with --run-file: a network interface the nodes may use (repeatable; default: the run "
                   "file's, else every one)")
    s.add_argument("--out", help="run directory (default runs/<scenario>-<mode>-<date>-<time>, new for every run)")
    s.add_argument("--open-control", action="store_true", help=OPEN_CONTROL_HELP)
    s.add_argument("--ssh-config", metavar="FILE", help="with --deploy of machines reached over ssh: the ssh "
                   "client configuration to use (ssh -F FILE)")
    s.add_argument("--mode", choices=MODES, default=None, dest="mode_given",
                   help="lockstep (default) or realtime")
    s.add_argument("--duration", type=duration_type, help="cut the scenario to S seconds")
    s.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", help=SET_HELP)
    s.add_argument("--domain-id", type=domain_id_type,
                   help="ROS_DOMAIN_ID 0..101 (default: ROS_DOMAIN_ID from the environment, else a free one)")
    s.add_argument("--nodes", help="comma-separated node names to start here (default: all)")
    s.add_argument("--network", action="store_true", help="let DDS discover beyond localhost")
    s.add_argument("--no-record", action="store_true", help="do not start the recorder")
    s.add_argument("--stall-timeout", type=float, default=60.0, help="fail if no progress for this long [s]")
    s.add_argument("--deploy", metavar="FILE", help="place the nodes on hosts (network namespaces) as the deployment "
                   "file says (a path, or a name from deployments/)")
    s.add_argument("--hosts", type=host_count_type, metavar="N", help="the agents spread over N hosts, the other nodes "
                   "on one more (network namespaces, no impairment)")
    s.add_argument("--respawn", nargs="?", const="all", metavar="NODES",
                   help="start a node that dies again (at most 3 times, with a back-off); it resumes where it was. "
                   "Alone: every node; or a comma-separated list")
    s.add_argument("--fault-storm", type=float, metavar="SECONDS", help="a fault storm: SIGKILL a node drawn at "
                   "random every SECONDS of simulated time and start it again (implies --respawn); "
                   "--fault-seed draws another sequence")
    s.add_argument("--fault-seed", type=int, default=0, metavar="N", help="seed of --fault-storm's draws (default 0)")
    s.add_argument("--fault-group", type=int, metavar="N", help="with --fault-storm: kill N distinct nodes drawn "
                   "together at each time, at once (default 1)")
    s.add_argument("--exec-nodes", action="store_true", help="start each node with its own Python interpreter "
                   "instead of forking it from the fork server (slower start-up; what a launch file does)")
    s.add_argument("--replay-requests", metavar="RUN_DIR", help="the operator's topology requests of an earlier "
                   "run, at the steps they took effect there (a lockstep run then repeats it exactly)")
    s.add_argument("--foxglove", nargs="?", type=port_type, const=BridgeConfig.port, metavar="PORT",
                   help=f"serve the run live to Foxglove on ws://127.0.0.1:PORT (default {BridgeConfig.port}); "
                   "its layout is DIR/foxglove-layout.json")
    s.add_argument("--max-bag-size", type=bag_mib_type, default=0.0, metavar="MIB", help="split the bag into files of "
                   "about MIB MiB, as rosbag2's --max-bag-size does (default 0: one file)")
    s.set_defaults(func=cmd_run)


def _add_soak(sub) -> None:
    s = sub.add_parser("soak", help="run the network for a long wall time, sampling every node's memory, CPU, "
                       "lateness and the bag; check that it stays flat (DIR/soak.json, DIR/soak.png)")
    s.add_argument("scenario", nargs="?", default="paper")
    s.add_argument("--minutes", type=minutes_type, default=30.0, help="wall time to run [min] (default 30)")
    s.add_argument("--mode", choices=MODES, default="lockstep")
    s.add_argument("--interval", type=interval_type, default=15.0,
                   help="wall time between two samples of the nodes [s] (default 15)")
    s.add_argument("--settle", type=settle_type, default=60.0,
                   help="wall time after which memory must stay flat [s] (default 60)")
    s.add_argument("--max-bag-size", type=bag_mib_type, default=50.0, metavar="MIB",
                   help="split the bag into files of about MIB MiB (default 50; 0: one file)")
    s.add_argument("--domain-id", type=domain_id_type, help="ROS_DOMAIN_ID 0..101 (default: a free one)")
    s.add_argument("--out", help="run directory (default runs/<scenario>-soak-<mode>-<date>-<time>)")
    s.add_argument("--fault-storm", type=float, metavar="SECONDS", help="a fault storm through the soak: kill and "
                   "start again nodes drawn at random every SECONDS of simulated time (as run --fault-storm)")
    s.add_argument("--fault-group", type=int, metavar="N", help="with --fault-storm: N nodes at once (default 1)")
    s.add_argument("--fault-seed", type=int, default=0, metavar="N", help="seed of --fault-storm's draws (default 0)")
    s.set_defaults(func=cmd_soak)


def add_commands(sub) -> None:
    """This family's commands, on the command line's subparsers."""
    _add_run_file(sub)
    _add_run(sub)
    _add_soak(sub)
