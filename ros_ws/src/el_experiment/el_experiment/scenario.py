"""Scenario files: one YAML file holds a whole experiment, checked before anything runs.

See scenarios/paper.yaml for the format; docs/user-guide.md documents every field. Every error names
the file, the field (as a dotted path) and the reason, and is a :class:`ScenarioError`.
"""
from __future__ import annotations

import random
import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from el_core.control_laws import LawChoice
from el_core.controller import ControllerGains
from el_core.delay import NO_DELAY, NO_LOSS, LinkDelay, LinkLoss
from el_core.follower import AgentSpec
from el_core.graphs import Digraph, Edge, Outage, TopologyError, TopologySchedule
from el_core.models import GRAVITY, EulerLagrangeModel, ModelError, TwoLinkArm, leader_joint_names
from el_core.models.robots import ROBOT_ARMATURE, robot
from el_core.models.two_link import TWO_LINK_JOINTS
from el_core.models.urdf import Perturbation, UrdfSpec, build_model
from el_core.observer import ObserverGains
from el_core.params import MAX_AGENTS, MAX_SAMPLES, MAX_SCENARIO_BYTES, MAX_SUBSTEPS, NS_PER_S, RANGES
from el_core.plant import SinusoidalDisturbance
from el_core.trajectories import Sinusoid, SumOfSinusoids, constant_pose, paper_family
from el_experiment.fields import Fields, FileError
from el_experiment.law_fields import check_law_models, parse_controller
from el_experiment.loss_fields import parse_loss
from el_experiment.plant_fields import TEAM_PLANT, control_steps, parse_effort_limit, parse_plant, with_plant
from el_experiment.yamlfile import parse_yaml, read_text


class ScenarioError(FileError):
    """A scenario file is malformed; the message names the file, the field and the reason."""


@dataclass(frozen=True)
class Scenario:
    """A whole experiment. Times in integer nanoseconds where exactness matters."""

    name: str
    source: str
    duration_ns: int
    period_ns: int
    substeps: int
    controller: ControllerGains
    observer: ObserverGains
    leader: SumOfSinusoids
    leader_spec: dict
    agents: tuple[AgentSpec, ...]
    topology: TopologySchedule
    expect_claims: tuple[int, ...]
    baseline: str | None
    raw: dict
    defined_duration_ns: int   # the file's duration_s: a run cut by with_duration keeps it
    delay: LinkDelay = NO_DELAY
    overrides: tuple[str, ...] = ()   # the --set PATH=VALUE applied to the file (el_experiment.overrides)
    law: LawChoice | None = None      # a plugin law (el_core.control_laws); None: the paper's, by controller
    # A diagnostic of reference runs: every estimate is the leader's exact state at each sample.
    observer_bypass: bool = False
    loss: LinkLoss = NO_LOSS          # loss emulated in the reference run (el_core.delay)

    @property
    def defined_duration_s(self) -> float:
        """The duration the scenario file defines [s]; the claims' windows are placed in it."""
        return self.defined_duration_ns / NS_PER_S

    @property
    def period_s(self) -> float:
        return self.period_ns / NS_PER_S

    @property
    def physics_step_s(self) -> float:
        return self.period_s / self.substeps

    @property
    def duration_s(self) -> float:
        return self.duration_ns / NS_PER_S

    @property
    def n_steps(self) -> int:
        """Number of communication periods in the run."""
        return self.duration_ns // self.period_ns

    @property
    def agent_ids(self) -> tuple[int, ...]:
        return tuple(a.agent_id for a in self.agents)

    def agent(self, agent_id: int) -> AgentSpec:
        for a in self.agents:
            if a.agent_id == agent_id:
                return a
        raise KeyError(agent_id)

    def with_duration(self, duration_s: float) -> Scenario:
        """The same experiment cut to (or extended to) ``duration_s`` [s]."""
        why = RANGES["duration_s"].reason(duration_s)
        if why is not None:
            raise ScenarioError(self.source, "duration_s", why)
        ns = _seconds_to_ns(duration_s, self.source, "duration_s")
        if ns <= 0 or ns % self.period_ns:
            raise ScenarioError(self.source, "duration_s", f"{duration_s} s is not a positive multiple of the period")
        _check_samples(self.source, ns // self.period_ns, len(self.agents))
        raw = dict(self.raw, duration_s=duration_s)
        return replace(self, duration_ns=ns, raw=raw)


def team_reach(sc: Scenario) -> float:
    """The team's largest arm reach [m] (the scene's cell, el_core.scene.World)."""
    return max(a.model.reach for a in sc.agents)


def team_joints_of(sc: Scenario) -> tuple[tuple[str, ...], ...]:
    """The joint names of the leader's messages, then of agent 1's, 2's, ... (every message about
    a node names its model's joints; the leader's are joint1..joint<p>)."""
    if all(a.model.joint_names == TWO_LINK_JOINTS for a in sc.agents):
        return ()
    return (leader_joint_names(sc.agents[0].model.dof), *(sc.agent(i).model.joint_names
                                                          for i in range(1, len(sc.agents) + 1)))


TOP_KEYS = {"name", "description", "duration_s", "communication_period_s", "physics_step_s", "gravity",
            "controller", "observer", "leader", "agents", "generate", "graphs", "switching", "outages",
            "expect_claims", "baseline", "theory", "delay", "loss", "plant", "control_period_s"}
AGENT_KEYS = {"id", "arm", "model", "q0", "dq0", "r_hat0", "v_hat0", "disturbance", "limits", "effort_limit", "plant",
              "control_period_s"}
ARM_KEYS = {"m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2"}
MODEL_KEYS = {"urdf", "robot", "locked_joints", "armature", "payload", "link_mass_scale", "friction"}


def _seconds_to_ns(seconds: float, source: str, field: str) -> int:
    ns = round(seconds * NS_PER_S)
    if abs(ns - seconds * NS_PER_S) > 1e-3:
        raise ScenarioError(source, field, f"{seconds} s is not a whole number of nanoseconds")
    return ns


def scenario_text(sc: Scenario) -> str:
    """The scenario as a file holds it: the file's text, or, for a scenario changed by --set or
    made in memory, its fields as YAML (relative paths in it still resolve from ``sc.source``)."""
    if not sc.overrides:
        try:
            return Path(sc.source).read_text()
        except OSError:
            pass
    return yaml.safe_dump(sc.raw, sort_keys=False)


def parse_scenario_text(text: str, source: str, default_name: str = "scenario") -> Scenario:
    """Parse a scenario's YAML text with bounded cost (:func:`el_experiment.yamlfile.parse_yaml`),
    then check it (:func:`parse_scenario`)."""
    data = parse_yaml(text, MAX_SCENARIO_BYTES, lambda reason: ScenarioError(source, "(file)", reason))
    return parse_scenario(data, source, default_name=default_name)


def read_scenario_data(path: Path) -> Any:
    """A scenario file's YAML, read and parsed with bounded cost, not yet checked."""
    text = read_text(path, MAX_SCENARIO_BYTES, lambda reason: ScenarioError(str(path), "(file)", reason))
    return parse_yaml(text, MAX_SCENARIO_BYTES, lambda reason: ScenarioError(str(path), "(file)", reason))


def load_scenario(path: str | Path) -> Scenario:
    """Read and check a scenario file; raises :class:`ScenarioError` naming file and field."""
    path = Path(path)
    return parse_scenario(read_scenario_data(path), str(path), default_name=path.stem)


NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def _check_samples(source: str, steps: int, agents: int) -> None:
    if steps * agents > MAX_SAMPLES:
        raise ScenarioError(source, "duration_s", f"{steps} steps of {agents} agents are {steps * agents} samples; "
                            f"a run keeps every sample in memory and holds at most {MAX_SAMPLES}")


def parse_scenario(data: Any, source: str = "<scenario>", default_name: str = "scenario") -> Scenario:
    """Check a parsed scenario mapping and build the :class:`Scenario`."""
    c = Fields(source, ScenarioError)
    data = c.mapping(data, "", TOP_KEYS, {"duration_s", "communication_period_s", "physics_step_s",
                                           "controller", "observer", "leader"})
    name = data.get("name", default_name)
    if not isinstance(name, str) or not NAME.match(name) or ".." in name:
        raise c.fail("name", f"must be 1-64 letters, digits, '_', '-' or '.' (it names the run directory), got "
                     f"{name!r}")
    duration = c.ranged(data["duration_s"], "duration_s", "duration_s")
    period = c.ranged(data["communication_period_s"], "communication_period_s", "communication_period_s")
    physics = c.ranged(data["physics_step_s"], "physics_step_s", "physics_step_s")
    gravity = c.ranged(data.get("gravity", GRAVITY), "gravity", "gravity")
    period_ns = _seconds_to_ns(period, source, "communication_period_s")
    physics_ns = _seconds_to_ns(physics, source, "physics_step_s")
    duration_ns = _seconds_to_ns(duration, source, "duration_s")
    if period_ns % physics_ns:
        raise c.fail("physics_step_s", f"{physics} s does not divide the communication period {period} s")
    if period_ns // physics_ns > MAX_SUBSTEPS:
        raise c.fail("physics_step_s", f"{physics} s is more than {MAX_SUBSTEPS} physics steps per period")
    if duration_ns % period_ns:
        raise c.fail("duration_s", f"{duration} s is not a whole number of communication periods ({period} s)")

    def steps_of(value: Any, field: str) -> int:
        return control_steps(c, value, field, period_ns, physics_ns)

    def team_steps(value: Any) -> int | None:
        return None if value is None else steps_of(value, "control_period_s")

    substeps = period_ns // physics_ns

    controller, law = parse_controller(c, data["controller"])
    obs = c.mapping(data["observer"], "observer", {"omega1", "omega2", "bypass"}, {"omega1", "omega2"})
    observer = ObserverGains(c.ranged(obs["omega1"], "observer.omega1", "omega1"),
                             c.ranged(obs["omega2"], "observer.omega2", "omega2"))
    bypass = obs.get("bypass", False)
    if not isinstance(bypass, bool):
        raise c.fail("observer.bypass", f"must be true or false, got {bypass!r}")
    leader_spec = data["leader"]

    if "generate" in data:
        if "agents" in data or "graphs" in data:
            raise c.fail("generate", "a scenario either generates its agents and graphs or lists them, not both")
        agents, sensing, estimate, _weight = _generate(c, data["generate"], gravity)
        engine, process = parse_plant(c, data.get("plant"), "plant", TEAM_PLANT)
        steps = team_steps(data.get("control_period_s")) or (1 if process == "node" else substeps)
        agents = [with_plant(c, a, (engine, process, steps),
                             (f"plant.engine (for agent {a.agent_id})", f"control_period_s (for agent {a.agent_id})",
                              f"plant.process (for agent {a.agent_id})")) for a in agents]
    else:
        if "agents" not in data:
            raise c.fail("agents", "required key is missing (or use 'generate')")
        team = (parse_plant(c, data.get("plant"), "plant", TEAM_PLANT), team_steps(data.get("control_period_s")),
                substeps)
        agents = _parse_agents(c, data["agents"], gravity, team, steps_of)
        sensing, estimate = _parse_graphs(c, data.get("graphs"), len(agents), {a.agent_id for a in agents})
    leader = _parse_leader(c, leader_spec, len(agents[0].q0))

    _check_samples(source, duration_ns // period_ns, len(agents))
    topology = _parse_switching(c, data, sensing, estimate, duration_ns, period_ns)
    expect = tuple(c.integer(x, f"expect_claims[{k}]", 1) for k, x in enumerate(data.get("expect_claims", [1, 2, 3])))
    for k, x in enumerate(expect):
        if x > 5:
            raise c.fail(f"expect_claims[{k}]", f"claims are numbered 1..5, got {x}")
    _check_theory(c, data.get("theory"))
    check_law_models(c, law, agents)
    delay, loss = _parse_delay(c, data.get("delay")), parse_loss(c, data.get("loss"))
    baseline = data.get("baseline")
    if baseline is not None and not isinstance(baseline, str):
        raise c.fail("baseline", f"must be a scenario file name, got {baseline!r}")
    if any(x in (4, 5) for x in expect) and baseline is None:
        raise c.fail("baseline", "claims 4 and 5 compare with a mu = 1.5 run: name its scenario file here")
    return Scenario(name=name, source=source, duration_ns=duration_ns, period_ns=period_ns,
                    substeps=period_ns // physics_ns, controller=controller, observer=observer,
                    leader=leader, leader_spec=leader_spec, agents=tuple(agents), topology=topology,
                    expect_claims=expect, baseline=baseline, raw=data, defined_duration_ns=duration_ns,
                    delay=delay, law=law, observer_bypass=bypass, loss=loss)


def _parse_delay(c: Fields, spec: Any) -> LinkDelay:
    """The optional ``delay`` block: ``steps`` periods on every received sample (lockstep and
    the reference run), ``compensate`` extrapolates each to the receiver's time (el_core.delay)."""
    if spec is None:
        return NO_DELAY
    d = c.mapping(spec, "delay", {"steps", "compensate"}, set())
    steps = c.integer(d.get("steps", 0), "delay.steps", 0)
    if steps > MAX_DELAY_STEPS:
        raise c.fail("delay.steps", f"{steps} steps: at most {MAX_DELAY_STEPS} (the samples' history depth)")
    compensate = d.get("compensate", False)
    if not isinstance(compensate, bool):
        raise c.fail("delay.compensate", f"must be true or false, got {compensate!r}")
    return LinkDelay(steps, compensate)


MAX_DELAY_STEPS = 100
"""A lockstep agent finds the samples it needs in its writers' histories (200 deep), beside the
lockstep window."""


THEORY_KEYS = {"k_a", "k_b", "delta_fraction", "margin", "inner_fraction"}


def _check_theory(c: Fields, spec: Any) -> None:
    """The optional ``theory`` block: inputs of ``scripts/el gains`` that no run uses."""
    if spec is None:
        return
    spec = c.mapping(spec, "theory", THEORY_KEYS)
    for key, value in spec.items():
        x = c.number(value, f"theory.{key}", positive=True)
        if key in ("delta_fraction", "inner_fraction") and x >= 1:
            raise c.fail(f"theory.{key}", f"must be below 1, got {value!r}")


def _parse_leader(c: Fields, spec: Any, p: int) -> SumOfSinusoids:
    """The leader's trajectory, p joints as the agents have (``type: paper`` is the paper's for
    p = 2 and its family, :func:`el_core.trajectories.paper_family`, for any p)."""
    spec = c.mapping(spec, "leader", {"type", "q", "offset", "components"}, {"type"})
    kind = spec["type"]
    if kind == "paper":
        c.mapping(spec, "leader", {"type", "offset"})
        return paper_family(p, c.ranged_vector(spec.get("offset", [0.0] * p), "leader.offset", "leader.offset", p))
    if kind == "constant":
        c.mapping(spec, "leader", {"type", "q"}, {"q"})
        return constant_pose(c.ranged_vector(spec["q"], "leader.q", "leader.offset", p))
    if kind == "sinusoids":
        c.mapping(spec, "leader", {"type", "offset", "components"}, {"components"})
        offset = c.ranged_vector(spec.get("offset", [0.0] * p), "leader.offset", "leader.offset", p)
        comps = spec["components"]
        if not isinstance(comps, list) or len(comps) != p:
            raise c.fail("leader.components", f"must be a list of {p} lists (one per joint) of sinusoids")
        joints = []
        for k, joint in enumerate(comps):
            if not isinstance(joint, list):
                raise c.fail(f"leader.components[{k}]", "must be a list of {amplitude, frequency, phase}")
            sins = []
            for s, item in enumerate(joint):
                f = f"leader.components[{k}][{s}]"
                item = c.mapping(item, f, {"amplitude", "frequency", "phase"}, {"amplitude", "frequency"})
                sins.append(Sinusoid(c.ranged(item["amplitude"], f + ".amplitude", "leader.amplitude"),
                                     c.ranged(item["frequency"], f + ".frequency", "leader.frequency"),
                                     c.ranged(item.get("phase", 0.0), f + ".phase", "leader.phase")))
            joints.append(tuple(sins))
        return SumOfSinusoids(offset, tuple(joints))
    raise c.fail("leader.type", f"unknown trajectory {kind!r} (paper, constant, sinusoids)")


def _parse_disturbance(c: Fields, spec: Any, field: str, agent_id: int, p: int) -> SinusoidalDisturbance:
    if spec is None or spec == "none":
        return SinusoidalDisturbance.none(p)
    if spec == "paper":
        return SinusoidalDisturbance.paper(agent_id, p)
    spec = c.mapping(spec, field, {"amplitude", "frequency", "phase"}, {"amplitude", "frequency"})
    return SinusoidalDisturbance(
        c.ranged_vector(spec["amplitude"], field + ".amplitude", "disturbance.amplitude", p),
        c.ranged_vector(spec["frequency"], field + ".frequency", "disturbance.frequency", p),
        c.ranged_vector(spec.get("phase", [0.0] * p), field + ".phase", "disturbance.phase", p))


def _parse_model(c: Fields, item: dict, f: str, gravity: float) -> EulerLagrangeModel:
    """An agent's plant: ``arm: {Table I's keys}`` (the analytic two-link arm) or ``model:`` a
    URDF file or a shipped robot, with perturbations the controller is never told of."""
    if ("arm" in item) == ("model" in item):
        raise c.fail(f, "give either arm (the two-link arm of Table I) or model (a URDF or a robot), not both"
                     if "arm" in item else "required key arm or model is missing")
    if "arm" in item:
        arm_spec = c.mapping(item["arm"], f + ".arm", ARM_KEYS, ARM_KEYS)
        params = {key: c.ranged(arm_spec[key], f"{f}.arm.{key}", "arm") for key in ARM_KEYS}
        try:
            return TwoLinkArm(**params, g=gravity)
        except ModelError as exc:
            raise c.fail(f + ".arm", str(exc)) from exc
    spec = c.mapping(item["model"], f + ".model", MODEL_KEYS)
    if ("urdf" in spec) == ("robot" in spec):
        raise c.fail(f + ".model", "give exactly one of urdf (a file) and robot (a shipped robot's name)")
    try:
        if "robot" in spec:
            name = spec["robot"]
            if not isinstance(name, str):
                raise ModelError(f"robot must be a name, got {name!r}")
            path, locked = robot(name)
            armature: Any = spec.get("armature", ROBOT_ARMATURE)
        else:
            armature = spec.get("armature", [])
            if not isinstance(spec["urdf"], str) or not spec["urdf"]:
                raise ModelError(f"urdf must be a file name, got {spec['urdf']!r}")
            name, path, locked = "", Path(spec["urdf"]), ()
            if not path.is_absolute():
                path = Path(c.source).resolve().parent / path
        locked = tuple(c.names(spec.get("locked_joints", list(locked)), f + ".model.locked_joints", "joint names"))
        armature = armature if isinstance(armature, list) else [armature]
        arm_values = tuple(c.number(x, f"{f}.model.armature[{k}]", nonneg=True) for k, x in enumerate(armature))
        return build_model(UrdfSpec(str(path), locked, _parse_perturbation(c, spec, f + ".model"), gravity, name,
                                    arm_values))
    except ModelError as exc:
        raise c.fail(f + ".model", str(exc)) from exc


def _parse_perturbation(c: Fields, spec: dict, f: str) -> Perturbation:
    payload = c.mapping(spec.get("payload", {}), f + ".payload", {"mass_kg", "xyz"})
    friction = c.mapping(spec.get("friction", {}), f + ".friction", {"viscous", "coulomb"})
    vectors = {}
    for name in ("viscous", "coulomb"):
        values = friction.get(name, [])
        if not isinstance(values, list):
            raise c.fail(f"{f}.friction.{name}", f"must be a list of numbers, one per joint, got {values!r}")
        vectors[name] = tuple(c.number(x, f"{f}.friction.{name}[{k}]", nonneg=True) for k, x in enumerate(values))
    return Perturbation(
        payload_kg=c.number(payload.get("mass_kg", 0.0), f + ".payload.mass_kg", nonneg=True),
        payload_xyz=c.vector(payload.get("xyz", [0.0, 0.0, 0.0]), f + ".payload.xyz", 3),  # type: ignore[arg-type]
        link_mass_scale=c.number(spec.get("link_mass_scale", 1.0), f + ".link_mass_scale", positive=True),
        viscous=vectors["viscous"], coulomb=vectors["coulomb"])


def _parse_agents(c: Fields, items: Any, gravity: float, team: tuple[tuple[str, str], int | None, int],
                  steps_of: Callable[[Any, str], int]) -> list[AgentSpec]:
    if not isinstance(items, list) or not items:
        raise c.fail("agents", "must be a non-empty list of agents")
    if len(items) > MAX_AGENTS:
        raise c.fail("agents", f"has {len(items)} agents; at most {MAX_AGENTS} (one OS process each)")
    agents: list[AgentSpec] = []
    ids: set[int] = set()
    for k, item in enumerate(items):
        f = f"agents[{k}]"
        item = c.mapping(item, f, AGENT_KEYS, {"id", "q0", "dq0"})
        aid = c.integer(item["id"], f + ".id", 1)
        if aid in ids:
            raise c.fail(f + ".id", f"agent id {aid} is used twice")
        ids.add(aid)
        model = _parse_model(c, item, f, gravity)
        p = model.dof
        if agents and p != agents[0].model.dof:
            raise c.fail(f + (".model" if "model" in item else ".arm"),
                         f"{model!r} has {p} joints but agents[0] has {agents[0].model.dof}; the agents of a "
                         "team share their number of joints p (they track one leader)")
        agents.append(AgentSpec(
            agent_id=aid, model=model, q0=c.ranged_vector(item["q0"], f + ".q0", "q0", p),
            dq0=c.ranged_vector(item["dq0"], f + ".dq0", "dq0", p),
            r_hat0=c.ranged_vector(item.get("r_hat0", [0.0] * p), f + ".r_hat0", "r_hat0", p),
            v_hat0=c.ranged_vector(item.get("v_hat0", [0.0] * p), f + ".v_hat0", "v_hat0", p),
            disturbance=_parse_disturbance(c, item.get("disturbance", "paper"), f + ".disturbance", aid, p),
            effort_limit=parse_effort_limit(c, item, f, model)))
        engine, process = parse_plant(c, item.get("plant"), f + ".plant", team[0])
        steps = steps_of(item["control_period_s"], f + ".control_period_s") if "control_period_s" in item else team[1]
        if steps is None:   # a fresh torque each physics step in the node; else one per communication period
            steps = 1 if process == "node" else team[2]
        engine_f, steps_f, process_f = (f + f".{key}" if here else f"{key} (for {f})" for key, here in (
            ("plant.engine", "plant" in item), ("control_period_s", "control_period_s" in item),
            ("plant.process", "plant" in item)))
        fields = (engine_f, steps_f, process_f)
        agents[-1] = with_plant(c, agents[-1], (engine, process, steps), fields)
    if sorted(ids) != list(range(1, len(ids) + 1)):
        raise c.fail("agents", f"agent ids must be 1..{len(ids)}, got {sorted(ids)}")
    return agents


def _parse_edge_list(c: Fields, edges: Any, field: str, weight: float, n: int, ids: set[int]) -> Digraph:
    if not isinstance(edges, list):
        raise c.fail(field, "must be a list of edges [from, to] or [from, to, weight]")
    out = []
    for k, e in enumerate(edges):
        ef = f"{field}[{k}]"
        if not isinstance(e, list) or len(e) not in (2, 3):
            raise c.fail(ef, f"an edge is [from, to] or [from, to, weight], got {e!r}")
        j = c.integer(e[0], ef + "[0]", 0)
        i = c.integer(e[1], ef + "[1]", 0)
        for node, pos in ((j, 0), (i, 1)):
            if node != 0 and node not in ids:
                raise c.fail(f"{ef}[{pos}]", f"agent {node} is not one of the scenario's agents {sorted(ids)}")
        if i == 0:
            raise c.fail(ef, f"edge {j}->0 enters the leader; no edge may enter node 0")
        w = c.ranged(e[2], ef + "[2]", "edge_weight") if len(e) == 3 else weight
        out.append(Edge(j, i, w))
    try:
        return Digraph(n, tuple(out))
    except TopologyError as exc:
        raise c.fail(field, str(exc)) from exc


def _parse_graphs(c: Fields, spec: Any, n: int, ids: set[int]) -> tuple[tuple[Digraph, ...], tuple[Digraph, ...]]:
    if spec is None:
        raise c.fail("graphs", "required key is missing")
    spec = c.mapping(spec, "graphs", {"weight", "sensing", "estimate"}, {"sensing", "estimate"})
    weight = c.ranged(spec.get("weight", 1.0), "graphs.weight", "edge_weight")
    families = []
    for family in ("sensing", "estimate"):
        items = spec[family]
        if not isinstance(items, list) or not items:
            raise c.fail(f"graphs.{family}", "must be a non-empty list of graphs (each a list of edges)")
        families.append(tuple(_parse_edge_list(c, g, f"graphs.{family}[{k}]", weight, n, ids)
                              for k, g in enumerate(items)))
    sensing, estimate = families
    if len(sensing) != len(estimate):
        raise c.fail("graphs.estimate", f"has {len(estimate)} graphs but graphs.sensing has {len(sensing)}; "
                     "G_B,j switches with G_A,j")
    for k, g in enumerate(sensing):
        if not g.has_leader_spanning_tree():
            raise c.fail(f"graphs.sensing[{k}]", f"G_A,{k + 1} has no directed spanning tree rooted at the leader")
        for e in g.edges:
            if e.source == 0:
                est = estimate[k]
                if not any(x.source == 0 and x.target == e.target for x in est.edges):
                    raise c.fail(f"graphs.estimate[{k}]", f"agent {e.target} senses the leader in G_A,{k + 1} "
                                 "so it must read the leader's state in G_B too (b_i0 > 0 wherever a_i0 > 0)")
    return sensing, estimate


def _parse_switching(c: Fields, data: dict, sensing, estimate, duration_ns: int,
                     data_period_ns: int) -> TopologySchedule:
    sw = c.mapping(data.get("switching", {"period_s": 1.0}), "switching", {"period_s", "order", "start_s"},
                   {"period_s"})
    period_ns = _seconds_to_ns(c.ranged(sw["period_s"], "switching.period_s", "switching.period_s"), c.source,
                               "switching.period_s")
    if period_ns < data_period_ns:
        raise c.fail("switching.period_s", f"{period_ns / NS_PER_S:g} s is shorter than the communication period "
                     f"{data_period_ns / NS_PER_S:g} s: agents see the topology only at the sample times")
    order = sw.get("order", list(range(1, len(sensing) + 1)))
    if not isinstance(order, list) or not order:
        raise c.fail("switching.order", "must be a non-empty list of graph indices")
    for k, j in enumerate(order):
        c.integer(j, f"switching.order[{k}]", 1)
        if j > len(sensing):
            raise c.fail(f"switching.order[{k}]", f"graph {j} does not exist (there are {len(sensing)})")
    start_ns = _seconds_to_ns(c.ranged(sw.get("start_s", 0.0), "switching.start_s", "switching.start_s"), c.source,
                              "switching.start_s")
    outages = []
    items = data.get("outages", [])
    if not isinstance(items, list):
        raise c.fail("outages", "must be a list of {graph, start_s, end_s}")
    for k, o in enumerate(items):
        f = f"outages[{k}]"
        o = c.mapping(o, f, {"graph", "start_s", "end_s"}, {"graph", "start_s", "end_s"})
        if o["graph"] not in ("sensing", "estimate"):
            raise c.fail(f + ".graph", f"must be 'sensing' (G_A) or 'estimate' (G_B), got {o['graph']!r}")
        s = c.ranged(o["start_s"], f + ".start_s", "outage_time_s")
        e = c.ranged(o["end_s"], f + ".end_s", "outage_time_s")
        if e <= s:
            raise c.fail(f + ".end_s", f"must be after start_s ({s}), got {e}")
        outages.append(Outage(o["graph"], _seconds_to_ns(s, c.source, f + ".start_s"),
                              _seconds_to_ns(e, c.source, f + ".end_s")))
    return TopologySchedule(tuple(sensing), tuple(estimate), period_ns, tuple(order), start_ns, tuple(outages))


def _random_tree_graph(rng: random.Random, n: int, weight: float, extra: int) -> Digraph:
    """A digraph whose edges contain a spanning tree rooted at 0, plus ``extra`` random edges."""
    order = list(range(1, n + 1))
    rng.shuffle(order)
    placed = [0]
    edges = {}
    for node in order:
        parent = rng.choice(placed)
        edges[(parent, node)] = weight
        placed.append(node)
    for _ in range(extra):
        j, i = rng.randint(1, n), rng.randint(1, n)
        if j != i:
            edges[(j, i)] = weight
    return Digraph(n, tuple(Edge(j, i, w) for (j, i), w in sorted(edges.items())))


def _generate(c: Fields, spec: Any, gravity: float):
    spec = c.mapping(spec, "generate", {"agents", "seed", "graphs", "weight", "extra_edges"}, {"agents", "seed"})
    n = c.integer(spec["agents"], "generate.agents", 1)
    if n > MAX_AGENTS:
        raise c.fail("generate.agents", f"{n} agents; at most {MAX_AGENTS} (one OS process each)")
    seed = c.integer(spec["seed"], "generate.seed")
    m = c.integer(spec.get("graphs", 3), "generate.graphs", 1)
    weight = c.ranged(spec.get("weight", 5.0), "generate.weight", "edge_weight")
    extra = c.integer(spec.get("extra_edges", max(1, n // 5)), "generate.extra_edges", 0)
    m_max, extra_max = 64, n * n
    if m > m_max:
        raise c.fail("generate.graphs", f"{m} graphs; at most {m_max}")
    if extra > extra_max:
        raise c.fail("generate.extra_edges", f"{extra} extra edges; at most n^2 = {extra_max}")
    rng = random.Random(seed)
    agents = []
    for i in range(1, n + 1):
        # Ranges span Table I's rows, so generated arms are as stiff as the paper's.
        params = dict(m1=rng.uniform(0.2, 1.0), m2=rng.uniform(0.4, 0.6), l1=rng.uniform(0.4, 0.8),
                      l2=rng.uniform(0.1, 0.8), I1=rng.uniform(0.1, 0.45), I2=rng.uniform(0.05, 0.5))
        params["lc1"] = params["l1"] * rng.uniform(0.4, 0.6)
        params["lc2"] = params["l2"] * rng.uniform(0.4, 0.6)
        agents.append(AgentSpec(i, TwoLinkArm(**params, g=gravity),
                                (rng.uniform(-2, 2), rng.uniform(-2, 2)), (rng.uniform(-1, 1), rng.uniform(-1, 1)),
                                (0.0, 0.0), (0.0, 0.0), SinusoidalDisturbance.paper(i)))
    sensing, estimate = [], []
    for _ in range(m):
        g_a = _random_tree_graph(rng, n, weight, extra)
        g_b = _random_tree_graph(rng, n, weight, extra)
        # b_i0 > 0 wherever a_i0 > 0, as the paper requires.
        lead = {e.target for e in g_a.edges if e.source == 0} - {e.target for e in g_b.edges if e.source == 0}
        g_b = Digraph(n, g_b.edges + tuple(Edge(0, i, weight) for i in sorted(lead)))
        sensing.append(g_a)
        estimate.append(g_b)
    return agents, tuple(sensing), tuple(estimate), weight
