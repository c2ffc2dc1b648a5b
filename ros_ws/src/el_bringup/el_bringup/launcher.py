"""The launcher as a library: one OS process per node, a private ROS domain, logs, a clean stop,
and the run's metrics.

``run(scenario, out, RunOptions(...))`` is what ``scripts/el run``, the demo and the benchmarks
call. Parameters of every node are written to DIR/params/<node>.yaml (the ROS 2 params-file
format) and handed over with ``--ros-args --params-file``, so a run can be repeated node by node
by hand.
"""
from __future__ import annotations

import json
import math
import os
import secrets
import shutil
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Optional

import numpy as np

from el_analysis.report import published_by_nodes
from el_bringup.hosts import HostNetwork, HostsUnavailable, remove_leftovers, unavailable_reason
from el_bringup.nodes import EVENTS, RECORDER, NodeSpec, events_spec, node_specs
from el_bringup.processes import (DomainLease, LaunchError, NodeProcesses, profile_without_shared_memory,
                                  remove_stale_shared_memory, ros_env)
from el_bringup.project import locate
from el_experiment.deployment import Deployment, Event
from el_experiment.metrics import metrics, write_metrics
from el_experiment.reference import baseline_summary
from el_experiment.samples import Trajectories
from el_experiment.scenario import Scenario
from el_msgs_shim.conventions import ARM_MARKERS_PER_S, RUN_KEY_ENV

MODES = ("lockstep", "realtime")
COMPLETE_EXIT_GRACE_S = 15.0  # a node still running this long after the last step is stopped, and named
MIN_FREE_BAG_BYTES = 50 * 1024 * 1024

__all__ = ["HostsUnavailable", "LaunchError", "MODES", "RunOptions", "RunResult", "launch", "run", "default_run_dir"]


@dataclass(frozen=True)
class RunOptions:
    """How to run a scenario as a distributed system.

    Parameters
    ----------
    mode
        ``lockstep`` (deterministic, paced by the leader) or ``realtime`` (wall clock).
    domain_id
        ROS_DOMAIN_ID; None picks a free one.
    nodes
        Names of the nodes to start here (the others run elsewhere); None starts all.
    network
        Let DDS reach beyond this host (config/fastdds_network.xml); by default every socket
        of every node is bound to loopback (config/fastdds.xml).
    record
        Start the recorder (the bag in DIR/bag).
    stall_timeout_s
        Fail when simulated time has not moved for this long [s].
    quiet
        Print nothing while running.
    fastdds_profile
        Fast DDS XML profile of the nodes; None: the project's ``config/fastdds.xml``.
    arm_markers_per_s
        MarkerArrays of each arm per simulated second (0: none).
    deployment
        Hosts (network namespaces), links, discovery and events (:mod:`el_experiment.deployment`);
        None: every node on this host, talking over loopback and shared memory.
    skeleton
        Benchmark only: the agents compute nothing (el_core.follower.SkeletonCore); every
        message, topic, QoS and the pacing stay the project's.
    respawn
        Nodes to start again when they die (``("all",)`` for every node), up to
        RESPAWN_TRIES times each with a doubling back-off; a restarted node resumes where it was
        (its journal in DIR/samples, its neighbours' histories). A deployment's own ``respawn``
        is added to these.
    forkserver
        Fork the nodes on this host from one process that imported their modules once
        (:mod:`el_bringup.forkserver`); False starts each with its own interpreter, as a node
        on a deployment's host and a restarted node always are.
    topology_requests
        Operator requests for the topology manager to replay, as an earlier run recorded them
        (``requests`` in its DIR/reports/topology_manager.json, :func:`recorded_requests`).
    """

    mode: str = "lockstep"
    domain_id: Optional[int] = None
    nodes: Optional[tuple[str, ...]] = None
    network: bool = False
    record: bool = True
    stall_timeout_s: float = 60.0
    quiet: bool = False
    fastdds_profile: Optional[Path] = None
    arm_markers_per_s: float = ARM_MARKERS_PER_S
    deployment: Optional[Deployment] = None
    skeleton: bool = False
    respawn: tuple[str, ...] = ()
    topology_requests: tuple[str, ...] = ()
    forkserver: bool = True

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")


@dataclass
class LaunchSummary:
    """What the process side of a run measured."""

    interrupted: bool
    domain_id: int
    wall_s: float = float("nan")
    startup_s: Optional[float] = None
    steady_real_time_factor: Optional[float] = None
    killed: dict = field(default_factory=dict)
    network: Optional[dict] = None
    restarts: dict = field(default_factory=dict)   # node -> how often it was started again
    died: dict = field(default_factory=dict)       # node -> simulated time it died for good (realtime)


@dataclass
class RunResult:
    """A finished run: where it is, how it went, and its metrics document (None if not computed)."""

    out: Path
    launch: LaunchSummary
    metrics: Optional[dict] = None
    lost: dict = field(default_factory=dict)
    rate_problems: list = field(default_factory=list)
    conflicts: list = field(default_factory=list)
    refused: list = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        """0 done, 1 messages lost, 3 a node was killed (by the deployment, or died in a realtime
        run that went on without it) and not started again, 130 interrupted (as a shell reports
        SIGINT)."""
        if self.launch.interrupted:
            return 130
        if self.lost or self.conflicts:
            return 1
        return 3 if self.launch.killed or self.launch.died else 0


def default_run_dir(sc: Scenario, mode: str) -> Path:
    """runs/<scenario>-<mode>-<date>-<time>: new for every run, so no recording is overwritten."""
    return locate().runs / f"{sc.name}-{mode}-{time.strftime('%Y%m%d-%H%M%S')}"


def _check_writable(bag_dir: Path) -> None:
    """Refuse to start a recorded run whose bag cannot be written (before any node starts)."""
    try:
        if (bag_dir / "metadata.yaml").exists():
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


def _agent_times(out: Path, sc: Scenario) -> dict[str, Optional[float]]:
    """Simulated time each agent has reached, from its progress file (written whole and renamed
    by the agent); None for an agent that has written none (yet)."""
    times = {}
    for a in sc.agents:
        name = f"agent_{a.agent_id}"
        try:
            t = float((out / "samples" / f"{name}.progress").read_text())
        except (OSError, ValueError):
            t = None
        times[name] = t if t is not None and math.isfinite(t) else None
    return times


def _progress(out: Path, sc: Scenario, but: Iterable[str] = ()) -> Optional[float]:
    """Simulated time reached by the slowest agent (not counting ``but``); None while one of them
    has no progress file."""
    ts = [t for name, t in _agent_times(out, sc).items() if name not in but]
    return None if None in ts or not ts else min(ts)


FULL_DISK_BYTES = 1024 * 1024


def _full_disk(out: Path) -> Optional[str]:
    """"error: ..." naming a full disk under the run directory (the node's own log, on that disk,
    may not have room for its last words), or None."""
    try:
        free = shutil.disk_usage(out).free
    except OSError:
        return None
    if free >= FULL_DISK_BYTES:
        return None
    return (f"error: the disk of {out} is full ({free // 1024} KiB free): the bag keeps what was written up to its "
            f"last complete chunk; 'scripts/el recover {out}' rebuilds a bag of it once there is room")


class _Timeline:
    """What happened when: simulated time against wall time, and every event of the run, kept in
    DIR/timeline.json and, one line per event as it happens, DIR/events.jsonl."""

    def __init__(self, out: Path, t0: float) -> None:
        self.out, self.t0 = out, t0
        self.progress: list[tuple[float, float]] = []
        self.events: list[dict] = []
        self._append("")

    def moved(self, sim_s: float) -> None:
        self.progress.append((round(time.monotonic() - self.t0, 3), sim_s))

    def event(self, kind: str, target: str, sim_s: Optional[float], **extra) -> dict:
        e = {"wall_s": round(time.monotonic() - self.t0, 3), "t_s": sim_s, "kind": kind, "target": target, **extra}
        self.events.append(e)
        self._append(json.dumps(e) + "\n")
        return e

    def _append(self, text: str) -> None:
        # On a full disk the run's own error says so; the timeline must not hide it behind another.
        try:
            with open(self.out / "events.jsonl", "a") as fh:
                fh.write(text)
        except OSError:
            pass

    def write(self) -> None:
        try:
            (self.out / "timeline.json").write_text(json.dumps(
                {"progress": self.progress, "events": self.events,
                 "wall_per_simulated_s": wall_per_simulated_second(self.progress)}))
        except OSError:
            pass


def wall_per_simulated_second(progress: list[tuple[float, float]], bin_s: float = 0.25) -> list[list[float]]:
    """[[t_s, wall seconds per simulated second], ...] over whole bins of ``bin_s`` simulated
    seconds (t_s the bin's middle), from the launcher's (wall, simulated) trace, the wall time at
    each bin edge interpolated between the trace's points; a pause (a partition in lockstep) is a
    peak."""
    rows: list[list[float]] = []
    if len(progress) < 2:
        return rows
    w_prev, t_prev = progress[0]
    edge = (math.floor(t_prev / bin_s + 1e-9) + 1) * bin_s   # the first edge after the trace starts
    w_edge_prev = None
    for w, t in progress[1:]:
        while t_prev < edge <= t + 1e-12:
            w_edge = w_prev + (w - w_prev) * (edge - t_prev) / (t - t_prev)
            if w_edge_prev is not None:
                rows.append([round(edge - bin_s / 2, 6), round((w_edge - w_edge_prev) / bin_s, 4)])
            w_edge_prev, edge = w_edge, edge + bin_s
        w_prev, t_prev = w, t
    return rows


class _Events:
    """The deployment's timed events, fired by the launcher as simulated time reaches them."""

    def __init__(self, events: tuple[Event, ...], net: HostNetwork, procs: NodeProcesses, timeline: _Timeline,
                 say: Callable[..., None]) -> None:
        self.pending = list(events)
        self.net, self.procs, self.timeline, self.say = net, procs, timeline, say
        self.partitions: dict[str, float] = {}   # host -> wall time (monotonic) the partition ends
        self.killed: dict[str, float] = {}

    def poll(self, sim_s: Optional[float]) -> bool:
        """Fire what is due; True when something ended (the stall watchdog then starts afresh)."""
        changed = False
        while self.pending and sim_s is not None and sim_s >= self.pending[0].at_s - 1e-9:
            ev = self.pending.pop(0)
            if ev.kind == "partition":
                self.net.partition(ev.target, True)
                self.partitions[ev.target] = time.monotonic() + ev.for_s
                self.timeline.event("partition", ev.target, sim_s, for_s=ev.for_s, at_s=ev.at_s)
                self.say(f"  event: host {ev.target} cut off for {ev.for_s:g} s (wall) at t = {sim_s:.3f} s")
            elif ev.kind == "kill":
                self.procs.kill(ev.target)
                self.killed[ev.target] = sim_s
                self.timeline.event("kill", ev.target, sim_s, at_s=ev.at_s)
                self.say(f"  event: {ev.target} killed (SIGKILL) at t = {sim_s:.3f} s")
        for host, end in list(self.partitions.items()):
            if time.monotonic() >= end:
                self.net.partition(host, False)
                del self.partitions[host]
                self.timeline.event("reconnect", host, sim_s)
                self.say(f"  event: host {host} reconnected at t = {sim_s:.3f} s")
                changed = True
        return changed

    @property
    def partitioned(self) -> bool:
        return bool(self.partitions)


RESPAWN_TRIES = 3        # restarts per node, at most
RESPAWN_BACKOFF_S = 0.5  # before the first restart; doubled before each next one


def _note_torn_down(names: set[str]) -> set[str]:
    """Say once of each node that it left by its teardown alarm (it had written everything)."""
    for name in sorted(names):
        print(f"warning: {name} hung in its DDS teardown after writing its report; it left by its "
              f"teardown alarm (nothing is lost)", file=sys.stderr, flush=True)
    return names


def _death(rc: Optional[int]) -> str:
    if rc is not None and rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit code {rc}"


class _Respawner:
    """Starts the nodes that may be restarted again when they die, with a back-off."""

    def __init__(self, names: set[str], specs: dict[str, NodeSpec], procs: NodeProcesses,
                 net: Optional[HostNetwork], timeline: _Timeline, say: Callable[..., None], info: dict,
                 out: Path) -> None:
        self.names, self.specs, self.procs, self.net = names, specs, procs, net
        self.timeline, self.say, self.info, self.out = timeline, say, info, out
        self.restarts: dict[str, int] = {}
        self.due: dict[str, float] = {}   # node -> monotonic time of its restart

    def handles(self, name: str) -> bool:
        return name in self.names and self.restarts.get(name, 0) < RESPAWN_TRIES

    def died(self, name: str, sim_s: Optional[float]) -> None:
        n = self.restarts.get(name, 0) + 1
        self.restarts[name] = n
        delay = RESPAWN_BACKOFF_S * 2 ** (n - 1)
        self.due[name] = time.monotonic() + delay
        rc = self.procs.children[name].returncode
        at = f" at t = {sim_s:.3f} s" if sim_s is not None else ""
        self.say(f"  restart: {name} died ({_death(rc)}){at}; starting it again in {delay:g} s "
                 f"(restart {n} of at most {RESPAWN_TRIES})")
        self.timeline.event("died", name, sim_s, exit_code=rc)

    def poll(self, sim_s: Optional[float]) -> None:
        for name, when in list(self.due.items()):
            if time.monotonic() >= when:
                del self.due[name]
                _start_nodes(self.procs, [self.specs[name]], self.net, restart=True)
                self.timeline.event("restart", name, sim_s, restart=self.restarts[name])
                self.say(f"  restart: {name} started again (pid {self.procs.children[name].pid})")
                _write_run_info(self.out, self.info, self.procs)

    @property
    def pending(self) -> set[str]:
        return set(self.due)


def _write_run_info(out: Path, info: dict, procs: NodeProcesses) -> None:
    info["pids"] = {n: p.pid for n, p in procs.children.items()}
    tmp = out / "run.json.tmp"
    tmp.write_text(json.dumps(info, indent=1) + "\n")
    tmp.replace(out / "run.json")


# Above this many nodes on one host the nodes talk over UDP loopback only. Measured: 50-agent
# runs (53 nodes) over shared memory stalled twice when an agent subscribed to a new neighbour
# at a switch (the writer matched, no sample ever came, through any number of new subscriptions)
# and with larger segments and port queues never finished discovery; over UDP loopback the same
# 10 s run completes. 23 nodes (20 agents) run over shared memory, 15 % faster than over UDP.
SHARED_MEMORY_MAX_NODES = 32

WAIT_REPORT_S = 5.0  # simulated time standing still this long: say what the run waits for


def _waiting_for(out: Path, sc: Scenario, procs: NodeProcesses, killed) -> str:
    """What a run whose simulated time stands still waits for: the nodes that are gone, and the
    agents that are furthest behind (the others wait for their samples)."""
    gone = [n for n in procs.children if procs.children[n].poll() is not None]
    times = _agent_times(out, sc)
    known = [t for n, t in times.items() if t is not None and n not in gone]
    slowest = [n for n, t in times.items() if n not in gone and (t is None or (known and t <= min(known) + 1e-12))]
    parts = []
    if gone:
        parts.append("gone: " + ", ".join(n + (" (killed by the deployment)" if n in killed else "") for n in gone))
    if slowest and known:
        parts.append(f"furthest behind at t = {min(known):.3f} s: {', '.join(slowest)}")
    elif not known:
        parts.append("no agent has started yet (discovery or the start barrier)")
    return "; ".join(parts) or "every node is alive and level"


def fastdds_profile_for(options: RunOptions, n_nodes: int, params_dir: Path) -> tuple[Path, bool]:
    """The Fast DDS profile of a run's nodes, and whether it is the project's own made UDP-only
    because the run has more than SHARED_MEMORY_MAX_NODES nodes on this host."""
    dep = options.deployment
    profile = options.fastdds_profile or locate().fastdds_profile(options.network, hosts=dep is not None)
    if options.fastdds_profile is None and dep is None and n_nodes > SHARED_MEMORY_MAX_NODES:
        return profile_without_shared_memory(profile, params_dir / "fastdds_udp.xml"), True
    return profile, False


def _start_nodes(procs: NodeProcesses, specs: list[NodeSpec], net: Optional[HostNetwork],
                 restart: bool = False) -> None:
    for spec in specs:
        env = dict(procs.env)
        if spec.name == RECORDER and "ROS_DISCOVERY_SERVER" in procs.env:
            # A discovery server tells a client only of the topics it uses itself; the recorder
            # finds its topics by scanning the graph, so it must see all of it, as a super client
            # (what ros2cli and rosbag2 need with a discovery server too).
            env["ROS_SUPER_CLIENT"] = "TRUE"
        if restart:
            env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile_without_shared_memory(
                Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]), procs.out / "params" / "fastdds_restarted.xml"))
        procs.start(spec, prefix=net.command_prefix(spec.name) if net else (), env=env, append_log=restart)


def launch(sc: Scenario, out: Path, options: RunOptions = RunOptions()) -> LaunchSummary:
    """Start the scenario's nodes as separate processes and wait until they finish.

    With a deployment, first makes its hosts (:class:`el_bringup.hosts.HostNetwork`), starts each
    node on its host, fires its events, writes DIR/network.json (per-link counters) and removes
    every namespace at the end, whatever happened. Raises :class:`LaunchError` when the run cannot
    start, a node dies (other than by an event), or simulated time stalls; SIGINT and SIGTERM of
    this process stop every node and return with ``interrupted``.
    """
    out = Path(out)
    dep = options.deployment
    if dep is not None:
        why = unavailable_reason()
        if why:
            raise HostsUnavailable(why)
    for sub in ("logs", "params", "reports", "samples"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    if options.record:
        _check_writable(out / "bag")
    specs = node_specs(sc, options.mode, out, options.record, options.arm_markers_per_s, options.skeleton,
                       options.topology_requests)
    if options.nodes:
        if dep is not None:
            raise LaunchError("--nodes cannot go with a deployment: the deployment places every node")
        unknown = set(options.nodes) - {s.name for s in specs}
        if unknown:
            raise LaunchError(f"--nodes: unknown node(s) {sorted(unknown)}; this run has "
                              f"{[s.name for s in specs]}")
        specs = [s for s in specs if s.name in options.nodes]
    profile, over_udp = fastdds_profile_for(options, len(specs), out / "params")
    lease = DomainLease(options.domain_id)
    say: Callable[..., None] = (lambda *a: None) if options.quiet else (lambda *a: print(*a, flush=True))
    env = ros_env(lease.domain_id, profile)
    # Authenticates the topology manager's updates to the agents (never written to disk: a
    # stranger on the domain cannot learn it).
    env[RUN_KEY_ENV] = secrets.token_hex(16)
    procs = NodeProcesses(out, env, forkserver=options.forkserver and dep is None,
                          modules=sorted({s.module for s in specs}))
    where = f" on {len(dep.hosts)} hosts ({dep.name})" if dep else ""
    say(f"{sc.name}: {options.mode} run of {sc.duration_s:g} s on ROS_DOMAIN_ID={lease.domain_id} "
        f"({len(specs)} nodes{where}) -> {out}")
    if over_udp and env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(profile):
        say(f"  {len(specs)} nodes: UDP loopback only, no shared memory (more than {SHARED_MEMORY_MAX_NODES} nodes "
            f"lose samples over it on this machine; README 'Speed')")
    dead, freed = remove_stale_shared_memory(lease.domain_id)
    if dead:
        say(f"  removed {dead} shared-memory files of Fast DDS processes that are gone ({freed / 2 ** 20:.0f} MiB)")
    interrupted = False

    def on_signal(signum, frame):
        nonlocal interrupted
        interrupted = True

    old_int = signal.signal(signal.SIGINT, on_signal)
    old_term = signal.signal(signal.SIGTERM, on_signal)
    t0 = time.monotonic()
    timeline = _Timeline(out, t0)
    # What `scripts/el ctl DIR ...` needs to reach the run's nodes.
    info = {"domain_id": lease.domain_id, "fastdds_profile": env["FASTRTPS_DEFAULT_PROFILES_FILE"], "namespace": None,
            "discovery_server": None, "mode": options.mode, "scenario": sc.name, "launcher_pid": os.getpid()}
    net: Optional[HostNetwork] = None
    events: Optional[_Events] = None
    try:
        if dep is not None:
            gone = remove_leftovers(lease.domain_id)
            if gone:
                say(f"  removed {len(gone)} network namespaces of runs that are gone: {', '.join(gone)}")
            net = HostNetwork(dep, lease.domain_id, out / "logs")
            net.create()
            server = net.discovery_server()
            if server:
                env["ROS_DISCOVERY_SERVER"] = server
                net.start_discovery_server()
            say(f"  hosts on {net.subnet}: " + "; ".join(
                f"{h.name} {net.address(h.name)} ({', '.join(h.nodes)})" for h in dep.hosts)
                + (f"; discovery server {server}" if server else "; multicast discovery"))
            events = _Events(dep.events, net, procs, timeline, say)
            info["namespace"] = net.command_prefix(EVENTS)[-1]
            info["discovery_server"] = server
            # On the recorder's host (the first when there is none), beside the launcher's log.
            specs = specs + [events_spec(out)]
        for journal in (out / "samples").glob("*.journal"):
            journal.unlink()   # of an earlier run into this directory: nothing to resume from
        _start_nodes(procs, specs, net)
        _write_run_info(out, info, procs)
        killed = events.killed if events else {}
        torn_down: set[str] = set()   # hung in its DDS teardown after its report: stopped, or left by its alarm
        respawn = set(options.respawn) | set(dep.respawn if dep is not None else ())
        if "all" in respawn:
            respawn = {s.name for s in specs} - {EVENTS}
        respawner = _Respawner(respawn, {s.name: s for s in specs}, procs, net, timeline, say, info, out)
        died: dict[str, Optional[float]] = {}
        last_progress, last_change, last_print, said_waiting = None, time.monotonic(), 0.0, False
        first_moving = None  # (wall, simulated) when simulated time first moved: start-up is over
        tty = sys.stdout.isatty() and not options.quiet
        while not procs.all_done(but=(RECORDER, EVENTS)) or respawner.pending - {RECORDER}:
            if interrupted:
                say("interrupted: stopping every node (each sends its last samples first)")
                # The recorder keeps recording until the others have left (at most its grace).
                procs.stop(timeouts=(12.0, 3.0))
                return LaunchSummary(True, lease.domain_id, time.monotonic() - t0, killed=dict(killed))
            respawner.poll(last_progress)
            for name in list(killed):
                if procs.children[name].poll() is not None and respawner.handles(name) \
                        and name not in respawner.pending:
                    del killed[name]   # killed by the deployment, and to be started again
                    respawner.died(name, last_progress)
            torn_down |= _note_torn_down(procs.left_by_teardown_signal() - torn_down)
            bad = procs.failed(but=set(killed) | respawner.pending | set(died) | torn_down)
            if bad and respawner.handles(bad):
                respawner.died(bad, last_progress)
            elif bad and options.mode == "realtime" and bad not in (RECORDER, EVENTS):
                # Real time goes on without it: the others run on and report its edges missing.
                died[bad] = last_progress
                print(f"warning: {bad} died ({_death(procs.children[bad].returncode)}) at t = "
                      f"{last_progress if last_progress is not None else float('nan'):.3f} s; the run goes on "
                      f"without it", file=sys.stderr, flush=True)
                timeline.event("died", bad, last_progress, exit_code=procs.children[bad].returncode)
            elif bad:
                rc = procs.children[bad].returncode
                procs.stop()
                reason = procs.error_line(bad) or _full_disk(out)
                raise LaunchError(f"node {bad} died ({_death(rc)})" + (f": {reason[7:]}" if reason else "")
                                  + f"; last lines of {procs.logs[bad]}:\n{procs.tail(bad)}")
            progress = _progress(out, sc, but=set(killed) | set(died))
            if progress is None:
                progress = last_progress  # not every agent has written yet: no news, not a change
            if events is not None and events.poll(progress):
                last_change = time.monotonic()
            if progress != last_progress:
                last_progress, last_change, said_waiting = progress, time.monotonic(), False
                timeline.moved(progress)
                if first_moving is None and progress:
                    first_moving = (time.monotonic() - t0, progress)
                wall = time.monotonic() - t0
                # On a terminal one line that updates; in a log a line every 5 s.
                if progress is not None and not options.quiet and (tty or wall - last_print >= 5.0):
                    last_print = wall
                    print(f"{chr(13) if tty else ''}  t = {progress:7.3f} s of {sc.duration_s:g} "
                          f"(wall {wall:6.1f} s)", end="" if tty else "\n", flush=True)
            elif progress is not None and progress >= sc.duration_s - 1e-9 and \
                    time.monotonic() - last_change > COMPLETE_EXIT_GRACE_S:
                # Every agent has finished; a node that does not exit is stopped, and named.
                stuck = procs.running(but=(RECORDER, EVENTS))
                if stuck:
                    print(f"warning: the run is complete but {stuck} did not exit within "
                          f"{COMPLETE_EXIT_GRACE_S:g} s; stopping them", file=sys.stderr)
                    procs.stop(stuck)
                    # One that wrote its report had done its work and hung in its DDS teardown
                    # (seen with 50 agents): stopping it costs nothing recorded.
                    torn_down |= {n for n in stuck if procs.wrote_report(n)}
                break
            elif (events is not None and events.partitioned) or respawner.pending:
                last_change = time.monotonic()  # a partition's pause is asked for, not a stall
            elif time.monotonic() - last_change > options.stall_timeout_s:
                waiting = _waiting_for(out, sc, procs, killed)   # before the stop makes every node "gone"
                procs.stop()
                raise LaunchError(f"no progress for {options.stall_timeout_s:g} s; {waiting}; "
                                  f"node logs are in {out / 'logs'}")
            elif time.monotonic() - last_change > WAIT_REPORT_S and not said_waiting and not options.quiet \
                    and not (progress is not None and progress >= sc.duration_s - 1e-9):
                said_waiting = True
                print(f"warning: simulated time has not moved for {WAIT_REPORT_S:g} s: "
                      f"{_waiting_for(out, sc, procs, killed)}", file=sys.stderr, flush=True)
            time.sleep(0.1)
        wall = time.monotonic() - t0
        if EVENTS in procs.children:
            procs.stop([EVENTS])  # after it has published every event and the recorder acknowledged them
        if RECORDER in procs.children:
            # It stops by itself once every publisher is gone and its queue is written.
            deadline = time.monotonic() + COMPLETE_EXIT_GRACE_S
            while time.monotonic() < deadline and procs.children[RECORDER].poll() is None and not interrupted:
                time.sleep(0.05)
        if tty:
            print()
        torn_down |= _note_torn_down(procs.left_by_teardown_signal() - torn_down)
        bad = procs.failed(but=set(killed) | set(died) | torn_down)
        if bad:
            reason = procs.error_line(bad) or _full_disk(out)
            raise LaunchError(f"node {bad} exited with code {procs.children[bad].returncode}"
                              + (f": {reason[7:]}" if reason else "") + f"; last lines:\n{procs.tail(bad)}")
        res = LaunchSummary(False, lease.domain_id, wall, killed=dict(killed), restarts=dict(respawner.restarts),
                            died=dict(died))
        if first_moving is not None and wall > first_moving[0]:
            res.startup_s = first_moving[0]
            res.steady_real_time_factor = (sc.duration_s - first_moving[1]) / (wall - first_moving[0])
        if net is not None:
            procs.stop()
            net.stop_stages()
            res.network = _write_network(out, dep, net, timeline)
        return res
    finally:
        procs.close()
        timeline.write()
        if net is not None:
            net.destroy()
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
        lease.release()


def recorded_requests(run_dir: Path) -> tuple[str, ...]:
    """The operator requests an earlier run's topology manager took, to replay them."""
    path = Path(run_dir) / "reports" / "topology_manager.json"
    try:
        doc = json.loads(path.read_text())
        return tuple(str(r["request"]) for r in doc.get("requests", []))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise LaunchError(f"{path}: cannot read the requests of that run ({exc})") from exc


def _write_network(out: Path, dep: Deployment, net: HostNetwork, timeline: _Timeline) -> dict:
    """DIR/network.json: the deployment, each host's link counters, the events."""
    doc = {"deployment": dep.name, "source": dep.source, "subnet": net.subnet, "discovery": dep.discovery,
           "discovery_server": net.discovery_server(), "hosts": net.counters(),
           "nodes": {n: h.name for h in dep.hosts for n in h.nodes}, "events": timeline.events,
           "links_carried_rtps": None}
    doc["links_carried_rtps"] = all(h["rtps"].get("sent_packets", 0) > 0 and h["rtps"].get("received_packets", 0) > 0
                                    for h in doc["hosts"].values())
    (out / "network.json").write_text(json.dumps(doc, indent=1))
    return doc


def message_shortfall(out: Path) -> dict[str, tuple[int, int]]:
    """Per topic: (published by the nodes, recorded in the bag), where the bag has fewer."""
    published = published_by_nodes(out)
    recorded = json.loads((out / "reports" / f"{RECORDER}.json").read_text())["recorded"]
    return {t: (n, recorded.get(t, 0)) for t, n in sorted(published.items()) if n and recorded.get(t, 0) < n}


def collect_trajectories(sc: Scenario, out: Path) -> Trajectories:
    """The run's samples as the agents sent them (each agent's own record) plus the leader's formula."""
    steps = sc.n_steps + 1
    traj = Trajectories.allocate(steps, len(sc.agents))
    traj.t[:] = np.arange(steps) * sc.period_s
    for col, a in enumerate(sc.agents):
        with np.load(out / "samples" / f"agent_{a.agent_id}.npz") as data:
            k = data["k"]
            for name in ("q", "dq", "effort", "r_hat", "v_hat"):
                getattr(traj, name)[k, col] = data[name]
    for row in range(steps):
        t = row * sc.period_s
        traj.q0[row], traj.dq0[row] = sc.leader.position(t), sc.leader.velocity(t)
    return traj


def _agent_reports(sc: Scenario, out: Path) -> dict:
    rep = {}
    for a in sc.agents:
        try:
            rep[f"agent_{a.agent_id}"] = json.loads((out / "reports" / f"agent_{a.agent_id}.json").read_text())
        except (OSError, ValueError):
            pass
    return rep


RATE_HELD_FRACTION = 0.95   # realtime: a node held its rate when it ran this share of the asked ticks...
LATE_STEPS_FRACTION = 0.05  # ...and at most this share of its steps ran more than a period late


def realtime_rate_problems(reports: dict) -> list[str]:
    """One line per agent that did not hold its realtime rate, with the rate it achieved."""
    out = []
    for name, rep in sorted(reports.items()):
        rt = rep.get("realtime")
        if not rt:
            out.append(f"{name}: no realtime timing reported")
            continue
        late = rt.get("late_steps_fraction", 0.0)
        if rt["achieved_rate_hz"] < RATE_HELD_FRACTION * rt["asked_rate_hz"] or late > LATE_STEPS_FRACTION:
            out.append(f"{name}: {rt['achieved_rate_hz']:.0f} Hz of {rt['asked_rate_hz']:.0f} Hz asked, "
                       f"{100 * late:.0f} % of steps more than a period late (p99 lateness "
                       f"{rt['lateness_p99_ms']:.1f} ms)")
    return out


def stray_traffic(reports: dict) -> tuple[list[str], list[str]]:
    """From the agents' reports: (conflicts, refused). A conflict is a second, different sample
    for a step already taken, so another writer published on that topic and the run may differ
    from a clean one; refused messages (malformed, out of order, forged topology) changed nothing."""
    conflicts, refused = [], []
    for name, rep in sorted(reports.items()):
        if rep.get("conflicting_samples"):
            conflicts.append(f"{name} received {rep['conflicting_samples']} conflicting samples: a second writer "
                             f"published on one of its input topics, and the first sample received was used")
        if rep.get("dropped"):
            forged = rep.get("forged_topologies", 0)
            refused.append(f"{name} refused {rep['dropped']} messages" + (f", {forged} of them topology updates that "
                                                                          "are not the scenario's" if forged else ""))
    return conflicts, refused


def run(sc: Scenario, out: Optional[Path] = None, options: RunOptions = RunOptions()) -> RunResult:
    """Run the scenario as a distributed system and measure it.

    Launches every node (:func:`launch`), compares what the nodes published with what the bag
    holds, and, when every node ran here, writes DIR/metrics.json from the agents' own records.
    Raises :class:`LaunchError` when the run fails.
    """
    out = Path(out) if out is not None else default_run_dir(sc, options.mode)
    summary = launch(sc, out, options)
    result = RunResult(out, summary)
    if (out / "reports" / f"{RECORDER}.json").exists() and not options.nodes:
        result.lost = message_shortfall(out)
    if summary.interrupted or options.nodes:
        return result
    if any(n.startswith("agent_") for n in [*summary.killed, *summary.died]):
        # A killed agent left no record of its own; the bag holds what it published.
        if summary.died and not options.quiet:
            print(f"error: {', '.join(summary.died)} died during the run and was not started again (--respawn "
                  f"would): no metrics; the bag holds what it published", file=sys.stderr)
        return result
    traj = collect_trajectories(sc, out)
    note = None if options.quiet else (lambda text: print(f"  ({text})", file=sys.stderr))
    doc = metrics(traj, sc, options.mode, baseline_summary(sc, out, note))
    doc["wall_time_s"] = summary.wall_s
    doc["real_time_factor"] = sc.duration_s / summary.wall_s
    reports = _agent_reports(sc, out)
    result.conflicts, result.refused = stray_traffic(reports)
    doc["stray_traffic"] = {"conflicts": result.conflicts, "refused": result.refused}
    doc["realtime"] = reports if options.mode == "realtime" else None
    if doc["realtime"] is not None:
        result.rate_problems = realtime_rate_problems(doc["realtime"])
        doc["realtime_rate_held"] = not result.rate_problems
        doc["realtime_rate_problems"] = result.rate_problems
    write_metrics(doc, out)
    result.metrics = doc
    return result
