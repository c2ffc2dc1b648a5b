"""The first phase of a run, before any node starts: check the run directory and the bag, choose
the nodes, their Fast DDS profile and the domain (a lease no other run on this machine can
take), make the run's key and the nodes' environment. What it decides is one :class:`Prepared`,
which the :class:`~el_bringup.supervision.supervisor.Supervisor` is built from."""
from __future__ import annotations

import os
import shutil
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from el_bag.bag import BAG_METADATA
from el_bringup.deployment.hosts import HostsUnavailable, unavailable_reason
from el_bringup.nodes import LEADER, NodeSpec, bridge_spec, node_specs, watch_spec
from el_bringup.project import locate
from el_bringup.supervision.options import RunOptions
from el_bringup.supervision.processes import (
    DomainLease,
    LaunchError,
    NodeProcesses,
    interface_address,
    lease_of,
    profile_on_interfaces,
    profile_without_shared_memory,
    remove_stale_shared_memory,
    ros_env,
)
from el_bringup.supervision.run_start import Start, ask_leader, choose_start
from el_bringup.supervision.timeline import Timeline
from el_core.models.urdf import UrdfModel
from el_core.scene import World
from el_experiment.run_dir import RunDir
from el_experiment.runfile import new_run_file, write_run_file
from el_experiment.scenario import Scenario, scenario_text, team_reach
from el_msgs_shim.conventions import STATUS_DIR_ENV, STATUS_PERIOD_ENV
from el_msgs_shim.operator import OPEN_CONTROL_ENV
from el_msgs_shim.starts import START_ENV, new_start_id

MIN_FREE_BAG_BYTES = 50 * 1024 * 1024

# Above this many nodes on one host the nodes talk over UDP loopback only. Measured: 50-agent
# runs (53 nodes) over shared memory stalled twice when an agent subscribed to a new neighbour
# at a switch (the writer matched, no sample ever came, through any number of new subscriptions)
# and with larger segments and port queues never finished discovery; over UDP loopback the same
# 10 s run completes. 23 nodes (20 agents) run over shared memory, 15 % faster than over UDP.
SHARED_MEMORY_MAX_NODES = 32

Say = Callable[..., None]


@dataclass
class Prepared:
    """What the first phase decided: the nodes and everything they are started with."""

    specs: list[NodeSpec]          # the nodes this launcher starts
    split: bool                    # other machines run the rest of the run's nodes
    lease: DomainLease             # the run's ROS_DOMAIN_ID, held until the run is over
    participant_lease_s: float     # the Fast DDS profile's participant lease [s]
    env: dict[str, str]            # every node's environment
    start_of_run: Start            # which start of the run the nodes join
    procs: NodeProcesses           # the node processes (none started yet)
    t0: float                      # monotonic time of the run's start [s]
    timeline: Timeline             # DIR/timeline.json
    info: dict[str, Any]           # DIR/run.json: what `scripts/el ctl DIR` needs to reach the nodes


def check_writable(bag_dir: Path) -> None:
    """Refuse to start a recorded run whose bag cannot be written (before any node starts)."""
    try:
        if (bag_dir / BAG_METADATA).exists():
            raise LaunchError(f"{bag_dir} already holds a bag; choose another --out or remove it")
        bag_dir.mkdir(parents=True, exist_ok=True)
        probe = bag_dir / ".write-test"
        probe.write_bytes(b"x")
        probe.unlink()
    except OSError as exc:
        raise LaunchError(f"cannot write the bag to {bag_dir}: {exc}") from exc
    free = shutil.disk_usage(bag_dir).free
    if free < MIN_FREE_BAG_BYTES:
        raise LaunchError(f"only {free // 1024} KiB free for the bag in {bag_dir}")


def fastdds_profile_for(options: RunOptions, n_nodes: int, params_dir: Path) -> tuple[Path, bool]:
    """The Fast DDS profile of a run's nodes, and whether it is the project's own made UDP-only
    because the run has more than SHARED_MEMORY_MAX_NODES nodes on this host."""
    dep = options.deployment
    profile = options.fastdds_profile or locate().fastdds_profile(options.network, hosts=dep is not None)
    if options.fastdds_profile is None and dep is None and n_nodes > SHARED_MEMORY_MAX_NODES:
        return profile_without_shared_memory(profile, params_dir / "fastdds_udp.xml"), True
    return profile, False


def _check_run(sc: Scenario, out: Path, options: RunOptions) -> None:
    if sc.loss.percent > 0:
        raise LaunchError(f"{sc.name}: loss.percent = {sc.loss.percent:g} is emulated in the reference run; a "
                          "distributed run's loss is its links' (a deployment's loss_percent, link.loss_percent of a "
                          "sweep, netsweep --loss)")
    if sc.observer_bypass:
        raise LaunchError(f"{sc.name}: observer.bypass hands every agent the leader's exact state, which no "
                          "distributed agent has: a diagnostic of reference runs (scripts/el reference)")
    if options.mode == "realtime" and sc.delay.steps:
        raise LaunchError(f"{sc.name}: delay.steps = {sc.delay.steps} is emulated in lockstep and the reference "
                          "run; a realtime run's delay is its links' (a deployment's delay_ms, or scripts/el "
                          "netsweep --delay-ms)")
    if options.deployment is not None:
        why = unavailable_reason()
        if why:
            raise HostsUnavailable(why)
    RunDir(out).make()
    if sc.overrides:   # what the recorder puts in the bag, and a rerun reads
        RunDir(out).scenario_copy.write_text(scenario_text(sc))
    if options.record:
        check_writable(RunDir(out).bag)


def _chosen_specs(sc: Scenario, out: Path, options: RunOptions) -> tuple[list[NodeSpec], bool]:
    """The nodes this launcher starts, and whether the run is split: all nodes, or those of
    ``--nodes`` (and then its watch of the rest, el_recorder.watch_node, when other machines run
    the rest)."""
    specs = node_specs(sc, options.mode, out, options.record, options.arm_markers_per_s, options.skeleton,
                       options.topology_requests, options.max_bagfile_size)
    if not options.nodes:
        return specs, False
    if options.deployment is not None:
        raise LaunchError("--nodes cannot go with a deployment: the deployment places every node")
    unknown = set(options.nodes) - {s.name for s in specs}
    if unknown:
        raise LaunchError(f"--nodes: unknown node(s) {sorted(unknown)}; this run has {[s.name for s in specs]}")
    chosen = [s for s in specs if s.name in options.nodes]
    if len(chosen) == len(specs):
        return chosen, False
    return [*chosen, watch_spec(sc, options.mode, out, options.record, [s.name for s in chosen])], True


def _bridge(sc: Scenario, out: Path, options: RunOptions) -> NodeSpec:
    """The Foxglove bridge on this machine, its port checked free before any node starts."""
    port = int(options.foxglove_port or 0)
    if options.deployment is not None:
        raise LaunchError("--foxglove cannot go with a deployment: its hosts' loopback is not this machine's")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(("127.0.0.1", port))
        except OSError as exc:
            raise LaunchError(f"--foxglove: port {port} on 127.0.0.1 cannot be served: "
                              f"{exc.strerror or exc}") from None
    return bridge_spec(sc, options.mode, out, port)


def _node_env(options: RunOptions, lease: DomainLease, profile: Path, out: Path) -> dict[str, str]:
    env = ros_env(lease.domain_id, profile)
    if options.discovery_server:
        env["ROS_DISCOVERY_SERVER"] = options.discovery_server
    env.pop(OPEN_CONTROL_ENV, None)
    if options.open_control:
        env[OPEN_CONTROL_ENV] = "1"
    env.pop(START_ENV, None)
    if options.status_period_s:
        status = RunDir(out).status
        status.mkdir(exist_ok=True)
        env.update({STATUS_DIR_ENV: str(status), STATUS_PERIOD_ENV: f"{options.status_period_s:g}"})
    return env


def _key_the_run(sc: Scenario, out: Path, options: RunOptions, domain_id: int, leads: bool, env: dict[str, str],
                 say: Say) -> tuple[Start, Path]:
    """Give the nodes the key of this start of the run (el_bringup.supervision.run_start): each
    tags what it publishes with it, refuses what it did not tag, and takes only operator changes
    sealed with it. Returns the start and the run file that holds the run's key, readable by its
    owner only (``scripts/el ctl`` seals with it): the one given, or DIR/params/run-file.json for
    this launcher's own run. ``env`` gets the start's variables."""
    if options.run_file is not None:
        run_key, path = str(options.run_key), Path(options.run_file).resolve()
    else:
        rf = new_run_file(sc, domain_id, options.mode, sc.duration_s, options.discovery_server,
                          options.interfaces, options.open_control, key=options.run_key, run_id=options.run_id)
        path = RunDir(out).run_file
        write_run_file(rf, path)
        run_key = rf.key
    if not leads:
        say(f"  asking the run's leader which start it is in (at most {options.stall_timeout_s:g} s)")
    start = choose_start(out, options.run_id, leads, lambda: ask_leader(env, run_key, options.stall_timeout_s))
    env.update(start.node_env(run_key))
    if start.rejoined:
        say(f"  rejoining start {start.start_id[:8]} of the run: its nodes resume from {RunDir(out).samples}")
    return start, path


def prepare(sc: Scenario, out: Path, options: RunOptions, say: Say) -> Prepared:
    """Checks, the nodes to start, their profile, the domain lease and the environment; raises
    :class:`LaunchError` (or HostsUnavailable) when the run cannot start."""
    _check_run(sc, out, options)
    specs, split = _chosen_specs(sc, out, options)
    if options.foxglove_port is not None:
        specs.append(_bridge(sc, out, options))
    profile, over_udp = fastdds_profile_for(options, len(specs), RunDir(out).params)
    if options.interfaces:
        profile = profile_on_interfaces(profile, [interface_address(n) for n in options.interfaces],
                                        RunDir(out).profile("fastdds_interfaces"))
    lease = DomainLease(options.domain_id)
    env = _node_env(options, lease, profile, out)
    start, run_file = Start(new_start_id(), False), None
    if options.authenticate:
        start, run_file = _key_the_run(sc, out, options, lease.domain_id, LEADER in {s.name for s in specs}, env, say)
    # A team of URDF models imports pinocchio in the fork server too: once, not once per agent.
    preload = {"pinocchio"} if any(isinstance(a.model, UrdfModel) for a in sc.agents) else set()
    dep = options.deployment
    procs = NodeProcesses(out, env, forkserver=options.forkserver and dep is None,
                          modules=sorted({s.module for s in specs} | preload))
    where = f" on {len(dep.hosts)} hosts ({dep.name})" if dep else ""
    say(f"{sc.name}: {options.mode} run of {sc.duration_s:g} s on ROS_DOMAIN_ID={lease.domain_id} "
        f"({len(specs)} nodes{where}) -> {out}")
    if over_udp and env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(profile):
        say(f"  {len(specs)} nodes: UDP loopback only, no shared memory (more than "
            f"{SHARED_MEMORY_MAX_NODES} nodes lose samples over it on this machine; docs/benchmarks.md)")
    dead, freed = remove_stale_shared_memory(lease.domain_id)
    if dead:
        say(f"  removed {dead} shared-memory files of Fast DDS processes that are gone ({freed / 2 ** 20:.0f} MiB)")
    t0 = time.monotonic()
    info = {"domain_id": lease.domain_id, "fastdds_profile": env["FASTRTPS_DEFAULT_PROFILES_FILE"],
            "namespace": None, "discovery_server": options.discovery_server, "mode": options.mode,
            "scenario": sc.name, "launcher_pid": os.getpid(), "run_id": options.run_id,
            "start_id": start.start_id, "rejoined": start.rejoined,
            "run_file": str(run_file) if run_file else None, "open_control": options.open_control,
            "world_cell": World.for_reach(team_reach(sc)).cell, "joints": sc.agents[0].model.dof}
    return Prepared(specs, split, lease, lease_of(profile), env, start, procs, t0, Timeline(out, t0), info)
