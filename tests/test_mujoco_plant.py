"""MuJoCo as a URDF agent's plant engine (el_core.mujoco_plant): its free dynamics against
pinocchio's, its steps against the model engine's, its joint and effort limits, and the
scenario's ``plant: {engine: ...}`` with its one-line errors."""
import copy

import numpy as np
import pytest
import yaml

from conftest import SCENARIOS
from el_analysis.recording import read_recording
from el_bringup.launcher import collect_trajectories
from el_core.controller import ConsensusInput, ControllerGains
from el_core.follower import urdf_substeps
from el_core.models.robots import robot
from el_core.models.urdf import Perturbation, UrdfModel, UrdfSpec, build_model
from el_core.mujoco_plant import LIMIT_MARGIN, MujocoPlant
from el_core.plant import SinusoidalDisturbance
from el_experiment.reference import run_reference
from el_experiment.scenario import ScenarioError, parse_scenario
from sysutil import el

ROBOTS = SCENARIOS / "robots"
PAPER_ARM = ROBOTS / "urdf" / "table1_agent1.urdf"
EPS_URDF = ROBOTS / "paper_eps_urdf.yaml"


def _model(case):
    if case == "paper_arm":
        return build_model(UrdfSpec(str(PAPER_ARM), armature=(0.05,)))
    path, locked = robot(case)
    return build_model(UrdfSpec(str(path), locked, robot=case, armature=(0.1,)))


@pytest.mark.parametrize("case", ["paper_arm", "ur5", "panda"])
def test_mujoco_and_pinocchio_agree_on_the_free_dynamics(case):
    model = _model(case)
    plant = MujocoPlant(model, SinusoidalDisturbance.none(model.dof), None, 1e-4)
    rng = np.random.default_rng(7)
    lo, hi = (np.clip(np.array(x), -2.5, 2.5) for x in zip(*model.position_limits()))
    for _ in range(25):
        q, dq = rng.uniform(0.9 * lo, 0.9 * hi), rng.uniform(-2.0, 2.0, model.dof)
        m_ours, m_pin = plant.mass_matrix(q), model.mass_matrix(q)
        b_ours, b_pin = plant.bias(q, dq), model.coriolis(q, dq) @ dq + model.gravity(q)
        assert np.abs(m_ours - m_pin).max() <= 1e-9 * np.abs(m_pin).max()
        assert np.abs(b_ours - b_pin).max() <= 1e-9 * np.abs(b_pin).max()


@pytest.mark.parametrize("epsilon", [None, 0.01], ids=["sign-law", "continuous-law"])
def test_a_period_on_mujoco_follows_the_model_engine_to_rounding(epsilon):
    """A Panda with friction and a disturbance, saturating at its ratings, no joint near a stop."""
    path, locked = robot("panda")
    model = build_model(UrdfSpec(str(path), locked, Perturbation(viscous=(0.5,) * 7, coulomb=(1.0,) * 7),
                                 robot="panda", armature=(0.1,)))
    disturbance, limit = SinusoidalDisturbance.paper(3, 7), model.effort_limits()
    gains = ControllerGains(0.103, 1440.0, 6.0, epsilon)
    q, dq = (0.1, 0.9, -0.5, -2.0, 0.3, 1.2, 0.5), (-0.5, -0.6, 0.0, 0.2, 0.0, 0.1, -0.2)
    r_hat, v_hat = tuple(x + 0.05 for x in q), tuple(0.5 * x for x in dq)
    consensus = ConsensusInput(5.0, tuple(5.0 * (a + 0.103 * b) + 0.01 for a, b in zip(q, dq)))
    ours = MujocoPlant(model, disturbance, limit, 5e-5)(q, dq, r_hat, v_hat, consensus, gains, 0.3, 5e-5, 20)
    theirs = urdf_substeps(model, disturbance, limit, q, dq, r_hat, v_hat, consensus, gains, 0.3, 5e-5, 20)
    for got, want in zip(ours, theirs):
        assert np.allclose(got, want, rtol=1e-10, atol=1e-10)
    assert ours[2] != ours[3]   # the ratings clipped what the law asked


def test_a_held_torque_on_mujoco_is_one_call_per_control_period_and_the_model_engines_hold():
    """Without a disturbance or friction (which MuJoCo holds with the torque, and the model engine
    evaluates at every step), the two engines hold the same torque to the same motion."""
    model = _model("ur5")
    limit = model.effort_limits()
    gains = ControllerGains(0.0605, 2370.0, 14.0, None)
    q, dq = (0.1, -1.2, 1.5, -1.0, -1.2, 0.9), (0.3, 0.0, -0.2, 0.1, 0.0, 0.4)
    r_hat, v_hat = tuple(x + 0.05 for x in q), (0.0,) * 6
    consensus = ConsensusInput(5.0, tuple(5.0 * (a + 0.06 * b) for a, b in zip(q, dq)))
    none = SinusoidalDisturbance.none(6)
    plant = MujocoPlant(model, none, limit, 1e-4)
    calls, step = [], plant._step

    def counted(m, d, n):
        calls.append(n)
        step(m, d, n)

    plant._step = counted
    ours = plant(q, dq, r_hat, v_hat, consensus, gains, 0.0, 1e-4, 10, 10)
    theirs = urdf_substeps(model, none, limit, q, dq, r_hat, v_hat, consensus, gains, 0.0, 1e-4, 10, 10)
    assert calls == [10]
    for got, want in zip(ours, theirs):
        assert np.allclose(got, want, rtol=1e-10, atol=1e-10)


def test_a_joint_driven_into_its_stop_stays_inside_its_urdf_range_and_its_rating():
    model = build_model(UrdfSpec(str(PAPER_ARM)))
    upper = model.position_limits()[0][1]
    rating = (30.0, 30.0)
    plant = MujocoPlant(model, SinusoidalDisturbance.none(2), rating, 1e-4)
    gains = ControllerGains(1.5, 16.0, 25.0, None)
    pull = ConsensusInput(5.0, (50.0, 0.0))   # a target 10 rad past the stop of joint 1
    q, dq, highest = (3.0, 0.0), (0.0, 0.0), -np.inf
    for k in range(2000):
        q, dq, applied, commanded = plant(q, dq, (10.0, 0.0), (0.0, 0.0), pull, gains, k * 1e-3, 1e-4, 10)
        highest = max(highest, q[0])
        assert max(abs(x) / 10 for x in applied) <= 30.0 * (1 + 1e-12)
    assert abs(commanded[0]) / 10 > 30.0            # it kept asking for more than the rating
    assert upper - LIMIT_MARGIN - 1e-4 < highest < upper   # it reached the stop, and no further


def _eps_urdf(**plant):
    data = yaml.safe_load(EPS_URDF.read_text())
    data.update(plant)
    return data


def test_the_continuous_law_on_mujoco_gives_the_model_engines_run():
    """The paper's arms as URDF, 2 s on either engine: the same run to rounding."""
    model_run = run_reference(parse_scenario(_eps_urdf(), str(EPS_URDF)).with_duration(2.0))
    sc = parse_scenario(_eps_urdf(plant={"engine": "mujoco"}), str(EPS_URDF)).with_duration(2.0)
    assert {a.engine for a in sc.agents} == {"mujoco"}
    mujoco_run = run_reference(sc)
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.nanmax(np.abs(getattr(model_run, name) - getattr(mujoco_run, name))) < 1e-10, name
    assert np.nanmax(np.abs(model_run.q[-1] - model_run.q[0])) > 0.1   # what 1e-10 is small against


def _refusal(data):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data, str(EPS_URDF))
    return str(err.value)


def test_plant_engines_are_refused_with_one_line_naming_the_field(tmp_path):
    said = _refusal(_eps_urdf(plant={"engine": "bullet"}))
    assert "plant.engine" in said and "model, mujoco" in said and "\n" not in said
    said = _refusal(_eps_urdf(plant={"engine": "mujoco", "process": "elsewhere"}))
    assert "plant.process" in said and "node, separate, external" in said and "\n" not in said
    said = _refusal(_eps_urdf(control_period_s=0.00015))
    assert said.endswith("control_period_s: 0.00015 s must be a whole number of physics steps (0.0001 s) that "
                         "divides the communication period (0.001 s)")
    paper = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    paper["control_period_s"] = 0.001
    with pytest.raises(ScenarioError) as err:
        parse_scenario(paper, str(SCENARIOS / "paper.yaml"))
    assert "control_period_s (for agents[0])" in str(err.value) and "needs a URDF model" in str(err.value)
    paper = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    paper["agents"][2]["plant"] = {"engine": "mujoco"}
    with pytest.raises(ScenarioError) as err:
        parse_scenario(paper, str(SCENARIOS / "paper.yaml"))
    assert "agents[2].plant.engine" in str(err.value) and "needs a URDF model" in str(err.value)
    # A URDF pinocchio takes and MuJoCo does not: a body whose inertia breaks A + B >= C.
    data = _eps_urdf(plant={"engine": "mujoco"})
    bad = tmp_path / "lopsided.urdf"
    bad.write_text(_lopsided(PAPER_ARM.read_text()))
    data["agents"] = copy.deepcopy(data["agents"])
    data["agents"][0]["model"] = {"urdf": str(bad)}
    said = _refusal(data)
    assert "agents" in said and "lopsided.urdf" in said and "MuJoCo cannot load" in said and "\n" not in said


def _lopsided(text):
    """The first body's inertia with izz far above ixx + iyy (positive, so pinocchio takes it)."""
    start = text.index("<inertia ")
    end = text.index("/>", start)
    return text[:start] + '<inertia ixx="0.01" iyy="0.01" izz="1.0" ixy="0" ixz="0" iyz="0"' + text[end:]


def test_the_lopsided_urdf_is_one_pinocchio_takes(tmp_path):
    path = tmp_path / "lopsided.urdf"
    path.write_text(_lopsided(PAPER_ARM.read_text()))
    assert UrdfModel(UrdfSpec(str(path))).dof == 2


@pytest.mark.system
def test_a_lockstep_run_on_mujoco_equals_its_reference_bit_for_bit(tmp_path):
    """Five agent processes, each integrating its arm in MuJoCo with its torque held over a
    0.5 ms control period: their records and the bag equal the in-process run exactly."""
    data = _eps_urdf(plant={"engine": "mujoco"}, name="paper_eps_mujoco", control_period_s=0.0005)
    for agent in data["agents"]:
        agent["model"] = {"urdf": str(ROBOTS / agent["model"]["urdf"])}
    data["baseline"] = str(ROBOTS / data["baseline"])
    path = tmp_path / "paper_eps_mujoco.yaml"
    path.write_text(yaml.safe_dump(data))
    res = el("run", path, "--duration", 0.3, "--out", tmp_path / "run")
    assert res.returncode == 0, res.stdout + res.stderr
    ref = run_reference(parse_scenario(data, str(path)).with_duration(0.3))
    sc = parse_scenario(data, str(path)).with_duration(0.3)
    sent, bag = collect_trajectories(sc, tmp_path / "run"), read_recording(tmp_path / "run").traj
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(sent, name), getattr(ref, name)), name
        assert np.array_equal(getattr(bag, name), getattr(ref, name)), name


def test_a_plugin_law_on_mujoco_gives_the_model_engines_run():
    """computed_torque (a plugin, the generic loop) on the paper's arms as URDF: either engine, the same run."""
    law = {"type": "computed_torque", "kp": 400.0, "kd": 40.0}
    model_run = run_reference(parse_scenario({**_eps_urdf(), "controller": law}, str(EPS_URDF)).with_duration(1.0))
    sc = parse_scenario({**_eps_urdf(plant={"engine": "mujoco"}), "controller": law}, str(EPS_URDF)).with_duration(1.0)
    assert {a.engine for a in sc.agents} == {"mujoco"} and sc.law is not None
    mujoco_run = run_reference(sc)
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.nanmax(np.abs(getattr(model_run, name) - getattr(mujoco_run, name))) < 1e-9, name
    assert np.nanmax(np.abs(model_run.q[-1] - model_run.q[0])) > 0.1
    assert not np.array_equal(model_run.q, mujoco_run.q)   # two engines: equal to rounding, not one loop
