"""Plant models behind EulerLagrangeModel: the URDF model through pinocchio against the physics it
must have, against the analytic arm it can describe, and the loader's refusals."""
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import SCENARIOS
from el_bringup.nodes import node_specs
from el_core.models import ModelError
from el_core.models.robots import ROBOTS, robot
from el_core.models.two_link import two_link_urdf
from el_core.models.urdf import Perturbation, UrdfModel, UrdfSpec
from el_core.node_config import AgentConfig
from el_experiment.actuator_limits import TARGET_PHYSICS_STEP_S, design_within_limits
from el_experiment.gains import (
    analyse_scenario,
    coarsest_physics_step,
    design_gains,
    format_table,
    scenario_theory,
)
from el_experiment.scenario import ScenarioError, load_scenario, parse_scenario

PAPER = load_scenario(SCENARIOS / "paper.yaml")


NONE = Perturbation()


def _robot(name: str, perturbation: Perturbation = NONE, armature=(0.1,)) -> UrdfModel:
    path, locked = robot(name)
    return UrdfModel(UrdfSpec(str(path), locked, perturbation, robot=name, armature=armature))


MODELS = {
    "ur5+payload+friction": lambda: _robot("ur5", Perturbation(payload_kg=3.0, payload_xyz=(0.0, 0.0, 0.1),
                                                               viscous=(0.3,) * 6, coulomb=(0.5,) * 6)),
    "panda(7 of 9 joints)": lambda: _robot("panda", Perturbation(link_mass_scale=1.3)),
    "xarm7": lambda: _robot("xarm7"),
    "table1_agent4.urdf": lambda: UrdfModel(UrdfSpec(str(SCENARIOS / "robots" / "urdf" / "table1_agent4.urdf"))),
}


@pytest.fixture(scope="module", params=list(MODELS))
def model(request):
    return MODELS[request.param]()


def _states(model, count, seed=3):
    rng = np.random.default_rng(seed)
    lo, hi = model.coordinate_box()
    for _ in range(count):
        yield lo + (hi - lo) * rng.random(model.dof), rng.normal(scale=2.0, size=model.dof), \
            rng.normal(scale=10.0, size=model.dof)


def test_mass_matrix_is_symmetric_positive_definite_and_dm_dt_minus_2c_is_skew(model):
    """P1 and P3 on random states; dM/dt by central differences along dq."""
    h = 1e-6
    for q, dq, _ in _states(model, 60):
        m = model.mass_matrix(q)
        assert np.array_equal(m, m.T)
        assert np.linalg.eigvalsh(m)[0] > 0
        m_dot = (model.mass_matrix(q + h * dq) - model.mass_matrix(q - h * dq)) / (2 * h)
        n = m_dot - 2 * model.coriolis(q, dq)
        assert np.max(np.abs(n + n.T)) <= 1e-6 * (1 + np.max(np.abs(m_dot)))


def test_aba_solves_m_ddq_equals_u_minus_friction_minus_c_dq_minus_g(model):
    for q, dq, u in _states(model, 60):
        ddq = np.array(model.forward_dynamics(tuple(q), tuple(dq), tuple(u)))
        friction = np.array(model.friction(dq)) if hasattr(model, "friction") else 0.0
        rhs = u - friction - model.coriolis(q, dq) @ dq - model.gravity(q)
        assert np.allclose(model.mass_matrix(q) @ ddq, rhs, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("agent", PAPER.agents, ids=lambda a: f"agent{a.agent_id}")
def test_a_urdf_of_table_is_arm_is_the_analytic_arm(agent):
    """M, g and the forward dynamics of the shipped URDF of Table I's arm equal the closed form to
    rounding; it is the generator's output, byte for byte."""
    path = SCENARIOS / "robots" / "urdf" / f"table1_agent{agent.agent_id}.urdf"
    assert path.read_text() == two_link_urdf(agent.model, path.stem)
    urdf = UrdfModel(UrdfSpec(str(path)))
    assert urdf.joint_names == agent.model.joint_names and urdf.dof == 2
    for q, dq, u in _states(urdf, 100):
        assert np.allclose(urdf.mass_matrix(q), agent.model.mass_matrix(q), rtol=1e-13, atol=1e-15)
        assert np.allclose(urdf.gravity(q), agent.model.gravity(q), rtol=1e-13, atol=1e-13)
        a, b = np.array(urdf.forward_dynamics(q, dq, u)), np.array(agent.model.forward_dynamics(q, dq, u))
        assert np.max(np.abs(a - b)) <= 1e-12 * (1 + np.max(np.abs(b)))
    tip = urdf.link_points((0.3, -0.7))[-1]
    flat = agent.model.link_points((0.3, -0.7))[-1]
    assert tip == pytest.approx((flat[0], 0.0, flat[1]), abs=1e-12)   # the x-z plane, gravity along -z


@pytest.mark.parametrize("name", ["ur5+payload+friction", "panda(7 of 9 joints)"])
def test_gain_bounds_hold_against_a_brute_force_sampling(name, tmp_path, monkeypatch):
    """k_m, k_M, k_C, k_g of the model's stated search (an empty cache: searched now) against
    3000 other random configurations (and random velocity directions for k_C): no sample exceeds
    them, and they are not loose."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    model = MODELS[name]()
    b = model.bounds()
    rng = np.random.default_rng(99)
    lo, hi = model.coordinate_box()
    eig_lo, eig_hi, c_ratio, grav = math.inf, 0.0, 0.0, 0.0
    for _ in range(3000):
        q = lo + (hi - lo) * rng.random(model.dof)
        eig = np.linalg.eigvalsh(model.mass_matrix(q))
        eig_lo, eig_hi = min(eig_lo, eig[0]), max(eig_hi, eig[-1])
        dq = rng.normal(size=model.dof)
        c_ratio = max(c_ratio, np.linalg.norm(model.coriolis(q, dq), 2) / np.linalg.norm(dq))
        grav = max(grav, float(np.linalg.norm(model.gravity(q))))
    assert b.k_m <= eig_lo and b.k_M >= eig_hi and b.k_C >= c_ratio and b.k_g >= grav
    assert b.k_M < 1.3 * eig_hi and b.k_g < 1.3 * grav and b.k_m > eig_lo / 1.5
    assert "sampled" in b.how


def test_the_shipped_robots_have_their_joint_counts():
    counts = {name: _robot(name).dof for name in ROBOTS}
    assert counts == {"ur3": 6, "ur5": 6, "ur10": 6, "panda": 7, "xarm7": 7, "z1": 6}


def test_a_urdf_agent_is_rebuilt_from_its_node_parameters():
    sc = load_scenario(SCENARIOS / "robots" / "seven_joint_team.yaml")
    for a in sc.agents:
        from_params = AgentConfig.from_parameters(_node_values(sc, a))
        assert from_params.agent.model.spec == a.model.spec
        assert from_params.agent.q0 == a.q0 and from_params.agent.disturbance == a.disturbance


def _node_values(sc, a):
    specs = {s.name: s for s in node_specs(sc, "lockstep", Path("/tmp/unused"), True)}
    return specs[f"agent_{a.agent_id}"].params


URDF_TEXT = (SCENARIOS / "robots" / "urdf" / "table1_agent1.urdf").read_text()


def _agent(model: dict, q0=(0.0, 0.0), dq0=(0.0, 0.0)) -> dict:
    return {"id": 1, "model": model, "q0": list(q0), "dq0": list(dq0)}


def _scenario(agents: list) -> dict:
    return {"duration_s": 1.0, "communication_period_s": 0.001, "physics_step_s": 0.0001,
            "controller": {"mu": 1.5, "eta": 16.0, "beta": 25.0}, "observer": {"omega1": 1.0, "omega2": 5.0},
            "leader": {"type": "paper"}, "agents": agents,
            "graphs": {"sensing": [[[0, a["id"]] for a in agents]], "estimate": [[[0, a["id"]] for a in agents]]}}


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("case, make, field, reason", [
    ("missing file", lambda d: _agent({"urdf": "nowhere.urdf"}), "agents[0].model", "no such URDF file"),
    ("unparsable", lambda d: _agent({"urdf": str(_write(d, "bad.urdf", "<robot name='x'><link"))}),
     "agents[0].model", "not a valid URDF"),
    ("not a urdf", lambda d: _agent({"urdf": str(_write(d, "text.urdf", "hello"))}), "agents[0].model",
     "not a URDF (no <robot> element)"),
    ("continuous joint", lambda d: _agent({"urdf": str(_write(d, "c.urdf", URDF_TEXT.replace(
        'type="revolute"', 'type="continuous"', 1)))}), "agents[0].model", "the plant integrates revolute"),
    ("zero inertia", lambda d: _agent({"urdf": str(_write(d, "z.urdf", URDF_TEXT.replace(
        '<mass value="0.5"/>', '<mass value="0.0"/>', 1)))}), "agents[0].model", "zero or negative inertia"),
    ("unknown robot", lambda d: _agent({"robot": "ur99"}), "agents[0].model", "unknown robot 'ur99'; known: panda"),
    ("two sources", lambda d: _agent({"robot": "ur5", "urdf": "x.urdf"}), "agents[0].model", "exactly one of"),
    ("q0 of the wrong length", lambda d: _agent({"robot": "ur5"}), "agents[0].q0", "must have 6 entries"),
    ("friction of the wrong length", lambda d: _agent({"robot": "ur5", "friction": {"viscous": [0.1]}},
                                                      [0.0] * 6, [0.0] * 6),
     "agents[0].model", "viscous friction has 1 entries for 6 joints"),
])
def test_the_loader_refuses_a_model_with_one_line_naming_file_field_and_reason(tmp_path, case, make, field, reason):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(_scenario([make(tmp_path)]), str(tmp_path / "s.yaml"))
    text = str(err.value)
    assert "\n" not in text and field in text and reason in text, text


def test_a_team_whose_agents_differ_in_joint_count_is_refused(tmp_path):
    agents = [_agent({"robot": "ur5"}, [0.0] * 6, [0.0] * 6),
              dict(_agent({"robot": "panda"}, [0.0] * 7, [0.0] * 7), id=2)]
    with pytest.raises(ScenarioError, match=r"agents\[1\]\.model: .*has 7 joints but agents\[0\] has 6"):
        parse_scenario(_scenario(agents), str(tmp_path / "s.yaml"))


def test_a_model_error_outside_a_scenario_names_the_file(tmp_path):
    with pytest.raises(ModelError, match=r"x\.urdf: no such URDF file"):
        UrdfModel(UrdfSpec(str(tmp_path / "x.urdf")))


def test_bounds_are_kept_in_the_cache_and_a_damaged_entry_is_searched_again(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    urdf = str(SCENARIOS / "robots" / "urdf" / "table1_agent4.urdf")
    searched = UrdfModel(UrdfSpec(urdf)).bounds()
    (entry,) = (tmp_path / "el-network" / "bounds").glob("*.json")
    assert UrdfModel(UrdfSpec(urdf)).bounds() == searched
    entry.write_text('{"k_m": 1.0')
    assert UrdfModel(UrdfSpec(urdf)).bounds() == searched and entry.read_text().startswith('{"k_m": ')
    other = UrdfModel(UrdfSpec(urdf, perturbation=Perturbation(payload_kg=1.0))).bounds()
    assert other != searched and len(list(entry.parent.glob("*.json"))) == 2


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur_team", "seven_joint_team"])
def test_the_shipped_teams_gains_are_the_designers_within_their_ratings_and_the_tool_says_how_it_bounded_each_model(
        name):
    sc = load_scenario(SCENARIOS / "robots" / f"{name}.yaml")
    theory = scenario_theory(sc)
    gains = design_within_limits(sc, design_gains(sc, theory))
    assert (gains.mu, gains.eta, gains.beta) == (sc.controller.mu, sc.controller.eta, sc.controller.beta)
    assert coarsest_physics_step(sc, gains, TARGET_PHYSICS_STEP_S) == sc.physics_step_s
    assert theory.bounds.p == sc.agents[0].model.dof and theory.bounds.k_m >= 0.09   # the motors' armature
    an, source = analyse_scenario(sc, theory=theory)
    table = format_table(sc, an, source)
    assert "sampled at 1025 configurations over a whole turn of each joint" in table
    assert f"the scenario's {sc.physics_step_s:g} s resolves it" in table
