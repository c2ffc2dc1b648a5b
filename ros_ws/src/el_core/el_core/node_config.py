"""The nodes' configurations without ROS: every parameter a node declares, once, with its
default, description and range, and the typed configuration built from their values.

A node declares each :class:`ParamSpec` of its table (``el_msgs_shim.params.declare_all``) and
hands the values to ``from_parameters``; the launcher builds the same configuration from the
scenario and writes ``parameters()`` to the node's params file. So a parameter's name is written
here and nowhere else, and what a node runs with is a plain dataclass a test can build.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

from el_core.announcer import Request, parse_request
from el_core.control_laws import LawChoice
from el_core.controller import ControllerGains
from el_core.delay import NO_DELAY, LinkDelay
from el_core.follower import AgentSpec
from el_core.graphs import TopologySchedule, format_graph, schedule_from_parameters
from el_core.models import EulerLagrangeModel, ModelError, TwoLinkArm
from el_core.models.two_link import TWO_LINK_JOINTS
from el_core.models.urdf import Perturbation, UrdfModel, UrdfSpec, build_model
from el_core.observer import ObserverGains
from el_core.outside_plant import PROCESSES
from el_core.params import MAX_SUBSTEPS, NS_PER_S, RANGES
from el_core.plant import SinusoidalDisturbance
from el_core.trajectories import Sinusoid, SumOfSinusoids

LAW_PREFIX = "law."
"""A plugin law's parameters are the agent's parameters law.NAME (el_core.control_laws)."""
LOCKSTEP_WINDOW = 20
"""Lockstep: steps the leader may run ahead of the slowest agent."""
ARM_MARKERS_PER_S = 30.0
"""MarkerArrays of each arm per simulated second, by default: smooth in a viewer, a few % more messages."""
ARM_KEYS = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2")
CLOCK_EVERY_STEPS = 10
"""Lockstep: the leader publishes /clock at every this many steps and at the last. Its readers
(the topology manager, the recorder, a user's use_sim_time node) need simulated time, not each
step of it, and each /clock costs a delivery to each of them."""
LIVE_GAINS = ("mu", "eta", "beta", "epsilon", "omega1", "omega2")
MAX_COUNT = 100_000


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: its name, typed default and description; a range either as ``low`` /
    ``high`` or as the shared ``el_core.params.RANGES[range_key]`` (then the description and unit
    are the range's, and a list has ``length`` entries); ``live``: settable while the node runs."""

    name: str
    default: Any
    description: str = ""
    low: float | None = None
    high: float | None = None
    range_key: str | None = None
    length: int | None = None
    live: bool = False


def _ranged(name: str, default: Any, key: str | None = None, length: int | None = None,
            live: bool = False) -> ParamSpec:
    return ParamSpec(name, default, range_key=key or name, length=length, live=live)


def _path(name: str, description: str) -> ParamSpec:
    return ParamSpec(name, "", description)


def _common(mode: str, start: str = "take it from /el/start") -> tuple[ParamSpec, ...]:
    """What every node of a run declares; ``mode`` and ``start`` say what the modes mean to it."""
    return (ParamSpec("scenario", "", "Scenario file the launcher built these parameters from (information only)"),
            ParamSpec("mode", "lockstep", mode),
            _ranged("duration_s", 40.0),
            _ranged("communication_period_s", 1e-3),
            ParamSpec("start_wall_ns", 0, f"Realtime: wall-clock epoch [ns] of t = 0; 0 = {start}"),
            ParamSpec("recorded", False, "The run is recorded: at its end the node leaves only once the recorder "
                      "has its last messages (a recorder being started again is waited for)"))


def _journal(description: str) -> ParamSpec:
    return _path("journal_path", description)

TEAM_JOINTS = ParamSpec(
    "team_joint_names", [""], "The joints' names in the messages of node 0 (the leader), 1, 2, ..., one "
    "comma-separated string each ([''] : the two-link arm's joint1,joint2 for all)")


def team_joints_parameter(team: Sequence[Sequence[str]]) -> list[str]:
    """TEAM_JOINTS' value of ``team`` (the leader's joint names, then agent 1's, 2's, ...)."""
    return [",".join(names) for names in team] or [""]


def team_joints_from(value: Sequence[str]) -> tuple[tuple[str, ...], ...]:
    """The inverse of :func:`team_joints_parameter` (() for the default)."""
    return tuple(tuple(text.split(",")) for text in value if text)


def joints_of(team: Sequence[tuple[str, ...]], node: int) -> tuple[str, ...]:
    """The joint names of node ``node``'s messages (0: the leader) in a run of ``team``."""
    return team[node] if team else TWO_LINK_JOINTS


SCHEDULE_PARAMETERS = (
    ParamSpec("n_followers", 5, "Number of followers in the network", 1, MAX_COUNT),
    ParamSpec("sensing_graphs", ["0->1:1.0"], "G_A,j as 'j->i:weight ...', one string per graph"),
    ParamSpec("estimate_graphs", ["0->1:1.0"], "G_B,j as 'j->i:weight ...', one string per graph"),
    _ranged("switch_period_s", 1.0, "switching.period_s"),
    ParamSpec("switch_order", [1], "sigma's cycle of graph indices (1-based)"),
    _ranged("switch_start_s", 0.0, "switching.start_s"),
    ParamSpec("outages", [""], "'estimate|sensing start_s end_s' per outage"),
)

MODEL_PARAMETERS = (
    ParamSpec("model", "two_link", "The simulated plant: two_link (the arm.* parameters, Table I) or urdf (the "
              "model.* parameters, through pinocchio)"),
    *(_ranged(f"arm.{k}", 0.1, "arm") for k in ARM_KEYS),
    _ranged("gravity", 9.81),
    _path("model.urdf", "URDF file of the plant (model urdf), absolute"),
    ParamSpec("model.robot", "", "The shipped robot that URDF is, if any (information only)"),
    ParamSpec("model.locked_joints", [""], "URDF joints held at zero (a hand's fingers)"),
    ParamSpec("model.armature", [0.0], "Reflected rotor inertia added to M's diagonal [kg m^2], one entry per "
              "joint or one for all"),
    ParamSpec("model.payload_kg", 0.0, "Point mass at the tool that the controller is not told of [kg]", 0.0, 1e4),
    ParamSpec("model.payload_xyz", [0.0, 0.0, 0.0], "Where the payload sits in the tool frame [m]"),
    ParamSpec("model.link_mass_scale", 1.0, "Factor on every link's mass and inertia the controller is not told "
              "of [-]", 1e-6, 1e3),
    ParamSpec("model.viscous", [0.0], "Joint viscous friction per joint [N m s/rad] ([0.0]: none)"),
    ParamSpec("model.coulomb", [0.0], "Joint Coulomb friction per joint [N m] ([0.0]: none)"),
)


def model_parameters(model: EulerLagrangeModel) -> dict[str, Any]:
    """The values of MODEL_PARAMETERS that build ``model`` again (the other kind's at their defaults)."""
    defaults = {p.name: p.default for p in MODEL_PARAMETERS}
    if isinstance(model, TwoLinkArm):
        return {**defaults, "model": "two_link", **{f"arm.{k}": float(getattr(model, k)) for k in ARM_KEYS},
                "gravity": model.g}
    if not isinstance(model, UrdfModel):
        raise ModelError(f"{model!r} cannot be described by a node's parameters")
    spec, pert = model.spec, model.spec.perturbation
    return {**defaults, "model": "urdf", "gravity": spec.gravity, "model.urdf": spec.urdf, "model.robot": spec.robot,
            "model.locked_joints": list(spec.locked_joints) or [""], "model.payload_kg": pert.payload_kg,
            "model.armature": [float(x) for x in spec.armature] or [0.0],
            "model.payload_xyz": [float(x) for x in pert.payload_xyz],
            "model.link_mass_scale": pert.link_mass_scale,
            "model.viscous": [float(x) for x in pert.viscous] or [0.0],
            "model.coulomb": [float(x) for x in pert.coulomb] or [0.0]}


def model_from(v: Mapping[str, Any]) -> EulerLagrangeModel:
    """The model of MODEL_PARAMETERS' values; ModelError naming what is wrong."""
    if v["model"] == "two_link":
        return TwoLinkArm.from_mapping({k: v[f"arm.{k}"] for k in ARM_KEYS}, g=v["gravity"])
    if v["model"] != "urdf":
        raise ModelError(f"parameter model: {v['model']!r} is neither two_link nor urdf")
    friction = {name: tuple(v[f"model.{name}"]) if any(v[f"model.{name}"]) else () for name in ("viscous", "coulomb")}
    xyz = tuple(float(x) for x in v["model.payload_xyz"])
    if len(xyz) != 3:
        raise ModelError(f"parameter model.payload_xyz: must have 3 entries, got {len(xyz)}")
    pert = Perturbation(v["model.payload_kg"], xyz, v["model.link_mass_scale"],
                        friction["viscous"], friction["coulomb"])
    armature = tuple(float(x) for x in v["model.armature"])
    return build_model(UrdfSpec(v["model.urdf"], tuple(n for n in v["model.locked_joints"] if n), pert,
                                v["gravity"], v["model.robot"], () if armature == (0.0,) else armature))


def _joint_vectors(v: Mapping[str, Any], p: int, names: Sequence[str]) -> dict[str, tuple[float, ...]]:
    out = {}
    for name in names:
        if len(v[name]) != p:
            raise ModelError(f"parameter {name}: must have {p} entries (one per joint of the model), "
                             f"got {len(v[name])}")
        out[name] = tuple(float(x) for x in v[name])
    return out


def _effort_limit(v: Mapping[str, Any], p: int) -> tuple[float, ...] | None:
    """The effort_limit parameter's ratings [N m], None for its [0.0]; ModelError when malformed."""
    if [float(x) for x in v["effort_limit"]] == [0.0]:
        return None
    limit = _joint_vectors(v, p, ("effort_limit",))["effort_limit"]
    if not all(math.isfinite(x) and x > 0 for x in limit):
        raise ModelError(f"parameter effort_limit: every rating must be positive and finite, got {list(limit)}")
    return limit


AGENT_PARAMETERS = (
    *_common("lockstep (deterministic, paced by the leader) or realtime (wall clock)"),
    *SCHEDULE_PARAMETERS,
    TEAM_JOINTS,
    ParamSpec("agent_id", 1, "This follower's id i (>= 1)", 1, MAX_COUNT),
    ParamSpec("substeps", 10, "Physics steps per period (physics step = h / substeps)", 1, MAX_SUBSTEPS),
    # The gains are live: `ros2 param set` changes them from the next step on.
    _ranged("mu", 1.5, live=True), _ranged("eta", 16.0, live=True), _ranged("beta", 25.0, live=True),
    ParamSpec("epsilon", 0.0, "Continuous-law epsilon; 0 selects the sign law eq. (15) eq:claw_track_sign",
              0.0, RANGES["epsilon"].high, live=True),
    _ranged("omega1", 1.0, live=True), _ranged("omega2", 5.0, live=True),
    *MODEL_PARAMETERS,
    # One entry per joint; from_parameters checks that every vector has the model's p.
    *(_ranged(name, [0.0, 0.0]) for name in ("q0", "dq0", "r_hat0", "v_hat0")),
    *(_ranged(f"disturbance.{name}", [0.0, 0.0]) for name in ("amplitude", "frequency", "phase")),
    ParamSpec("effort_limit", [0.0], "Each actuator's rating [N m], one per joint: the applied torque saturates "
              "there, and the commanded goes out on /el/agent_<i>/commanded ([0.0]: no limit)"),
    ParamSpec("controller_type", "", "A plugin control law (el_core.control_laws; its parameters are law.NAME); "
              "'' : the paper's, sign or continuous as epsilon says"),
    ParamSpec("plant_engine", "model", "What integrates a URDF arm: model (pinocchio's tree, compiled) or mujoco"),
    ParamSpec("plant_process", "node", "Where the arm is integrated: node (here), separate (a plant node of the "
              "run) or external (a plant someone else started), on /el/agent_<i>/joint_states and "
              "/el/agent_<i>/effort_controller/commands"),
    ParamSpec("control_steps", 1, "Physics steps per control period, over which the torque is held (1: a fresh "
              "torque at every physics step)", 1, MAX_SUBSTEPS),
    ParamSpec("expected_state_subscribers", 0, "Subscribers the state topic must have before the agent starts",
              0, MAX_COUNT),
    ParamSpec("expected_estimate_subscribers", 0, "Subscribers the estimate topic must have before the agent "
              "starts", 0, MAX_COUNT),
    ParamSpec("expected_arm_subscribers", 0, "Subscribers the arm topic must have before the agent starts",
              0, MAX_COUNT),
    ParamSpec("arm_markers_per_s", ARM_MARKERS_PER_S, "MarkerArray of the arm per simulated second on "
              "/el/agent_<i>/arm (0: none)", 0.0, 1e4),
    ParamSpec("world_reach", 1.0, "The team's largest arm reach [m]: the arms stand side by side in the world "
              "frame, agent i's base at x = 2.2 (i - 1) world_reach (el_core.scene)", 1e-6, 1e6),
    ParamSpec("window", LOCKSTEP_WINDOW, "Lockstep: steps the leader may run ahead of the slowest agent (a sample "
              "further ahead than this, the recorder's progress cadence and 2 is refused)", 1, 10000),
    ParamSpec("stale_periods", 5, "Realtime: data older than this many periods is a missing edge", 1, MAX_COUNT),
    ParamSpec("delay_steps", 0, "Lockstep: step k uses every received sample of step k - delay_steps (el_core.delay)",
              0, 100),
    ParamSpec("delay_compensation", False, "Extrapolate each received sample to this agent's time with its own "
              "velocity (el_core.delay)"),
    _path("report_path", "File to write the final counts and timing to (JSON)"),
    _path("samples_path", "File to write every sample this agent sent to (.npz), at its end"),
    _journal("File to append every sample to before it goes out (a restarted agent resumes from it)"),
    _path("progress_path", "File to rewrite with the simulated time reached [s]"),
    ParamSpec("skeleton", False, "Benchmark only: compute nothing, resend the same sample each step (the "
              "middleware's limit for the project's message pattern)"),
)


def schedule_parameters(schedule: TopologySchedule, n_followers: int) -> dict[str, Any]:
    """The values of SCHEDULE_PARAMETERS for ``schedule`` (graphs as :func:`format_graph` text)."""
    return dict(n_followers=n_followers, sensing_graphs=[format_graph(g) for g in schedule.sensing],
                estimate_graphs=[format_graph(g) for g in schedule.estimate],
                switch_period_s=schedule.period_ns / NS_PER_S, switch_order=list(schedule.order),
                switch_start_s=schedule.start_ns / NS_PER_S,
                outages=[f"{o.family} {o.start_ns / NS_PER_S!r} {o.end_ns / NS_PER_S!r}"
                         for o in schedule.outages] or [""])


def schedule_from(values: Mapping[str, Any]) -> TopologySchedule:
    """The schedule of SCHEDULE_PARAMETERS' values; raises ``TopologyError`` naming what is wrong."""
    return schedule_from_parameters(values["n_followers"], values["sensing_graphs"], values["estimate_graphs"],
                                    values["switch_period_s"], values["switch_order"], values["switch_start_s"],
                                    values["outages"])


def law_values_of(change: Mapping[str, Any]) -> dict[str, float]:
    """The plugin-law values of a gain change as recorded (its ``law.NAME`` keys), by the law's own names."""
    return {key[len(LAW_PREFIX):]: float(v) for key, v in change.items() if key.startswith(LAW_PREFIX)}


def gains_from(values: Mapping[str, Any]) -> tuple[ControllerGains, ObserverGains]:
    """The controller's and observer's gains of the LIVE_GAINS values (epsilon 0: the sign law)."""
    controller = ControllerGains(values["mu"], values["eta"], values["beta"], values["epsilon"] or None)
    return controller, ObserverGains(values["omega1"], values["omega2"])


def live_gains_reason(values: Mapping[str, Any]) -> str | None:
    """Why these gains cannot be used (the loader's ranges; epsilon 0 means the sign law), or None."""
    for name in LIVE_GAINS:
        x = values[name]
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            return f"{name} must be a number, got {x!r}"
        if name == "epsilon" and x == 0:
            continue
        why = RANGES[name].reason(float(x))
        if why is not None:
            return f"{name}: {why}"
    return None


class _Timed:
    """The period and the number of steps of a node's run, from its seconds (computed once: the
    nodes read them at every step)."""

    period_s: float
    duration_s: float

    @cached_property
    def period_ns(self) -> int:
        return round(self.period_s * NS_PER_S)

    @cached_property
    def steps(self) -> int:
        """Steps of the run: samples 0..steps."""
        return round(self.duration_s * NS_PER_S) // self.period_ns


@dataclass(frozen=True)
class AgentConfig(_Timed):
    """Everything agent i runs with (AGENT_PARAMETERS, typed). Times in seconds unless ``_ns``."""

    agent: AgentSpec
    mode: str
    duration_s: float
    period_s: float
    substeps: int
    controller: ControllerGains
    observer: ObserverGains
    n_followers: int
    schedule: TopologySchedule
    scenario: str = ""
    start_wall_ns: int = 0
    recorded: bool = False
    expected_state_subscribers: int = 0
    expected_estimate_subscribers: int = 0
    expected_arm_subscribers: int = 0
    arm_markers_per_s: float = ARM_MARKERS_PER_S
    world_reach: float = 1.0
    window: int = LOCKSTEP_WINDOW
    stale_periods: int = 5
    report_path: str = ""
    samples_path: str = ""
    journal_path: str = ""
    progress_path: str = ""
    skeleton: bool = False
    delay: LinkDelay = NO_DELAY
    team_joints: tuple[tuple[str, ...], ...] = ()
    law: LawChoice | None = None

    @classmethod
    def from_parameters(cls, v: Mapping[str, Any]) -> AgentConfig:
        """From the values of AGENT_PARAMETERS (each already in its range)."""
        controller, observer = gains_from(v)
        model = model_from(v)
        if v["plant_process"] not in PROCESSES:
            raise ModelError(f"parameter plant_process: one of {', '.join(PROCESSES)}, got {v['plant_process']!r}")
        x = _joint_vectors(v, model.dof, ("q0", "dq0", "r_hat0", "v_hat0", "disturbance.amplitude",
                                          "disturbance.frequency", "disturbance.phase"))
        agent = AgentSpec(
            agent_id=v["agent_id"], model=model, q0=x["q0"], dq0=x["dq0"], r_hat0=x["r_hat0"], v_hat0=x["v_hat0"],
            disturbance=SinusoidalDisturbance(x["disturbance.amplitude"], x["disturbance.frequency"],
                                              x["disturbance.phase"]),
            effort_limit=_effort_limit(v, model.dof), engine=v["plant_engine"], control_steps=v["control_steps"],
            process=v["plant_process"])
        return cls(
            agent=agent, mode=v["mode"], duration_s=v["duration_s"], period_s=v["communication_period_s"],
            substeps=v["substeps"], controller=controller, observer=observer,
            n_followers=v["n_followers"], schedule=schedule_from(v), scenario=v["scenario"],
            start_wall_ns=v["start_wall_ns"], recorded=v["recorded"],
            expected_state_subscribers=v["expected_state_subscribers"],
            expected_estimate_subscribers=v["expected_estimate_subscribers"],
            expected_arm_subscribers=v["expected_arm_subscribers"], arm_markers_per_s=v["arm_markers_per_s"],
            world_reach=v["world_reach"], window=v["window"], stale_periods=v["stale_periods"],
            delay=LinkDelay(v["delay_steps"], v["delay_compensation"]), report_path=v["report_path"],
            samples_path=v["samples_path"], journal_path=v["journal_path"], progress_path=v["progress_path"],
            skeleton=v["skeleton"], team_joints=team_joints_from(v["team_joint_names"]),
            law=LawChoice(v["controller_type"]) if v["controller_type"] else None)

    @property
    def arm_every(self) -> int:
        """Markers and errors are published every this many samples (0: never)."""
        rate = self.arm_markers_per_s
        return max(1, round(1.0 / (rate * self.period_s))) if rate > 0 else 0

    def parameters(self) -> dict[str, Any]:
        """The values of AGENT_PARAMETERS that give this configuration (a node's params file)."""
        a, c, o, d = self.agent, self.controller, self.observer, self.agent.disturbance
        return dict(
            scenario=self.scenario, mode=self.mode, duration_s=self.duration_s, communication_period_s=self.period_s,
            start_wall_ns=self.start_wall_ns, recorded=self.recorded,
            **schedule_parameters(self.schedule, self.n_followers),
            agent_id=a.agent_id, substeps=self.substeps, mu=c.mu, eta=c.eta, beta=c.beta,
            epsilon=c.epsilon or 0.0, omega1=o.omega1, omega2=o.omega2,
            **model_parameters(a.model),
            q0=list(a.q0), dq0=list(a.dq0), r_hat0=list(a.r_hat0), v_hat0=list(a.v_hat0),
            **{"disturbance.amplitude": list(d.amplitude), "disturbance.frequency": list(d.frequency),
               "disturbance.phase": list(d.phase)},
            effort_limit=list(a.effort_limit) if a.effort_limit is not None else [0.0], plant_engine=a.engine,
            control_steps=a.control_steps, plant_process=a.process,
            expected_state_subscribers=self.expected_state_subscribers,
            expected_estimate_subscribers=self.expected_estimate_subscribers,
            expected_arm_subscribers=self.expected_arm_subscribers,
            arm_markers_per_s=float(self.arm_markers_per_s), world_reach=float(self.world_reach), window=self.window,
            stale_periods=self.stale_periods, delay_steps=self.delay.steps,
            delay_compensation=self.delay.compensate, report_path=self.report_path, samples_path=self.samples_path,
            journal_path=self.journal_path, progress_path=self.progress_path, skeleton=self.skeleton,
            team_joint_names=team_joints_parameter(self.team_joints),
            controller_type=self.law.type if self.law else "",
            **({f"{LAW_PREFIX}{k}": v for k, v in self.law.values} if self.law else {}))


LEADER_PARAMETERS = (
    *_common("lockstep (paces simulated time) or realtime (wall clock)",
             "choose it once every agent is matched and announce it on /el/start"),
    ParamSpec("trajectory.offset", [0.0, 0.0], "Constant part of q0 per joint [rad]"),
    ParamSpec("trajectory.amplitude", [0.0], "Sinusoid amplitudes [rad]"),
    ParamSpec("trajectory.frequency", [0.0], "Sinusoid frequencies [rad/s]"),
    ParamSpec("trajectory.phase", [0.0], "Sinusoid phases [rad]"),
    ParamSpec("trajectory.joint", [0], "Joint index (0-based) of each sinusoid"),
    ParamSpec("agent_ids", [1], "Followers whose progress paces lockstep"),
    TEAM_JOINTS,
    ParamSpec("expected_subscribers", 0, "Subscribers the leader topic must have before start", 0, MAX_COUNT),
    ParamSpec("window", LOCKSTEP_WINDOW, "Lockstep: steps the leader may run ahead of the slowest agent", 1, 10000),
    ParamSpec("wait_for_recorder", False, "Lockstep: pace on the recorder's progress (which covers every agent's "
              "samples) instead of the agents', so that nothing is published faster than it is written"),
    ParamSpec("expected_clock_subscribers", 0, "Lockstep: subscribers /clock must have before start", 0, MAX_COUNT),
    ParamSpec("clock_every_steps", CLOCK_EVERY_STEPS, "Lockstep: /clock at every this many steps and at the last "
              "one", 1, MAX_COUNT),
    ParamSpec("start_margin_s", 0.5, "Realtime: delay from the barrier to t = 0 [s]", 0.0, 60.0),
    _path("start_path", "Realtime: file to write the wall-clock epoch of t = 0 to [ns], once it is chosen"),
    _path("report_path", "File to write the final counts to (JSON)"),
    _journal("File of the steps sent (8 bytes each); a leader started again resumes from it"),
)


def trajectory_parameters(tr: SumOfSinusoids) -> dict[str, Any]:
    """The leader's trajectory as flat arrays: sinusoid s moves joint ``trajectory.joint[s]``."""
    amps: list[float] = []
    freqs: list[float] = []
    phases: list[float] = []
    joints: list[int] = []
    for j, comps in enumerate(tr.components):
        for c in comps:
            amps.append(c.amplitude)
            freqs.append(c.frequency)
            phases.append(c.phase)
            joints.append(j)
    return {"trajectory.offset": list(tr.offset), "trajectory.amplitude": amps or [0.0],
            "trajectory.frequency": freqs or [0.0], "trajectory.phase": phases or [0.0],
            "trajectory.joint": joints or [0]}


def trajectory_from(v: Mapping[str, Any]) -> SumOfSinusoids:
    """The inverse of :func:`trajectory_parameters`."""
    comps: list[list[Sinusoid]] = [[] for _ in v["trajectory.offset"]]
    for a, w, p, j in zip(v["trajectory.amplitude"], v["trajectory.frequency"], v["trajectory.phase"],
                          v["trajectory.joint"]):
        comps[int(j)].append(Sinusoid(a, w, p))
    return SumOfSinusoids(tuple(v["trajectory.offset"]), tuple(tuple(c) for c in comps))


@dataclass(frozen=True)
class LeaderConfig(_Timed):
    """What the leader runs with (LEADER_PARAMETERS, typed)."""

    mode: str
    duration_s: float
    period_s: float
    trajectory: SumOfSinusoids
    agent_ids: tuple[int, ...]
    scenario: str = ""
    start_wall_ns: int = 0
    recorded: bool = False
    expected_subscribers: int = 0
    window: int = LOCKSTEP_WINDOW
    wait_for_recorder: bool = False
    expected_clock_subscribers: int = 0
    clock_every_steps: int = CLOCK_EVERY_STEPS
    start_margin_s: float = 0.5
    start_path: str = ""
    report_path: str = ""
    journal_path: str = ""
    team_joints: tuple[tuple[str, ...], ...] = ()

    @classmethod
    def from_parameters(cls, v: Mapping[str, Any]) -> LeaderConfig:
        return cls(mode=v["mode"], duration_s=v["duration_s"], period_s=v["communication_period_s"],
                   trajectory=trajectory_from(v), agent_ids=tuple(v["agent_ids"]), scenario=v["scenario"],
                   start_wall_ns=v["start_wall_ns"], recorded=v["recorded"],
                   expected_subscribers=v["expected_subscribers"],
                   window=v["window"], wait_for_recorder=v["wait_for_recorder"],
                   expected_clock_subscribers=v["expected_clock_subscribers"],
                   clock_every_steps=v["clock_every_steps"], start_margin_s=v["start_margin_s"],
                   start_path=v["start_path"], report_path=v["report_path"], journal_path=v["journal_path"],
                   team_joints=team_joints_from(v["team_joint_names"]))

    def parameters(self) -> dict[str, Any]:
        return dict(scenario=self.scenario, mode=self.mode, duration_s=self.duration_s,
                    communication_period_s=self.period_s, start_wall_ns=self.start_wall_ns, recorded=self.recorded,
                    start_path=self.start_path, **trajectory_parameters(self.trajectory),
                    agent_ids=list(self.agent_ids),
                    expected_subscribers=self.expected_subscribers, window=self.window,
                    wait_for_recorder=self.wait_for_recorder,
                    expected_clock_subscribers=self.expected_clock_subscribers,
                    clock_every_steps=self.clock_every_steps, start_margin_s=self.start_margin_s,
                    report_path=self.report_path, journal_path=self.journal_path,
                    team_joint_names=team_joints_parameter(self.team_joints))


TOPOLOGY_PARAMETERS = _common("lockstep (follows /clock) or realtime (wall clock)") + SCHEDULE_PARAMETERS + (
    ParamSpec("window", LOCKSTEP_WINDOW, "Lockstep: steps the leader may run ahead of the slowest agent", 1, 10000),
    ParamSpec("requests", [""], "Operator requests to replay, 't_s outage sensing|estimate on|off', 't_s hold "
              "on|off' or 't_s switch J' (the effect times an earlier run recorded)"),
    ParamSpec("expected_subscribers", 0, "Subscribers /el/topology must have first", 0, MAX_COUNT),
    _path("report_path", "File to write the final counts to (JSON)"),
    _journal("File of the requests taken and the horizon announced; a manager started again reads it and "
             "announces the same run"),
)


@dataclass(frozen=True)
class TopologyConfig:
    """What the topology manager runs with (TOPOLOGY_PARAMETERS, typed)."""

    mode: str
    duration_s: float
    period_s: float
    n_followers: int
    schedule: TopologySchedule
    requests: tuple[Request, ...] = ()
    scenario: str = ""
    start_wall_ns: int = 0
    recorded: bool = False
    window: int = LOCKSTEP_WINDOW
    expected_subscribers: int = 0
    report_path: str = ""
    journal_path: str = ""

    @classmethod
    def from_parameters(cls, v: Mapping[str, Any]) -> TopologyConfig:
        """Raises ``TopologyError`` or ``RequestRefused`` naming a schedule or request that is wrong."""
        return cls(mode=v["mode"], duration_s=v["duration_s"], period_s=v["communication_period_s"],
                   n_followers=v["n_followers"], schedule=schedule_from(v),
                   requests=tuple(parse_request(t) for t in v["requests"] if t.strip()), scenario=v["scenario"],
                   start_wall_ns=v["start_wall_ns"], recorded=v["recorded"], window=v["window"],
                   expected_subscribers=v["expected_subscribers"], report_path=v["report_path"],
                   journal_path=v["journal_path"])

    def parameters(self) -> dict[str, Any]:
        return dict(scenario=self.scenario, mode=self.mode, duration_s=self.duration_s,
                    communication_period_s=self.period_s, start_wall_ns=self.start_wall_ns, recorded=self.recorded,
                    **schedule_parameters(self.schedule, self.n_followers), window=self.window,
                    requests=[r.text() for r in self.requests] or [""],
                    expected_subscribers=self.expected_subscribers, report_path=self.report_path,
                    journal_path=self.journal_path)
