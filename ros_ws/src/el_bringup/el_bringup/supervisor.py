"""The supervisor of one launcher's nodes: it starts them, watches them and stops them.

A run passes through named phases, each a method of :class:`Supervisor`:

1. ``prepare``: check the run directory and the bag, choose the nodes, their Fast DDS profile and
   the domain (a lease no other run on this machine can take), make the run's key;
2. ``start``: make a deployment's hosts, start every node, write DIR/run.json;
3. ``supervise``: until the agents have finished, restart what may be restarted, fire the
   deployment's events, follow simulated time (the slowest agent's progress file) and stop the
   run when it stalls or a node fails;
4. ``finish``: let the recorder write the bag's end, check every node's exit, measure start-up
   and the steady real-time factor;
5. ``close`` (always): stop what still runs, remove the hosts, write DIR/timeline.json, release
   the domain.

Everything the loop decides on is in :class:`Watch`, one object, not in local variables.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import socket
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from el_bag.bag import BAG_METADATA
from el_bringup.hosts import HostNetwork, HostsUnavailable, remove_leftovers, unavailable_reason
from el_bringup.nodes import (
    EVENTS,
    HELPERS,
    LEADER,
    RECORDER,
    UNPACED,
    WATCH_WRITE_S,
    NodeSpec,
    bridge_spec,
    events_spec,
    node_names,
    node_specs,
    watch_spec,
)
from el_bringup.pauses import PauseWatch
from el_bringup.processes import (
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
from el_bringup.progress import Progress
from el_bringup.project import locate
from el_bringup.run_start import Start, ask_leader, choose_start
from el_core.clock import wall_clock_ns
from el_core.models.urdf import UrdfModel
from el_core.scene import World
from el_experiment.deployment import Deployment, Event, fault_storm
from el_experiment.run_dir import RunDir
from el_experiment.runfile import new_run_file, write_run_file
from el_experiment.scenario import Scenario, team_reach
from el_msgs_shim.conventions import (
    ARM_MARKERS_PER_S,
    RECORDER_STOP_GRACE_S,
    RESUBSCRIBE_AFTER_S,
    STATUS_DIR_ENV,
    STATUS_PERIOD_ENV,
    STOP_ACK_TIMEOUT_S,
)
from el_msgs_shim.operator import OPEN_CONTROL_ENV
from el_msgs_shim.runtime import EXIT_WILL_NOT_RECOVER, TEARDOWN_ALARM_S
from el_msgs_shim.starts import START_ENV, new_start_id

MODES = ("lockstep", "realtime")
COMPLETE_EXIT_GRACE_S = 15.0  # a node still running this long after the last step is stopped, and named
MIN_FREE_BAG_BYTES = 50 * 1024 * 1024
POLL_S = 0.1  # the supervision loop's period [s]
# SIGINT, then SIGTERM after this long, then SIGKILL: a recorder asked to stop keeps recording
# until the others have left, for at most its grace, then closes the bag; SIGTERM sooner would
# restart its grace, and SIGKILL would cut the bag's end off [s].
STOP_TIMEOUTS = (RECORDER_STOP_GRACE_S + 4.0, 3.0)
# Lockstep: a node stopped past its lease is started again once the run, after it continued, has
# not moved for this long: its peers' re-subscriptions have had their chance [s].
REPAIR_AFTER_S = RESUBSCRIBE_AFTER_S + 2.0
REPAIR_TRIES = 3     # a node is started again after pauses at most this often: repairs never feed on themselves
REPAIR_AT_ONCE_MAX = 4 * (os.cpu_count() or 1)   # nodes the launcher may start again at once after its own stop
LOST_AFTER_S = 3.0  # a split run: another machine's node gone this long before the end is lost [s]


def lost_named_within_s(lease_s: float) -> float:
    """The longest time [s] from the death of another machine's launcher (or of the machine, or
    its link) until this launcher names that machine's nodes as lost, for a participant lease of
    ``lease_s`` [s] (the run's Fast DDS profile, leaseDuration).

    Each node first finishes, as on any SIGTERM: its last samples acknowledged (at most
    STOP_ACK_TIMEOUT_S), its DDS teardown (at most TEARDOWN_ALARM_S). DDS forgets it at once on
    that clean exit, or after its lease when nothing of it is left to say goodbye; the watch sees
    that within WATCH_WRITE_S, and the node must stay gone for LOST_AFTER_S.
    """
    return STOP_ACK_TIMEOUT_S + TEARDOWN_ALARM_S + lease_s + WATCH_WRITE_S + LOST_AFTER_S


__all__ = [
    "MODES",
    "HostsUnavailable",
    "LaunchError",
    "LaunchSummary",
    "RunOptions",
    "Supervisor",
    "launch",
    "lost_named_within_s",
    "simulated_time_s",
]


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
    foxglove_port
        Serve the run live to Foxglove on ws://127.0.0.1:PORT (:mod:`el_foxglove.bridge_node`);
        None: no bridge.
    fault_storm_s
        A fault storm: every this many seconds of simulated time, SIGKILL one node drawn at
        random (seeded by ``fault_seed``) and start it again; implies ``respawn`` of every node.
        The launcher's own kills do not count against a node's RESPAWN_TRIES. ``fault_group``
        nodes are killed at once each time (distinct, drawn together).
    topology_requests
        Operator requests for the topology manager to replay, as an earlier run recorded them
        (``requests`` in its DIR/reports/topology_manager.json, :func:`recorded_requests`).
    max_bagfile_size
        Split the bag into files of about this many bytes, as rosbag2 does (0: one file).
    run_key, run_id
        A run split over machines (el_experiment.runfile): the run file's key, which every
        machine's nodes share, and its id; None: a fresh key for this launcher's run alone.
    interfaces
        Network interfaces the nodes' UDP may use (with ``network``); empty: every one.
    discovery_server
        HOST:PORT of a Fast DDS discovery server to discover through instead of multicast.
    open_control
        The nodes take operator changes (gains, topology requests) unsealed, from anyone on the
        domain (``ros2 param set``, ``ros2 service call``); False: only changes sealed with the
        run's key (el_msgs_shim.operator), as ``scripts/el ctl`` makes them.
    run_file
        The run file this launcher's run comes from (DIR/run.json names it, for ``scripts/el
        ctl``); None: the launcher writes one of its own, DIR/params/run-file.json.
    authenticate
        Give the nodes the run's key, with which each tags what it publishes and refuses what is
        not tagged (el_msgs_shim.auth); False (benchmark only): no key, nothing tagged or checked.
    status_period_s
        Every node writes its report so far, with its resident memory, to DIR/status/NAME.json
        every this many seconds of wall time (:func:`el_msgs_shim.runtime.write_status`); None: no
        statuses.
    """

    mode: str = "lockstep"
    domain_id: int | None = None
    nodes: tuple[str, ...] | None = None
    network: bool = False
    record: bool = True
    stall_timeout_s: float = 60.0
    quiet: bool = False
    fastdds_profile: Path | None = None
    arm_markers_per_s: float = ARM_MARKERS_PER_S
    deployment: Deployment | None = None
    skeleton: bool = False
    respawn: tuple[str, ...] = ()
    topology_requests: tuple[str, ...] = ()
    forkserver: bool = True
    foxglove_port: int | None = None
    fault_storm_s: float | None = None
    fault_seed: int = 0
    fault_group: int = 1
    max_bagfile_size: int = 0
    status_period_s: float | None = None
    authenticate: bool = True
    run_key: str | None = None
    run_id: str | None = None
    interfaces: tuple[str, ...] = ()
    discovery_server: str | None = None
    open_control: bool = False
    run_file: Path | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")


@dataclass
class LaunchSummary:
    """What the process side of a run measured."""

    interrupted: bool
    domain_id: int
    wall_s: float = float("nan")
    startup_s: float | None = None
    steady_real_time_factor: float | None = None
    killed: dict = field(default_factory=dict)
    network: dict | None = None
    restarts: dict = field(default_factory=dict)   # node -> how often it was started again
    died: dict = field(default_factory=dict)       # node -> simulated time it died for good (realtime)


def _check_writable(bag_dir: Path) -> None:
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


def _agent_times(out: Path, sc: Scenario) -> dict[str, float | None]:
    """Simulated time each agent has reached, from its progress file (written whole and renamed
    by the agent); None for an agent that has written none (yet)."""
    times = {}
    for a in sc.agents:
        name = f"agent_{a.agent_id}"
        try:
            t = float(RunDir(out).progress(name).read_text())
        except (OSError, ValueError):
            t = None
        times[name] = t if t is not None and math.isfinite(t) else None
    return times


def _progress(out: Path, sc: Scenario, but: Iterable[str] = ()) -> float | None:
    """Simulated time reached by the slowest agent (not counting ``but``); None while one of them
    has no progress file."""
    ts = [t for name, t in _agent_times(out, sc).items() if name not in but]
    known = [t for t in ts if t is not None]
    return min(known) if known and len(known) == len(ts) else None


def realtime_epoch_ns(out: Path) -> int | None:
    """Realtime: the wall-clock time [ns] of t = 0, once the leader has chosen it (its
    DIR/samples/leader.start, written whole); None before."""
    try:
        epoch = int(RunDir(out).leader_start.read_text())
    except (OSError, ValueError):
        return None
    return epoch if epoch > 0 else None


def realtime_now_s(epoch_ns: int | None, duration_s: float) -> float | None:
    """Realtime: t [s] now on this machine's wall clock, at most ``duration_s``; None before t = 0
    or without an epoch. This, not the slowest agent's progress file, is the run's time: that
    file lags by its writing period, and by seconds after a slow start, when the agents run the
    steps they missed in a burst."""
    if not epoch_ns:
        return None
    t = (wall_clock_ns() - epoch_ns) / 1e9
    return min(t, duration_s) if t >= 0 else None


def simulated_time_s(out: Path, sc: Scenario, mode: str) -> float | None:
    """The time [s] a run in ``out`` has reached: in realtime the wall clock since t = 0, in
    lockstep the slowest agent's progress file; None before either is known."""
    if mode == "realtime":
        return realtime_now_s(realtime_epoch_ns(out), sc.duration_s)
    return _progress(out, sc)


FULL_DISK_BYTES = 1024 * 1024


def _full_disk(out: Path) -> str | None:
    """What a full disk under the run directory means for the run (the node's own log, on that
    disk, may not have room for its last words), or None."""
    try:
        free = shutil.disk_usage(out).free
    except OSError:
        return None
    if free >= FULL_DISK_BYTES:
        return None
    return (f"the disk of {out} is full ({free // 1024} KiB free): the bag keeps what was written up to its "
            f"last complete chunk; 'scripts/el recover {out}' rebuilds a bag of it once there is room")


class _Timeline:
    """What happened when: simulated time against wall time, and every event of the run, kept in
    DIR/timeline.json and, one line per event as it happens, DIR/events.jsonl."""

    def __init__(self, out: Path, t0: float) -> None:
        self.out, self.t0 = out, t0
        self.progress: list[tuple[float, float]] = []
        self.events: list[dict] = []
        self._append("")

    def moved(self, sim_s: float | None) -> None:
        if sim_s is not None:
            self.progress.append((round(time.monotonic() - self.t0, 3), sim_s))

    def event(self, kind: str, target: str, sim_s: float | None, **extra) -> dict:
        e = {"wall_s": round(time.monotonic() - self.t0, 3), "t_s": sim_s, "kind": kind, "target": target, **extra}
        self.events.append(e)
        self._append(json.dumps(e) + "\n")
        return e

    def _append(self, text: str) -> None:
        # On a full disk the run's own error says so; the timeline must not hide it behind another.
        try:
            with open(RunDir(self.out).events, "a") as fh:
                fh.write(text)
        except OSError:
            pass

    def write(self) -> None:
        with contextlib.suppress(OSError):
            RunDir(self.out).timeline.write_text(json.dumps(
                {"progress": self.progress, "events": self.events,
                 "wall_per_simulated_s": wall_per_simulated_second(self.progress)}))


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

    def __init__(self, events: tuple[Event, ...], net: HostNetwork | None, procs: NodeProcesses, timeline: _Timeline,
                 say: Callable[..., None]) -> None:
        self.pending = list(events)
        self.net, self.procs, self.timeline, self.say = net, procs, timeline, say
        self.partitions: dict[str, float] = {}   # host -> wall time (monotonic) the partition ends
        self.killed: dict[str, float | None] = {}

    def poll(self, sim_s: float | None) -> bool:
        """Fire what is due; True when something ended (the stall watchdog then starts afresh)."""
        changed = False
        while self.pending and sim_s is not None and sim_s >= self.pending[0].at_s - 1e-9:
            ev = self.pending.pop(0)
            if ev.kind == "partition":
                assert self.net is not None and ev.for_s is not None   # the deployment's loader: hosts and for_s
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
            if time.monotonic() >= end and self.net is not None:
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


def _death(rc: int | None) -> str:
    if rc is not None and rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit code {rc}"


class _Respawner:
    """Starts the nodes that may be restarted again when they die, with a back-off."""

    def __init__(self, names: set[str], specs: dict[str, NodeSpec], procs: NodeProcesses,
                 net: HostNetwork | None, timeline: _Timeline, say: Callable[..., None], info: dict,
                 out: Path) -> None:
        self.names, self.specs, self.procs, self.net = names, specs, procs, net
        self.timeline, self.say, self.info, self.out = timeline, say, info, out
        self.restarts: dict[str, int] = {}
        self.repairs: dict[str, int] = {}  # node -> how often it was started again after a pause
        self.due: dict[str, float] = {}   # node -> monotonic time of its restart

    def handles(self, name: str) -> bool:
        """Whether ``name`` is restarted: a respawned node with tries left that did not say it
        would fail the same way again (EXIT_WILL_NOT_RECOVER)."""
        rc = self.procs.children[name].returncode
        return (name in self.names and self.restarts.get(name, 0) < RESPAWN_TRIES
                and rc != EXIT_WILL_NOT_RECOVER)

    def died(self, name: str, sim_s: float | None, counted: bool = True) -> None:
        """Schedule ``name``'s restart; ``counted``: its own failure (the launcher's own kills, a
        deployment's events and a fault storm, are not)."""
        n = self.restarts.get(name, 0) + 1
        if counted:
            self.restarts[name] = n
        delay = RESPAWN_BACKOFF_S * 2 ** (n - 1)
        self.due[name] = time.monotonic() + delay
        rc = self.procs.children[name].returncode
        at = f" at t = {sim_s:.3f} s" if sim_s is not None else ""
        self.say(f"  restart: {name} died ({_death(rc)}){at}; starting it again in {delay:g} s "
                 + (f"(restart {n} of at most {RESPAWN_TRIES})" if counted else "(killed by the launcher: not "
                    "counted against its tries)"))
        self.timeline.event("died", name, sim_s, exit_code=rc)
        # Until it is started again, run.json names no pid for it: the dead one is nobody's.
        _write_run_info(self.out, self.info, self.procs, gone=set(self.due))

    def repair(self, name: str, sim_s: float | None, stopped_s: float) -> None:
        """Start ``name`` again because it was stopped past its discovery lease (el_bringup.pauses),
        whether or not it is one the run respawns: not counted against its tries."""
        self.say(f"  repair: {name} was stopped for {stopped_s:.1f} s, longer than its discovery lease, and may "
                 f"have come back cut off from a peer: starting it again from its journal")
        self.timeline.event("repair", name, sim_s, stopped_s=round(stopped_s, 3))
        self.repairs[name] = self.repairs.get(name, 0) + 1
        self.procs.kill(name)
        self.died(name, sim_s, counted=False)

    def poll(self, sim_s: float | None) -> None:
        for name, when in list(self.due.items()):
            if time.monotonic() >= when:
                del self.due[name]
                _start_nodes(self.procs, [self._restarted_spec(name)], self.net, restart=True)
                self.timeline.event("restart", name, sim_s, restart=self.restarts.get(name, 0))
                self.say(f"  restart: {name} started again (pid {self.procs.children[name].pid})")
                _write_run_info(self.out, self.info, self.procs, gone=set(self.due))

    def _restarted_spec(self, name: str) -> NodeSpec:
        """Realtime: a node started again after t = 0 is given the run's epoch, so that it need
        not hear /el/start from a leader that may itself be down, or finished."""
        spec = self.specs[name]
        epoch = self.info.get("start_wall_ns")
        if not epoch or "start_wall_ns" not in spec.params:
            return spec
        return replace(spec, params={**spec.params, "start_wall_ns": int(epoch)})

    @property
    def pending(self) -> set[str]:
        return set(self.due)


def _write_run_info(out: Path, info: dict, procs: NodeProcesses, gone: Iterable[str] = ()) -> None:
    """DIR/run.json with the live nodes' pids (``gone``: dead, waiting to be started again)."""
    info["pids"] = {n: p.pid for n, p in procs.children.items() if n not in set(gone)}
    RunDir(out).write_run_info(info)


# Above this many nodes on one host the nodes talk over UDP loopback only. Measured: 50-agent
# runs (53 nodes) over shared memory stalled twice when an agent subscribed to a new neighbour
# at a switch (the writer matched, no sample ever came, through any number of new subscriptions)
# and with larger segments and port queues never finished discovery; over UDP loopback the same
# 10 s run completes. 23 nodes (20 agents) run over shared memory, 15 % faster than over UDP.
SHARED_MEMORY_MAX_NODES = 32

WAIT_REPORT_S = 5.0  # simulated time standing still this long: say what the run waits for


def read_graph(out: Path) -> dict:
    """What this machine's watch (el_recorder.watch_node) last saw of the run's nodes on the
    graph: ``present`` and ``gone`` (seen once, not now); empty before it wrote anything."""
    try:
        doc = json.loads(RunDir(out).watch_graph.read_text())
        return doc if isinstance(doc, dict) else {}
    except (OSError, ValueError):
        return {}


def _watch_progress(out: Path, duration_s: float) -> float | None:
    """The run's simulated time as this machine's watch last wrote it, at most the run's end
    (a realtime watch counts the wall clock on)."""
    try:
        t = float(RunDir(out).watch_progress.read_text())
    except (OSError, ValueError):
        return None
    return min(max(t, 0.0), duration_s) if math.isfinite(t) else None


def _elsewhere(out: Path, sc: Scenario, here: set[str], record: bool) -> str:
    """A split run: the other machines' nodes not on the graph yet, or gone from it."""
    graph = read_graph(out)
    others = [n for n in node_names(sc, record)[0] if n not in here]
    missing = [n for n in others if n not in graph.get("present", ()) and n not in graph.get("gone", ())]
    gone = [n for n in others if n in graph.get("gone", ())]
    parts = []
    if missing:
        parts.append("not yet discovered on other machines: " + ", ".join(missing))
    if gone:
        parts.append("gone from the graph (another machine's launcher or link): " + ", ".join(gone))
    return "; ".join(parts)


def _refuses_unauthenticated(log: Path | None, tail_bytes: int = 65536) -> bool:
    """Whether a node's log (its last ``tail_bytes``) says it refused messages for their tags."""
    try:
        with open(log, "rb") as fh:  # type: ignore[arg-type]
            fh.seek(max(0, fh.seek(0, os.SEEK_END) - tail_bytes))
            text = fh.read()
        return b"not authenticated" in text or b"authentication does not hold" in text
    except (OSError, TypeError):
        return False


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
    elif not known and any(n.startswith("agent_") for n in procs.children):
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


def _start_nodes(procs: NodeProcesses, specs: list[NodeSpec], net: HostNetwork | None,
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
                Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]), RunDir(procs.out).profile("fastdds_restarted")))
        procs.start(spec, prefix=net.command_prefix(spec.name) if net else (), env=env, append_log=restart)




@dataclass
class Watch:
    """What the supervision loop knows between two of its polls."""

    changed_at: float                          # monotonic time simulated time last moved [s]
    progress: float | None = None           # simulated time of the slowest agent [s]
    said_waiting: bool = False                 # the "has not moved" warning was given for this pause
    first_moving: tuple[float, float] | None = None  # (wall, simulated) when start-up was over
    torn_down: set[str] = field(default_factory=set)    # left by the teardown alarm after their report
    died: dict[str, float | None] = field(default_factory=dict)  # realtime: gone for good, at t
    said_starved: bool = False                         # the "machine is overloaded" warning was given
    lost: set[str] = field(default_factory=set)        # a split run: other machines' nodes gone from the graph
    gone_since: dict[str, float] = field(default_factory=dict)   # ... and since when (monotonic) [s]


class Supervisor:
    """Runs one launcher's share of a scenario: its nodes, from start to exit (module docstring)."""

    def __init__(self, sc: Scenario, out: Path, options: RunOptions) -> None:
        self.sc, self.out, self.options = sc, Path(out), options
        self.dep = options.deployment
        self.say: Callable[..., None] = (lambda *a: None) if options.quiet else (lambda *a: print(*a, flush=True))
        self.interrupted = False
        self.net: HostNetwork | None = None
        self.events: _Events | None = None
        self.killed: dict[str, float | None] = {}

    def run(self) -> LaunchSummary:
        """Every phase in order; :class:`LaunchError` when the run cannot start or fails."""
        self.prepare()
        old_int = signal.signal(signal.SIGINT, self._on_signal)
        old_term = signal.signal(signal.SIGTERM, self._on_signal)
        # The terminal or the ssh session that started it is gone (el_bringup.remote): as Ctrl-C.
        old_hup = signal.signal(signal.SIGHUP, self._on_signal)
        try:
            self.start()
            if not self.supervise():
                self.progress.close()
                self.say("interrupted: stopping every node (each sends its last samples first)")
                self.procs.stop(timeouts=STOP_TIMEOUTS)
                return LaunchSummary(True, self.lease.domain_id, time.monotonic() - self.t0, killed=dict(self.killed))
            return self.finish()
        finally:
            self.close()
            self._end_start()
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)
            signal.signal(signal.SIGHUP, old_hup)

    def _on_signal(self, signum, frame) -> None:
        self.interrupted = True
        if signum == signal.SIGHUP:
            # Nobody reads the terminal any more, and writing to it would fail: say the rest to nobody.
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            os.close(devnull)

    def _end_start(self) -> None:
        """DIR/run.json says the start is over: a launcher started again into DIR begins a new one
        (only a launcher that never got here, killed or its machine down, leaves a start to rejoin)."""
        self.info["ended"] = True
        try:
            if RunDir(self.out).run_info.exists():
                _write_run_info(self.out, self.info, self.procs)
        except OSError:
            pass   # a full disk: the run's own error is the one to show; its start stays open to rejoin

    # -- phase 1 -------------------------------------------------------------------------------
    def prepare(self) -> None:
        """Checks, the nodes to start, their profile, the domain lease and the environment."""
        sc, out, options, dep = self.sc, self.out, self.options, self.dep
        if options.mode == "realtime" and sc.delay.steps:
            raise LaunchError(f"{sc.name}: delay.steps = {sc.delay.steps} is emulated in lockstep and the reference "
                              "run; a realtime run's delay is its links' (a deployment's delay_ms, or scripts/el "
                              "netsweep --delay-ms)")
        if dep is not None:
            why = unavailable_reason()
            if why:
                raise HostsUnavailable(why)
        RunDir(out).make()
        if options.record:
            _check_writable(RunDir(out).bag)
        self.specs = self._chosen_specs(node_specs(sc, options.mode, out, options.record, options.arm_markers_per_s,
                                                   options.skeleton, options.topology_requests,
                                                   options.max_bagfile_size))
        if options.foxglove_port is not None:
            self.specs.append(self._bridge(options.foxglove_port))
        profile, over_udp = fastdds_profile_for(options, len(self.specs), RunDir(out).params)
        if options.interfaces:
            profile = profile_on_interfaces(profile, [interface_address(n) for n in options.interfaces],
                                            RunDir(out).profile("fastdds_interfaces"))
        self.lease = DomainLease(options.domain_id)
        self.participant_lease_s = lease_of(profile)
        self.env = ros_env(self.lease.domain_id, profile)
        if options.discovery_server:
            self.env["ROS_DISCOVERY_SERVER"] = options.discovery_server
        self.env.pop(OPEN_CONTROL_ENV, None)
        if options.open_control:
            self.env[OPEN_CONTROL_ENV] = "1"
        self.env.pop(START_ENV, None)
        self.start_of_run = Start(new_start_id(), False)
        run_file = self._key_the_run(sc, out) if options.authenticate else None
        if options.status_period_s:
            status = RunDir(out).status
            status.mkdir(exist_ok=True)
            self.env.update({STATUS_DIR_ENV: str(status), STATUS_PERIOD_ENV: f"{options.status_period_s:g}"})
        # A team of URDF models imports pinocchio in the fork server too: once, not once per agent.
        preload = {"pinocchio"} if any(isinstance(a.model, UrdfModel) for a in sc.agents) else set()
        self.procs = NodeProcesses(out, self.env, forkserver=options.forkserver and dep is None,
                                   modules=sorted({s.module for s in self.specs} | preload))
        where = f" on {len(dep.hosts)} hosts ({dep.name})" if dep else ""
        self.say(f"{sc.name}: {options.mode} run of {sc.duration_s:g} s on ROS_DOMAIN_ID={self.lease.domain_id} "
                 f"({len(self.specs)} nodes{where}) -> {out}")
        if over_udp and self.env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(profile):
            self.say(f"  {len(self.specs)} nodes: UDP loopback only, no shared memory (more than "
                     f"{SHARED_MEMORY_MAX_NODES} nodes lose samples over it on this machine; docs/benchmarks.md)")
        dead, freed = remove_stale_shared_memory(self.lease.domain_id)
        if dead:
            self.say(f"  removed {dead} shared-memory files of Fast DDS processes that are gone "
                     f"({freed / 2 ** 20:.0f} MiB)")
        self.t0 = time.monotonic()
        self.timeline = _Timeline(out, self.t0)
        # What `scripts/el ctl DIR ...` needs to reach the run's nodes.
        self.info = {"domain_id": self.lease.domain_id, "fastdds_profile": self.env["FASTRTPS_DEFAULT_PROFILES_FILE"],
                     "namespace": None, "discovery_server": options.discovery_server, "mode": options.mode,
                     "scenario": sc.name,
                     "launcher_pid": os.getpid(), "run_id": options.run_id,
                     "start_id": self.start_of_run.start_id, "rejoined": self.start_of_run.rejoined,
                     "run_file": str(run_file) if run_file else None, "open_control": options.open_control,
                     "world_cell": World.for_reach(team_reach(sc)).cell, "joints": sc.agents[0].model.dof}

    def _key_the_run(self, sc: Scenario, out: Path) -> Path:
        """Give the nodes the key of this start of the run (el_bringup.run_start): each tags what
        it publishes with it, refuses what it did not tag, and takes only operator changes sealed
        with it. Returns the run file that holds the run's key, readable by its owner only
        (``scripts/el ctl`` seals with it): the one given, or DIR/params/run-file.json for this
        launcher's own run."""
        options = self.options
        if options.run_file is not None:
            run_key, path = str(options.run_key), Path(options.run_file).resolve()
        else:
            rf = new_run_file(sc, self.lease.domain_id, options.mode, sc.duration_s, options.discovery_server,
                              options.interfaces, options.open_control, key=options.run_key, run_id=options.run_id)
            path = RunDir(out).run_file
            write_run_file(rf, path)
            run_key = rf.key
        leads = LEADER in {s.name for s in self.specs}
        if not leads:
            self.say(f"  asking the run's leader which start it is in (at most {options.stall_timeout_s:g} s)")
        self.start_of_run = choose_start(out, options.run_id, leads,
                                         lambda: ask_leader(self.env, run_key, options.stall_timeout_s))
        self.env.update(self.start_of_run.node_env(run_key))
        if self.start_of_run.rejoined:
            self.say(f"  rejoining start {self.start_of_run.start_id[:8]} of the run: its nodes resume from "
                     f"{RunDir(out).samples}")
        return path

    def _chosen_specs(self, specs: list[NodeSpec]) -> list[NodeSpec]:
        """The nodes this launcher starts: all, or those of ``--nodes`` (and then its watch of the
        rest, el_recorder.watch_node, when other machines run the rest)."""
        self.split = False
        if not self.options.nodes:
            return specs
        if self.dep is not None:
            raise LaunchError("--nodes cannot go with a deployment: the deployment places every node")
        unknown = set(self.options.nodes) - {s.name for s in specs}
        if unknown:
            raise LaunchError(f"--nodes: unknown node(s) {sorted(unknown)}; this run has {[s.name for s in specs]}")
        chosen = [s for s in specs if s.name in self.options.nodes]
        if len(chosen) < len(specs):
            self.split = True
            chosen.append(watch_spec(self.sc, self.options.mode, self.out, self.options.record,
                                     [s.name for s in chosen]))
        return chosen

    def _bridge(self, port: int) -> NodeSpec:
        """The Foxglove bridge on this machine, its port checked free before any node starts."""
        if self.dep is not None:
            raise LaunchError("--foxglove cannot go with a deployment: its hosts' loopback is not this machine's")
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                probe.bind(("127.0.0.1", port))
            except OSError as exc:
                raise LaunchError(f"--foxglove: port {port} on 127.0.0.1 cannot be served: "
                                  f"{exc.strerror or exc}") from None
        return bridge_spec(self.sc, self.options.mode, self.out, port)

    # -- phase 2 -------------------------------------------------------------------------------
    def start(self) -> None:
        """A deployment's hosts, then every node; DIR/run.json names them."""
        if self.dep is not None:
            self._make_hosts(self.dep)
        rejoined = self.start_of_run.rejoined
        if not rejoined:
            # Of an earlier run into this directory: nothing to resume from, no epoch to keep.
            for old in RunDir(self.out).resumable():
                old.unlink(missing_ok=True)
        _start_nodes(self.procs, self.specs, self.net, restart=rejoined)
        _write_run_info(self.out, self.info, self.procs)
        if self.options.fault_storm_s:
            self._add_fault_storm(self.options.fault_storm_s, self.options.fault_seed, self.options.fault_group)
        if self.events is not None:
            self.killed = self.events.killed
        respawn = set(self.options.respawn) | set(self.dep.respawn if self.dep is not None else ())
        if self.options.fault_storm_s:
            respawn.add("all")
        if "all" in respawn:
            respawn = {s.name for s in self.specs} - set(HELPERS)
        self.respawner = _Respawner(respawn, {s.name: s for s in self.specs}, self.procs, self.net, self.timeline,
                                    self.say, self.info, self.out)
        self.watch = Watch(changed_at=time.monotonic())
        self.pauses = PauseWatch(self.participant_lease_s)
        self.progress = Progress(f"{self.sc.name}: {self.options.mode} run", self.sc.duration_s, "s simulated",
                                 enabled=not self.options.quiet, stream=sys.stdout)

    def _add_fault_storm(self, period_s: float, seed: int, group: int) -> None:
        """Kill events every ``period_s`` simulated seconds, each of ``group`` nodes drawn at
        random (el_experiment.deployment.fault_storm)."""
        victims = [s.name for s in self.specs if s.name not in HELPERS]
        try:
            storm = fault_storm(victims, self.sc.duration_s, period_s, seed, group)
        except ValueError as exc:
            raise LaunchError(f"--fault-group: {exc}") from None
        if self.events is None:
            self.events = _Events(storm, self.net, self.procs, self.timeline, self.say)
        else:
            self.events.pending = sorted(self.events.pending + list(storm), key=lambda e: e.at_s)
        what = "one" if group == 1 else f"{group} at once"
        self.say(f"  fault storm: {len(storm)} kills, {what} every {period_s:g} s of simulated time (seed {seed})")

    def _make_hosts(self, dep: Deployment) -> None:
        gone = remove_leftovers(self.lease.domain_id)
        if gone:
            self.say(f"  removed {len(gone)} network namespaces of runs that are gone: {', '.join(gone)}")
        self.net = net = HostNetwork(dep, self.lease.domain_id, RunDir(self.out).logs)
        net.create()
        server = net.discovery_server()
        if server:
            self.env["ROS_DISCOVERY_SERVER"] = server
            net.start_discovery_server()
        self.say(f"  hosts on {net.subnet}: " + "; ".join(
            f"{h.name} {net.address(h.name)} ({', '.join(h.nodes)})" for h in dep.hosts)
            + (f"; discovery server {server}" if server else "; multicast discovery"))
        self.events = _Events(dep.events, net, self.procs, self.timeline, self.say)
        self.info["namespace"] = net.command_prefix(EVENTS)[-1]
        self.info["discovery_server"] = server
        # On the recorder's host (the first when there is none), beside the launcher's log.
        self.specs = [*self.specs, events_spec(self.out)]

    # -- phase 3 -------------------------------------------------------------------------------
    def supervise(self) -> bool:
        """Poll until every node but the recorder has finished; False when interrupted."""
        procs, w = self.procs, self.watch
        # A machine of a split run waits for its own recorder too: nobody else here would.
        unpaced = HELPERS if self.split else UNPACED
        while not procs.all_done(but=unpaced) or self.respawner.pending - {RECORDER}:
            if self.interrupted:
                return False
            self.respawner.poll(w.progress)
            self._restart_killed()
            w.torn_down |= _note_torn_down(procs.left_by_teardown_signal() - w.torn_down)
            self._handle_failure()
            self._repair_pauses()
            self._note_start()
            if self._follow_progress():
                break
            time.sleep(POLL_S)
        return True

    def _repair_pauses(self) -> None:
        """Name each pause past the lease; in lockstep, start the paused nodes again once the run
        has stood still for REPAIR_AFTER_S since the last of them continued (their peers'
        re-subscriptions came to nothing)."""
        procs, w = self.procs, self.watch
        live = {n: p.pid for n, p in procs.children.items()
                if n not in HELPERS and n not in self.respawner.pending and p.poll() is None}
        new = self.pauses.poll(live)
        if len(new) > REPAIR_AT_ONCE_MAX and set(new) == set(live):
            # The launcher itself stood still as long: its machine, or its process group, stopped.
            # Starting every node of a big run again at once would starve the machine in turn.
            print(f"warning: the launcher was not scheduled for {max(new.values()):.1f} s (this machine, or its "
                  f"process group, stopped); {len(live)} nodes are too many to start again at once on "
                  f"{os.cpu_count()} cores: none is repaired (the run goes on, or ends at its stall timeout)",
                  file=sys.stderr, flush=True)
            for name in new:
                self.pauses.forget(name)
            new = {}
        for name, stopped_s in new.items():
            self.say(f"  pause: {name} was stopped for {stopped_s:.1f} s")
        self._note_starved()
        if self.options.mode != "lockstep" or not self.pauses.suspects or self.pauses.stopped:
            return
        # Start-up is no stall: a big run takes long to discover itself, and it stands still meanwhile.
        if w.first_moving is None or time.monotonic() - max(w.changed_at, self.pauses.continued_at) < REPAIR_AFTER_S:
            return
        for name in [n for n in self.pauses.suspects if n in live]:
            self.pauses.forget(name)
            if self.respawner.repairs.get(name, 0) >= REPAIR_TRIES:
                print(f"warning: {name} was stopped past its lease again, after {REPAIR_TRIES} repairs: not "
                      f"started again (the run goes on, or ends at its stall timeout)", file=sys.stderr, flush=True)
                continue
            self.respawner.repair(name, w.progress, self.pauses.suspects.get(name, 0.0))

    def _note_starved(self) -> None:
        """Say once that the launcher waited longer than a lease for a CPU: the machine is too
        busy for this run (it goes on, slowly), and no node is taken for stopped."""
        starved = self.pauses.starved_s
        if starved and not self.watch.said_starved:
            self.watch.said_starved = True
            print(f"warning: this machine is overloaded: the launcher waited {starved:.1f} s for a CPU between two "
                  f"looks at its {len(self.procs.children)} nodes ({os.cpu_count()} cores); the run goes on slowly, "
                  f"and a slow node is not taken for a stopped one", file=sys.stderr, flush=True)

    def _note_start(self) -> None:
        """Realtime: the wall-clock epoch of t = 0 into DIR/run.json, once the leader chose it."""
        if self.options.mode != "realtime" or "start_wall_ns" in self.info:
            return
        epoch = realtime_epoch_ns(self.out)
        if epoch is None:
            return
        self.info["start_wall_ns"] = epoch
        _write_run_info(self.out, self.info, self.procs)

    def _note_clock(self) -> None:
        """Realtime over machines: this machine's clock against the leader's, as the watch
        estimated it (el_core.clock.OffsetEstimate), into DIR/run.json and one line."""
        try:
            doc = json.loads(RunDir(self.out).watch_clock.read_text())
            offset_ms, samples = float(doc["offset_ms"]), int(doc["samples"])
        except (OSError, ValueError, KeyError, TypeError):
            self.say("clock: no sample of the leader reached this machine: its clock's offset is not known")
            return
        self.info.update(clock_offset_ms=offset_ms, clock_offset_samples=samples)
        _write_run_info(self.out, self.info, self.procs)
        self.say(f"clock: this machine's clock reads {offset_ms:+.3f} ms against the leader's (+: ahead; the "
                 f"smallest delay from stamp to arrival of {samples} leader samples, which also counts the "
                 f"smallest delivery delay)")

    def _restart_killed(self) -> None:
        """A node the deployment killed, and that may be restarted, is handed to the respawner."""
        for name in list(self.killed):
            if self.procs.children[name].poll() is not None and self.respawner.handles(name) \
                    and name not in self.respawner.pending:
                del self.killed[name]
                self.respawner.died(name, self.watch.progress, counted=False)

    def _handle_failure(self) -> None:
        """A node that failed: restart it, let a realtime run go on without it, or stop the run."""
        w, procs = self.watch, self.procs
        bad = procs.failed(but=set(self.killed) | self.respawner.pending | set(w.died) | w.torn_down)
        if bad is None:
            return
        if self.respawner.handles(bad):
            self.respawner.died(bad, w.progress)
        elif self.options.mode == "realtime" and bad not in UNPACED:
            # Real time goes on without it: the others run on and report its edges missing.
            w.died[bad] = w.progress
            at = w.progress if w.progress is not None else float("nan")
            print(f"warning: {bad} died ({_death(procs.children[bad].returncode)}) at t = {at:.3f} s; the run goes "
                  f"on without it", file=sys.stderr, flush=True)
            self.timeline.event("died", bad, w.progress, exit_code=procs.children[bad].returncode)
        else:
            rc = procs.children[bad].returncode
            procs.stop()
            raise LaunchError(f"node {bad} died ({_death(rc)})" + self._reason(bad)
                              + f"; last lines of {procs.logs[bad]}:\n{procs.tail(bad)}")

    def _reason(self, name: str) -> str:
        """": <what the node's log or the disk says went wrong>", or nothing."""
        reason = self.procs.error_line(name) or _full_disk(self.out)
        return f": {reason}" if reason else ""

    def _follow_progress(self) -> bool:
        """Follow simulated time; True once the run is complete (a node that does not exit is
        stopped); raises when it has stalled."""
        w, sc, now = self.watch, self.sc, time.monotonic()
        progress = self._run_progress(set(self.killed) | set(w.died))
        self._note_lost()
        if progress is None:
            progress = w.progress  # not every agent has written yet: no news, not a change
        if self.events is not None and self.events.poll(self._event_time(progress)):
            w.changed_at = now
        complete = progress is not None and progress >= sc.duration_s - 1e-9
        if progress != w.progress:
            self._moved(progress)
        elif complete and now - w.changed_at > COMPLETE_EXIT_GRACE_S:
            self._stop_stuck()
            return True
        elif (self.events is not None and self.events.partitioned) or self.respawner.pending:
            w.changed_at = now  # a partition's pause is asked for, not a stall
        elif now - w.changed_at > self.options.stall_timeout_s:
            waiting = self._waiting()  # before the stop makes every node "gone"
            self.procs.stop()
            raise LaunchError(f"no progress for {self.options.stall_timeout_s:g} s; {waiting}; "
                              f"node logs are in {RunDir(self.out).logs}")
        elif now - w.changed_at > WAIT_REPORT_S and not w.said_waiting and not self.options.quiet and not complete:
            w.said_waiting = True
            print(f"warning: simulated time has not moved for {WAIT_REPORT_S:g} s: "
                  f"{self._waiting()}", file=sys.stderr, flush=True)
        return False

    def _event_time(self, progress: float | None) -> float | None:
        """Simulated time [s] the deployment's events follow: in realtime :func:`realtime_now_s`,
        in lockstep (or before the epoch is known) the progress."""
        if self.options.mode != "realtime" or not self.info.get("start_wall_ns"):
            return progress
        return realtime_now_s(self.info["start_wall_ns"], self.sc.duration_s)

    def _run_progress(self, but: set[str]) -> float | None:
        """Simulated time of the run: its slowest agent's here; a split run's machine without
        agents asks its watch (the run's progress as DDS says it)."""
        if not self.split:
            return _progress(self.out, self.sc, but)
        here = [f"agent_{a.agent_id}" for a in self.sc.agents if f"agent_{a.agent_id}" in self.procs.children]
        if not here:
            return _watch_progress(self.out, self.sc.duration_s)
        times = [t for n, t in _agent_times(self.out, self.sc).items() if n in here and n not in but]
        known = [t for t in times if t is not None]
        return min(known) if known and len(known) == len(times) else None

    def _waiting(self) -> str:
        """What the run waits for: this machine's nodes, and in a split run the others'."""
        parts = [_waiting_for(self.out, self.sc, self.procs, self.killed)]
        if self.pauses.stopped:
            parts.insert(0, f"stopped (SIGSTOP or a debugger): {', '.join(sorted(self.pauses.stopped))}")
        if self.split:
            parts.append(_elsewhere(self.out, self.sc, set(self.procs.children), self.options.record))
            # Said only of a run that never started here: a stranger's messages are refused in any run.
            refusing = [] if self.watch.progress else [
                n for n in self.procs.children if _refuses_unauthenticated(self.procs.logs.get(n))]
            if refusing:
                parts.insert(0, f"{', '.join(refusing)} refuse what the run's other nodes publish as not tagged "
                                f"with this run file's key: this machine's run file is not the run's")
        return "; ".join(p for p in parts if p)

    def _note_lost(self) -> None:
        """A split run: say once when nodes of other machines have left the graph before the run
        was over (for LOST_AFTER_S: at its end every node leaves, the slower a little later)."""
        if not self.split:
            return
        now, w = time.monotonic(), self.watch
        gone = set(read_graph(self.out).get("gone", ())) - set(self.procs.children)
        for name in gone:
            w.gone_since.setdefault(name, now)
        over = w.progress is not None and w.progress >= self.sc.duration_s - 1e-9
        new = sorted(n for n in gone - w.lost if now - w.gone_since[n] > LOST_AFTER_S and not over)
        if new:
            w.lost |= set(new)
            print(f"warning: {', '.join(new)} left the run's graph before its end: another machine's nodes (its "
                  f"launcher, or its link, is gone)", file=sys.stderr, flush=True)
            self.timeline.event("lost", ",".join(new), w.progress)

    def _moved(self, progress: float | None) -> None:
        w = self.watch
        w.progress, w.changed_at, w.said_waiting = progress, time.monotonic(), False
        self.timeline.moved(progress)
        wall = time.monotonic() - self.t0
        if w.first_moving is None and progress:
            w.first_moving = (wall, progress)
        if progress is not None:
            self.progress.update_to(progress)

    def _stop_stuck(self) -> None:
        """Every agent has finished; a node that does not exit is stopped, and named."""
        stuck = self.procs.running(but=UNPACED)
        if stuck:
            print(f"warning: the run is complete but {stuck} did not exit within "
                  f"{COMPLETE_EXIT_GRACE_S:g} s; stopping them", file=sys.stderr)
            self.procs.stop(stuck)
            # One that wrote its report had done its work and only its DDS teardown hung:
            # stopping it costs nothing recorded.
            self.watch.torn_down |= {n for n in stuck if self.procs.wrote_report(n)}

    # -- phase 4 -------------------------------------------------------------------------------
    def finish(self) -> LaunchSummary:
        """Let the recorder close the bag, check every exit, and measure the run."""
        procs, w = self.procs, self.watch
        wall = time.monotonic() - self.t0
        # The events node leaves after it has published every event and the recorder acknowledged them.
        procs.stop([n for n in HELPERS if n in procs.children])
        if self.split and self.options.mode == "realtime":
            self._note_clock()
        if RECORDER in procs.children:
            # It stops by itself once every publisher is gone and its queue is written.
            deadline = time.monotonic() + COMPLETE_EXIT_GRACE_S
            while time.monotonic() < deadline and procs.children[RECORDER].poll() is None and not self.interrupted:
                time.sleep(0.05)
        self.progress.close(complete=True)   # every agent has finished its steps
        w.torn_down |= _note_torn_down(procs.left_by_teardown_signal() - w.torn_down)
        bad = procs.failed(but=set(self.killed) | set(w.died) | w.torn_down)
        if bad:
            raise LaunchError(f"node {bad} exited with code {procs.children[bad].returncode}" + self._reason(bad)
                              + f"; last lines:\n{procs.tail(bad)}")
        res = LaunchSummary(False, self.lease.domain_id, wall, killed=dict(self.killed),
                            restarts=dict(self.respawner.restarts), died=dict(w.died))
        if w.first_moving is not None and wall > w.first_moving[0]:
            res.startup_s = w.first_moving[0]
            res.steady_real_time_factor = (self.sc.duration_s - w.first_moving[1]) / (wall - w.first_moving[0])
        if self.net is not None and self.dep is not None:
            procs.stop()
            self.net.stop_stages()
            res.network = _write_network(self.out, self.dep, self.net, self.timeline)
        return res

    # -- phase 5 -------------------------------------------------------------------------------
    def close(self) -> None:
        """Whatever happened: no node, host or lease outlives the run."""
        if hasattr(self, "progress"):
            self.progress.close()
        try:
            self.procs.close(timeouts=STOP_TIMEOUTS)
            self.timeline.write()
            if self.net is not None:
                self.net.destroy()
        finally:
            self.lease.release()


def launch(sc: Scenario, out: Path, options: RunOptions = RunOptions()) -> LaunchSummary:
    """Start the scenario's nodes as separate processes and wait until they finish.

    With a deployment, first makes its hosts (:class:`el_bringup.hosts.HostNetwork`), starts each
    node on its host, fires its events, writes DIR/network.json (per-link counters) and removes
    every namespace at the end, whatever happened. Raises :class:`LaunchError` when the run cannot
    start, a node dies (other than by an event), or simulated time stalls; SIGINT and SIGTERM of
    this process stop every node and return with ``interrupted``.
    """
    return Supervisor(sc, out, options).run()


def _write_network(out: Path, dep: Deployment, net: HostNetwork, timeline: _Timeline) -> dict:
    """DIR/network.json: the deployment, each host's link counters, the events."""
    doc: dict[str, Any] = {"deployment": dep.name, "source": dep.source, "subnet": net.subnet,
                           "discovery": dep.discovery,
           "discovery_server": net.discovery_server(), "hosts": net.counters(),
           "nodes": {n: h.name for h in dep.hosts for n in h.nodes}, "events": timeline.events,
           "links_carried_rtps": None}
    doc["links_carried_rtps"] = all(h["rtps"].get("sent_packets", 0) > 0 and h["rtps"].get("received_packets", 0) > 0
                                    for h in doc["hosts"].values())
    RunDir(out).network.write_text(json.dumps(doc, indent=1))
    return doc
