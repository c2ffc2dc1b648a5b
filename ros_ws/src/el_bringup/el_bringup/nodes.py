"""Which nodes a run has and the parameters of each, derived from the scenario."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from el_core.announcer import parse_request
from el_core.helper_config import BridgeConfig, EventsConfig, RecorderConfig, WatchConfig
from el_core.node_config import (
    ARM_MARKERS_PER_S,
    CLOCK_EVERY_STEPS,
    LOCKSTEP_WINDOW,
    AgentConfig,
    LeaderConfig,
    TopologyConfig,
)
from el_core.plant_config import PlantConfig
from el_core.scene import World
from el_experiment.run_dir import RunDir
from el_experiment.scenario import Scenario, team_joints_of, team_reach

RECORDER = "recorder"
LEADER = "leader"
TOPOLOGY = "topology_manager"
EVENTS = "events"
BRIDGE = "foxglove_bridge"
WATCH = "watch"
UNPACED = (RECORDER, EVENTS, BRIDGE, WATCH)
"""Nodes that take no steps: they end when the run does, not by reaching its duration."""
HELPERS = (EVENTS, BRIDGE, WATCH)
"""Nodes of the launcher's own, not of the scenario: stopped by it once the run is over."""
WATCH_WRITE_S = 0.25
"""How often the watch writes the run's progress and graph as it sees them [s]."""


@dataclass(frozen=True)
class NodeSpec:
    """One node process: its name (the launcher's), the Python module it runs, its ROS
    parameters, and its ROS node name when that is not ``name``."""

    name: str
    module: str
    params: dict
    ros_name: str = ""


def plant_names(sc: Scenario) -> list[str]:
    """The plant nodes of a run: one per agent whose plant is ``separate``."""
    return [f"plant_{a.agent_id}" for a in sc.agents if a.process == "separate"]


def node_names(sc: Scenario, record: bool) -> tuple[list[str], list[str]]:
    """(every node of a run, its agents): what a deployment must place."""
    agents = [f"agent_{i}" for i in sc.agent_ids]
    return ([RECORDER] if record else []) + [LEADER, TOPOLOGY] + plant_names(sc) + agents, agents


def events_spec(out: Path) -> NodeSpec:
    """The node that publishes DIR/events.jsonl on /el/events (deployed runs)."""
    run = RunDir(out)
    return NodeSpec(EVENTS, "el_recorder.events_node",
                    EventsConfig(events_path=str(run.events), report_path=str(run.report(EVENTS))).parameters())


def watch_spec(sc: Scenario, mode: str, out: Path, record: bool, local: list[str]) -> NodeSpec:
    """The launcher's watch (el_recorder.watch_node) in a run split over machines; named after the
    first of this machine's nodes, so that every machine's has a name of its own."""
    run = RunDir(out)
    return NodeSpec(WATCH, "el_recorder.watch_node", WatchConfig(
        mode=mode, recorded=record, run_nodes=tuple(node_names(sc, record)[0]), communication_period_s=sc.period_s,
        progress_path=str(run.watch_progress), graph_path=str(run.watch_graph),
        clock_path=str(run.watch_clock), write_period_s=WATCH_WRITE_S).parameters(),
        ros_name=f"watch_{local[0]}")


def bridge_spec(sc: Scenario, mode: str, out: Path, port: int, host: str = "127.0.0.1") -> NodeSpec:
    """The Foxglove bridge (``--foxglove``): serves the run on ws://HOST:PORT, its layout in
    DIR/foxglove-layout.json."""
    return NodeSpec(BRIDGE, "el_foxglove.bridge_node", BridgeConfig(
        host=host, port=port, mode=mode, agent_ids=tuple(sc.agent_ids),
        world_cell=World.for_reach(team_reach(sc)).cell, joints=sc.agents[0].model.dof,
        layout_path=str(RunDir(out).foxglove_layout), report_path=str(RunDir(out).report(BRIDGE))).parameters())


def node_specs(sc: Scenario, mode: str, out: Path, record: bool,
               arm_markers_per_s: float = ARM_MARKERS_PER_S, skeleton: bool = False,
               topology_requests: tuple[str, ...] = (), max_bagfile_size: int = 0) -> list[NodeSpec]:
    """Every node of the run with its parameters, the recorder first when ``record``;
    ``max_bagfile_size`` [bytes] splits the bag (0: one file)."""
    topo = sc.topology
    ids = sc.agent_ids
    run = RunDir(out)
    extra = 1 if record else 0
    scenario = str(Path(sc.source).resolve())
    specs = []
    if record:
        # First, so that its subscriptions exist when the others look for their subscribers.
        # A scenario changed by --set is recorded from the run's copy (written by the preparation).
        recorded = (str(run.scenario_copy), scenario) if sc.overrides else (scenario, "")
        specs.append(NodeSpec(RECORDER, "el_recorder.recorder_node", RecorderConfig(
            mode=mode, scenario=recorded[0], scenario_origin=recorded[1], duration_s=sc.duration_s,
            bag_dir=str(run.bag), agent_ids=tuple(ids), max_bagfile_size=int(max_bagfile_size),
            communication_period_s=sc.period_s, report_path=str(run.report(RECORDER))).parameters()))
    specs.append(NodeSpec(LEADER, "el_leader.leader_node", LeaderConfig(
        mode=mode, duration_s=sc.duration_s, period_s=sc.period_s, trajectory=sc.leader, agent_ids=tuple(ids),
        scenario=scenario, recorded=record,
        # Every agent listens to the leader: in lockstep its samples pace every step, and the
        # topology manager takes the time from them (tagged, as /clock cannot be).
        expected_subscribers=len(ids) + extra + (1 if mode == "lockstep" else 0), expected_clock_subscribers=extra,
        wait_for_recorder=record and mode == "lockstep", window=LOCKSTEP_WINDOW, clock_every_steps=CLOCK_EVERY_STEPS,
        report_path=str(run.report(LEADER)), start_path=str(run.leader_start),
        journal_path=str(run.journal(LEADER)), team_joints=team_joints_of(sc)).parameters()))
    # The topology manager announces this schedule; every agent checks each announcement against it.
    specs.append(NodeSpec(TOPOLOGY, "el_topology.topology_node", TopologyConfig(
        mode=mode, duration_s=sc.duration_s, period_s=sc.period_s, n_followers=len(ids), schedule=topo,
        requests=tuple(parse_request(r) for r in topology_requests), scenario=scenario, recorded=record,
        window=LOCKSTEP_WINDOW,
        expected_subscribers=len(ids) + extra, report_path=str(run.report(TOPOLOGY)),
        journal_path=str(run.journal(TOPOLOGY))).parameters()))
    # Arms side by side in the world frame (el_core.scene), each in a cell twice the largest reach.
    reach = team_reach(sc)
    team = team_joints_of(sc)
    for a in sc.agents:
        if a.process == "separate":
            # Before its agent: the agent waits for the plant's endpoints before its sample 0.
            name = f"plant_{a.agent_id}"
            specs.append(NodeSpec(name, "el_plant.plant_node", PlantConfig(
                agent=a, mode=mode, duration_s=sc.duration_s, period_s=sc.period_s, substeps=sc.substeps,
                scenario=scenario, recorded=record, journal_path=str(run.journal(name)), expected_subscribers=1 + extra,
                report_path=str(run.report(name))).parameters()))
    for a in sc.agents:
        i = a.agent_id
        # Realtime: every possible in-neighbour reads the agent from before t = 0 (lockstep:
        # the neighbours follow the topology and are not waited for).
        listeners = {kind: (sum(1 for k in ids if i in topo.possible_in_neighbours(kind, k)) if mode == "realtime"
                            else 0) for kind in ("sensing", "estimate")}
        config = AgentConfig(
            agent=a, mode=mode, duration_s=sc.duration_s, period_s=sc.period_s, substeps=sc.substeps,
            controller=sc.controller, observer=sc.observer, n_followers=len(ids), schedule=topo,
            scenario=scenario, recorded=record, window=LOCKSTEP_WINDOW, world_reach=reach, delay=sc.delay,
            expected_arm_subscribers=extra, arm_markers_per_s=float(arm_markers_per_s), skeleton=skeleton,
            # Before sample 0: the readers that read every sample (the leader, for the lockstep
            # pace of an unrecorded run and the realtime start barrier; the recorder), and in
            # realtime the neighbours. Lockstep neighbours subscribe as the topology says and get
            # what they missed from the history.
            expected_state_subscribers=listeners["sensing"] + (0 if record and mode == "lockstep" else 1) + extra,
            expected_estimate_subscribers=listeners["estimate"] + extra, team_joints=team,
            report_path=str(run.report(f"agent_{i}")), samples_path=str(run.agent_samples(i)),
            journal_path=str(run.journal(f"agent_{i}")), progress_path=str(run.progress(f"agent_{i}")), law=sc.law)
        specs.append(NodeSpec(f"agent_{i}", "el_agent.agent_node", config.parameters()))
    return specs
