"""Tier 1: the scenario loader refuses each kind of bad input with its own message."""
import copy
import math

import pytest
import yaml

from conftest import SCENARIOS
from el_experiment.scenario import ScenarioError, load_scenario, parse_scenario

PAPER = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())


def mutated(change):
    data = copy.deepcopy(PAPER)
    change(data)
    return data


def setitem(path, value):
    def change(d):
        node = d
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return change


CASES = [
    ("unknown top key", setitem(["durations"], 3.0), "durations", "unknown key"),
    ("unknown agent key", setitem(["agents", 0, "mass"], 1.0), "agents[0].mass", "unknown key"),
    ("wrong q0 length", setitem(["agents", 1, "q0"], [0.1, 0.2, 0.3]), "agents[1].q0", "must have 2 entries"),
    ("negative gain", setitem(["controller", "beta"], -1.0), "controller.beta", "must be in [0, 10000] N m"),
    ("negative period", setitem(["communication_period_s"], -0.001), "communication_period_s",
     "must be in [1e-05, 1] s"),
    ("physics does not divide", setitem(["physics_step_s"], 0.0003), "physics_step_s", "does not divide"),
    ("NaN", setitem(["agents", 2, "dq0"], [float("nan"), 0.0]), "agents[2].dq0[0]", "must be finite"),
    ("infinite", setitem(["controller", "mu"], float("inf")), "controller.mu", "must be finite"),
    ("no spanning tree", setitem(["graphs", "sensing", 1], [[0, 2], [2, 1], [1, 3], [4, 5], [5, 4]]),
     "graphs.sensing[1]", "no directed spanning tree"),
    ("edge into leader", setitem(["graphs", "estimate", 0, 0], [1, 0]), "graphs.estimate[0][0]", "enters the leader"),
    ("unknown agent in graph", setitem(["graphs", "sensing", 0, 4], [4, 9]), "graphs.sensing[0][4][1]",
     "not one of the scenario's agents"),
    ("non-positive arm parameter", setitem(["agents", 0, "arm", "m1"], -0.5), "agents[0].arm.m1", "must be in (0, 1000]"),
    ("gain the nodes refuse", setitem(["controller", "mu"], 2e6), "controller.mu", "must be in (0, 10000] s"),
    ("period the nodes refuse", setitem(["communication_period_s"], 5e-7), "communication_period_s",
     "must be in [1e-05, 1] s"),
    ("huge initial velocity", setitem(["agents", 0, "dq0"], [1e200, 0.0]), "agents[0].dq0[0]",
     "must be in [-1000, 1000] rad/s"),
    ("unsafe name", setitem(["name"], "../../../x"), "name", "it names the run directory"),
    ("too many generated agents", lambda d: (d.pop("agents"), d.pop("graphs"), d.update(generate={"agents": 100000,
                                                                                                   "seed": 1})),
     "generate.agents", "at most 200"),
    ("run too long to keep", setitem(["duration_s"], 1.0e7), "duration_s", "holds at most 10000000"),
    ("switching faster than sampling", setitem(["switching", "period_s"], 0.0005), "switching.period_s",
     "shorter than the communication period"),
    ("unknown leader", setitem(["leader"], {"type": "spiral"}), "leader.type", "unknown trajectory"),
]


@pytest.mark.parametrize("name,change,field,reason", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_refused_with_its_own_message(tmp_path, name, change, field, reason):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(mutated(change)))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(path) in str(info.value)
    assert info.value.field == field
    assert reason in info.value.reason


def test_each_kind_of_bad_scenario_has_its_own_message():
    reasons = set()
    for _, change, _, _ in CASES:
        try:
            parse_scenario(mutated(change), "x.yaml")
        except ScenarioError as exc:
            reasons.add(exc.reason.split(",")[0][:40])
    # Ranges share their wording ("must be in [a, b] unit"); the kinds of mistake differ.
    assert len(reasons) >= len(CASES) - 6


def test_paper_scenarios_load_exactly():
    sc = load_scenario(SCENARIOS / "paper.yaml")
    assert sc.duration_s == 40.0 and sc.period_ns == 1_000_000 and sc.substeps == 10
    assert (sc.controller.mu, sc.controller.eta, sc.controller.beta, sc.controller.epsilon) == (1.5, 16.0, 25.0, None)
    assert sc.agent(4).model.I2 == 0.5 and sc.agent(4).q0 == (-2.0, -2.0)
    assert [len(g.edges) for g in sc.topology.sensing] == [5, 6, 6]
    assert all(e.weight == 5.0 for g in sc.topology.estimate for e in g.edges)
    assert load_scenario(SCENARIOS / "paper_mu4.yaml").controller.mu == 4.0
    assert load_scenario(SCENARIOS / "paper_eps.yaml").controller.epsilon == 0.5


def test_generated_network_is_valid_and_seeded():
    data = {k: PAPER[k] for k in ("duration_s", "communication_period_s", "physics_step_s", "controller",
                                  "observer", "leader", "switching", "outages")}
    data["generate"] = {"agents": 12, "seed": 7}
    a, b = parse_scenario(data), parse_scenario(copy.deepcopy(data))
    assert len(a.agents) == 12 and a.agents == b.agents
    assert all(g.has_leader_spanning_tree() for g in a.topology.sensing)
    data["generate"]["seed"] = 8
    assert parse_scenario(data).agents != a.agents
    assert not math.isnan(a.agents[0].model.m1)
