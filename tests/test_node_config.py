"""The nodes' configurations (el_core.node_config): what the launcher writes from a scenario is
exactly the table each node declares, and reading it back gives the scenario's own objects."""
import pytest

from conftest import ROOT
from el_bringup.nodes import bridge_spec, events_spec, node_specs, watch_spec
from el_core.helper_config import BridgeConfig, EventsConfig, RecorderConfig, WatchConfig
from el_core.node_config import (
    AGENT_PARAMETERS,
    LEADER_PARAMETERS,
    TOPOLOGY_PARAMETERS,
    AgentConfig,
    LeaderConfig,
    TopologyConfig,
    live_gains_reason,
)
from el_core.params import RANGES
from el_experiment.scenario import load_scenario

SCENARIOS = ROOT / "scenarios"


@pytest.mark.parametrize("name", ["paper", "paper_eps", "paper_200hz"])
def test_agent_parameters_from_a_scenario_are_the_declared_table_and_read_back_equal(tmp_path, name):
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    agents = [s for s in node_specs(sc, "lockstep", tmp_path, record=True) if s.module == "el_agent.agent_node"]
    assert len(agents) == len(sc.agents)
    for spec, a in zip(agents, sc.agents):
        assert set(spec.params) == {p.name for p in AGENT_PARAMETERS}
        cfg = AgentConfig.from_parameters(spec.params)
        assert cfg.parameters() == spec.params
        assert cfg.agent == a
        assert (cfg.controller, cfg.observer, cfg.schedule) == (sc.controller, sc.observer, sc.topology)
        assert cfg.steps == sc.n_steps


def test_every_parameter_default_is_in_its_range():
    for p in AGENT_PARAMETERS:
        if p.range_key is not None:
            values = p.default if isinstance(p.default, list) else [p.default]
            assert all(RANGES[p.range_key].reason(v) is None for v in values), p.name
        elif p.low is not None and not isinstance(p.default, bool):
            assert p.low <= p.default <= p.high, p.name


@pytest.mark.parametrize("change, reason", [({"mu": -1.0}, "mu: "), ({"beta": "x"}, "beta must be a number"),
                                            ({"epsilon": 0}, None), ({"omega2": True}, "omega2 must be a number")])
def test_live_gains_are_checked_by_the_loaders_ranges(change, reason):
    values = {**dict(mu=1.5, eta=16.0, beta=25.0, epsilon=0.5, omega1=1.0, omega2=5.0), **change}
    why = live_gains_reason(values)
    assert (why is None) if reason is None else why.startswith(reason)


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_leader_and_topology_parameters_are_their_declared_tables_and_read_back_equal(tmp_path, mode):
    sc = load_scenario(SCENARIOS / "paper.yaml")
    specs = {s.name: s for s in node_specs(sc, mode, tmp_path, record=True, topology_requests=("12.5 hold on",))}
    for name, table, config in (("leader", LEADER_PARAMETERS, LeaderConfig),
                                ("topology_manager", TOPOLOGY_PARAMETERS, TopologyConfig)):
        params = specs[name].params
        assert set(params) == {p.name for p in table}, name
        assert config.from_parameters(params).parameters() == params, name
    leader = LeaderConfig.from_parameters(specs["leader"].params)
    assert leader.trajectory == sc.leader and leader.steps == sc.n_steps
    topology = TopologyConfig.from_parameters(specs["topology_manager"].params)
    assert topology.schedule == sc.topology and [r.text() for r in topology.requests] == ["12.5 hold on"]


def test_the_helper_nodes_parameters_are_their_declared_tables_and_read_back_equal(tmp_path):
    sc = load_scenario(SCENARIOS / "paper.yaml")
    recorder = next(s for s in node_specs(sc, "lockstep", tmp_path, record=True) if s.name == "recorder")
    for spec, config in ((recorder, RecorderConfig), (watch_spec(sc, "realtime", tmp_path, True, ["agent_1"]), WatchConfig),
                         (events_spec(tmp_path), EventsConfig), (bridge_spec(sc, "lockstep", tmp_path, 9001), BridgeConfig)):
        assert set(spec.params) == {p.name for p in config.table()}, spec.name
        back = config.from_parameters(spec.params)
        assert back.parameters() == spec.params, spec.name
        for p in config.table():
            if p.low is not None and not isinstance(p.default, (bool, list)):
                assert p.low <= p.default <= p.high, (spec.name, p.name)
    assert RecorderConfig.from_parameters(recorder.params).agent_ids == tuple(sc.agent_ids)
    assert BridgeConfig.from_parameters(bridge_spec(sc, "lockstep", tmp_path, 9001).params).port == 9001
