"""Actuators with ratings: the applied torque saturates at each joint's effort limit and the
commanded one is kept beside it (el_core.follower), the scenario gives the ratings, the journal
and the metrics carry both, and the gain tool's torque check against a case worked by hand."""
import copy
import math

import pytest
import yaml

from conftest import SCENARIOS
from el_core.controller import ConsensusInput, ControllerGains
from el_core.follower import FollowerCore, HeldInputs, joint_substeps, limited_substeps, urdf_substeps
from el_core.journal import SampleJournal, journal_arrays
from el_core.models import TwoLinkArm
from el_core.observer import EstimateSample, ObserverGains
from el_core.plant import SinusoidalDisturbance
from el_experiment.actuator_limits import (
    BETA_SHARE,
    STEP_PER_DAMPING_TIME,
    TARGET_PHYSICS_STEP_S,
    TRACKING_TOLERANCE_RAD,
    design_within_limits,
    invariant_bound,
    torques_at_start,
)
from el_experiment.gain_design import Gains, initial_bounds
from el_experiment.gains import scenario_theory
from el_experiment.metrics import actuation
from el_experiment.reference import run_reference
from el_experiment.scenario import ScenarioError, load_scenario, parse_scenario

PAPER = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
ARM = TwoLinkArm(m1=0.5, m2=0.5, l1=0.5, l2=0.5, lc1=0.25, lc2=0.25, I1=0.1, I2=0.1)
GAINS = ControllerGains(1.5, 16.0, 25.0)


def _core(limit):
    return FollowerCore(1, ARM, SinusoidalDisturbance.paper(1), (1.0, -0.5), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0),
                        GAINS, ObserverGains(1.0, 5.0), 1e-3, 10, effort_limit=limit)


def _held():
    return HeldInputs(ConsensusInput(5.0, (0.0, 0.0)), ((5.0, EstimateSample((0.0, 0.0), (0.0, 0.0))),))


def test_the_applied_torque_saturates_at_the_rating_and_the_commanded_is_kept():
    core = _core((10.0, 4.0))
    for _ in range(50):
        s = core.step(_held())
        assert all(abs(e) <= lim * (1 + 1e-12) for e, lim in zip(s.effort, (10.0, 4.0)))
    # The law asks far more than the ratings from 1 rad away (eta w |q| + beta = 105 N m).
    assert abs(s.commanded[0]) > 10.0 and abs(s.commanded[1]) > 4.0
    assert _core(None).sample().commanded == ()


def test_a_torque_within_its_rating_is_applied_bit_for_bit():
    args = (ARM, SinusoidalDisturbance.paper(2), (0.3, -0.2), (0.1, 0.4), (0.0, 0.0), (0.0, 0.0),
            ConsensusInput(5.0, (0.1, 0.2)), GAINS, 0.0, 1e-4, 10)
    q, dq, applied = joint_substeps(*args)
    q2, dq2, applied2, commanded = limited_substeps(args[0], args[1], (1e6, 1e6), *args[2:])
    assert (q, dq, applied) == (q2, dq2, applied2) and commanded == applied


def test_a_limited_agents_journal_holds_the_commanded_torque_and_resumes_it(tmp_path):
    core = _core((10.0, 4.0))
    journal = SampleJournal(tmp_path / "a.journal", 1, 2, limited=True)
    journal.append(core.sample())
    for _ in range(3):
        journal.append(core.step(_held()))
    journal.close()
    again = SampleJournal(tmp_path / "a.journal", 1, 2, limited=True)
    assert again.past[-1] == core.sample()
    arrays = journal_arrays(tmp_path / "a.journal", 2, limited=True)
    assert arrays["commanded"][-1].tolist() == list(core.sample().commanded)
    resumed = _core((10.0, 4.0))
    resumed.resume(again.past[-1])
    assert resumed.step(_held()) == core.step(_held())


def _with_agent_0(**fields):
    data = copy.deepcopy(PAPER)
    data["agents"][0].update(fields)
    return data


def test_the_scenario_gives_ratings_and_the_two_link_arm_has_none_by_default():
    assert parse_scenario(PAPER).agents[0].effort_limit is None
    assert parse_scenario(_with_agent_0(effort_limit=[20, 5])).agents[0].effort_limit == (20.0, 5.0)
    ur = load_scenario(SCENARIOS / "robots" / "ur_team.yaml")
    assert ur.agent(2).effort_limit == (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)   # the UR5 URDF's <limit effort>


@pytest.mark.parametrize("fields, where, why", [
    ({"effort_limit": [20, -1]}, "agents[0].effort_limit[1]", "positive"),
    ({"effort_limit": [20]}, "agents[0].effort_limit", "2 entries"),
    ({"limits": "urdf"}, "agents[0].limits", "the two-link arm has no URDF"),
    ({"limits": "soft"}, "agents[0].limits", "one of urdf, none"),
    ({"limits": "none", "effort_limit": [1, 1]}, "agents[0].effort_limit", "not limits: none"),
])
def test_bad_ratings_are_one_line_naming_the_field(fields, where, why):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(_with_agent_0(**fields), "x.yaml")
    assert where in str(err.value) and why in str(err.value)


def test_the_metrics_give_the_saturated_share_and_the_peaks():
    data = _with_agent_0(effort_limit=[20, 5])
    data["duration_s"] = 0.5
    sc = parse_scenario(data)
    doc = actuation(run_reference(sc), sc)
    first, second = doc["agent_1"], doc["agent_2"]
    assert first["effort_limit"] == [20.0, 5.0] and 0 < first["saturated_share"][1] <= 1
    assert first["peak_applied"][1] <= 5.0 * (1 + 1e-12) < first["peak_commanded"][1]
    assert second["effort_limit"] is None and second["saturated_share"] == [0.0, 0.0]


def test_the_torque_at_the_start_is_the_law_at_the_initial_state_worked_by_hand():
    sc = load_scenario(SCENARIOS / "paper.yaml")
    gains = Gains(1.5, 16.0, 25.0, 5.0, 1.0)
    a = sc.agent(1)
    # Agent 1's G_A,1 in-edges at t = 0, from the scenario's first sensing graph.
    edges = [e for e in sc.topology.sensing_edges(0) if e.target == 1]
    q0, dq0 = sc.leader.position(0.0), sc.leader.velocity(0.0)
    states = {0: (q0, dq0), **{b.agent_id: (b.q0, b.dq0) for b in sc.agents}}
    want = []
    for k in range(2):
        linear = sum(e.weight * ((a.q0[k] - states[e.source][0][k]) + 1.5 * (a.dq0[k] - states[e.source][1][k]))
                     for e in edges)
        s = (a.q0[k] - a.r_hat0[k]) + 1.5 * (a.dq0[k] - a.v_hat0[k])
        want.append(abs(-16.0 * linear - 25.0 * math.copysign(1.0, s) if s else -16.0 * linear))
    assert torques_at_start(sc, gains)[1] == pytest.approx(tuple(want), rel=1e-12)


def test_the_bound_over_the_run_follows_its_formula():
    sc = load_scenario(SCENARIOS / "paper.yaml")
    theory, gains = scenario_theory(sc), Gains(1.5, 16.0, 25.0, 5.0, 1.0)
    ib = [initial_bounds(theory.bounds, g, gains.eta, theory.options) for g in theory.graphs]
    x, y = max(b.x_cal for b in ib), max(b.y_cal for b in ib)
    reach = max(sum(e.weight * (1 if e.source == 0 else 2) for e in g.in_edges(3)) for g in sc.topology.sensing)
    assert invariant_bound(sc, theory, gains)[3] == pytest.approx(16.0 * reach * (x + 1.5 * y) + 25.0, rel=1e-12)


def test_gains_within_the_ratings_follow_the_stated_rules():
    data = copy.deepcopy(PAPER)
    for item in data["agents"]:
        item["effort_limit"] = [10.0, 6.0]
    sc = parse_scenario(data)
    fitted = design_within_limits(sc, Gains(5.0, 1e4, 1e3, 5.0, 1.0))
    assert fitted.beta == BETA_SHARE * 6.0
    weights = {a.agent_id: [sum(e.weight for e in g.in_edges(a.agent_id)) for g in sc.topology.sensing]
               for a in sc.agents}
    # Stiffness: the largest gravity bound, less beta, held at the tolerance through the smallest in-weight.
    need = max((a.model.bounds().k_g - fitted.beta) / (min(weights[a.agent_id]) * TRACKING_TOLERANCE_RAD)
               for a in sc.agents)
    assert 1.0 < need <= fitted.eta <= need * 1.01
    # Damping: resolved at the target step on every arm, as the reference experiment resolves its own.
    for a in sc.agents:
        tau = a.model.bounds().k_m / (fitted.eta * fitted.mu * max(weights[a.agent_id]))
        assert STEP_PER_DAMPING_TIME * tau >= TARGET_PHYSICS_STEP_S
    assert design_within_limits(parse_scenario(PAPER), Gains(5.0, 1e4, 1e3, 5.0, 1.0)).beta == 1e3   # no ratings


@pytest.mark.parametrize("name, agent, epsilon", [("seven_joint_team", 5, None), ("seven_joint_team", 2, 0.5),
                                                   ("ur_team", 4, None)])
def test_the_fused_urdf_step_is_the_generic_one_bit_for_bit(name, agent, epsilon):
    """Friction (agent 5 of the 7-joint team), the continuous law, a payload; limited or not."""
    a = load_scenario(SCENARIOS / "robots" / f"{name}.yaml").agent(agent)
    p = a.model.dof
    law = ControllerGains(0.1, 1440.0, 6.0, epsilon)
    consensus = ConsensusInput(10.0, tuple(0.3 * k for k in range(p)))
    for limit in (a.effort_limit, None):
        args = (a.model, a.disturbance, a.q0, a.dq0, tuple([0.2] * p), tuple([-0.1] * p), consensus, law, 0.7,
                5e-5, 20)
        fused = urdf_substeps(args[0], args[1], limit, *args[2:])
        if limit is None:
            q, dq, applied = joint_substeps(*args)
            assert fused == (q, dq, applied, applied)
        else:
            assert fused == limited_substeps(args[0], args[1], limit, *args[2:])
            assert fused[2] != fused[3]   # the gains saturate this arm: the check covers the clipping
