"""How a run is asked for (RunOptions) and what its launcher reports (LaunchSummary)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from el_experiment.deployment import Deployment
from el_msgs_shim.conventions import ARM_MARKERS_PER_S

MODES = ("lockstep", "realtime")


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
        (:mod:`el_bringup.supervision.forkserver`); False starts each with its own interpreter, as a node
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
