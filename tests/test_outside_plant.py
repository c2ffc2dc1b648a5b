"""A plant outside the agent (el_core.outside_plant): the agent's side and the plant's side of the
boundary, run as two objects exchanging states and commands, send the same samples bit for bit as
the in-node plant with the same engine and control period."""
import math

import pytest

from el_core.controller import ConsensusInput, ControllerGains
from el_core.follower import AgentSpec, FollowerCore, HeldInputs
from el_core.models.robots import robot
from el_core.models.urdf import Perturbation, UrdfSpec, build_model
from el_core.observer import EstimateSample, ObserverGains
from el_core.outside_plant import HeldPlant, OutsidePlantCore, PlantProtocolError, PlantState
from el_core.plant import SinusoidalDisturbance

PERIOD, SUBSTEPS = 0.01, 10


def _spec(engine: str, hold: int, limited: bool) -> AgentSpec:
    path, locked = robot("ur5")
    model = build_model(UrdfSpec(str(path), locked, Perturbation(viscous=(0.4,) * 6, coulomb=(0.8,) * 6),
                                 robot="ur5", armature=(0.1,)))
    q0 = (0.2, -1.0, 1.1, -0.4, 0.3, 0.1)
    limit = tuple(0.2 * x for x in model.effort_limits()) if limited else None
    return AgentSpec(3, model, q0, (0.0,) * 6, tuple(x + 0.2 for x in q0), (0.1,) * 6,
                     SinusoidalDisturbance.paper(3, 6), limit, engine, hold)


def _held(k: int) -> HeldInputs:
    target = tuple(2.0 * (0.3 * math.sin(0.1 * k + j) + 0.2) for j in range(6))
    leader = EstimateSample(tuple(0.3 * math.sin(0.05 * k + j) for j in range(6)), (0.05,) * 6)
    return HeldInputs(ConsensusInput(2.0, target), ((1.0, leader),))


GAINS = ControllerGains(0.2, 30.0, 4.0), ObserverGains(1.0, 5.0)


@pytest.mark.parametrize("engine", ["model", "mujoco"])
@pytest.mark.parametrize("hold", [SUBSTEPS, 5], ids=["period", "half-period"])
@pytest.mark.parametrize("limited", [False, True], ids=["unlimited", "rated"])
def test_an_outside_plant_sends_the_in_node_plants_samples_bit_for_bit(engine, hold, limited):
    spec = _spec(engine, hold, limited)
    in_node = FollowerCore(spec.agent_id, spec.model, spec.disturbance, spec.q0, spec.dq0, spec.r_hat0,
                           spec.v_hat0, *GAINS, PERIOD, SUBSTEPS, spec.effort_limit, engine, hold)
    agent, plant = OutsidePlantCore(spec, *GAINS, PERIOD, SUBSTEPS), HeldPlant(spec, PERIOD, SUBSTEPS)
    saturated = 0
    for k in range(60):
        expected = in_node.step(_held(k))
        n, tau = agent.begin_period(_held(k))
        while True:
            assert n == plant.state.n
            state = plant.apply(tau)
            saturated += state.effort != tau
            command = agent.take_state(state)
            if command is None:
                break
            n, tau = command
        assert agent.sample() == expected, f"step {k}"
    assert (saturated > 0) == limited


def test_the_agent_refuses_a_state_of_another_step_or_size():
    spec = _spec("model", 5, False)
    agent = OutsidePlantCore(spec, *GAINS, PERIOD, SUBSTEPS)
    agent.begin_period(_held(0))
    with pytest.raises(PlantProtocolError, match="awaited 1"):
        agent.take_state(PlantState(2, spec.q0, spec.dq0, (0.0,) * 6))
    with pytest.raises(PlantProtocolError, match="5 joints"):
        agent.take_state(PlantState(1, spec.q0[:5], spec.dq0[:5], (0.0,) * 5))
