"""A plant outside the agent (el_core.outside_plant): the agent's side and the plant's side of the
boundary, run as two objects exchanging states and commands, send the same samples bit for bit as
the in-node plant with the same engine and control period; the boundary's messages
(el_msgs_shim.plant_topics) are validated and tagged, and a plant's journal resumes it."""
import math

import pytest

from el_core.controller import ConsensusInput, ControllerGains
from el_core.follower import AgentSpec, FollowerCore, HeldInputs
from el_core.models.robots import robot
from el_core.models.urdf import Perturbation, UrdfSpec, build_model
from el_core.observer import EstimateSample, ObserverGains
from el_core.outside_plant import HeldPlant, OutsidePlantCore, PlantJournal, PlantProtocolError, PlantState
from el_core.plant import SinusoidalDisturbance
from el_msgs_shim.auth import Authenticator
from el_msgs_shim.errors import MessageError, Unauthenticated
from el_msgs_shim.plant_topics import PlantReading, command_label, decode_command, decode_plant_state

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


def _joint_states(names, q, dq, effort, stamp_ns=5_000_000):
    from el_msgs_shim.cdr import pack_joint_state
    return pack_joint_state(*divmod(stamp_ns, 1_000_000_000), "", names, q, dq, effort)


def test_joint_states_in_another_order_are_put_in_the_models_and_the_commands_follow_it():
    reading = decode_plant_state(_joint_states(["j2", "j1"], [2.0, 1.0], [20.0, 10.0], [0.2, 0.1]), ("j1", "j2"))
    assert reading == PlantReading(5_000_000, (1.0, 2.0), (10.0, 20.0), (0.1, 0.2), (1, 0))
    assert decode_plant_state(_joint_states(["j1", "j2"], [1.0, 2.0], [0.0, 0.0], []), ("j1", "j2")).effort == ()


@pytest.mark.parametrize(("names", "q", "dq", "effort", "why"), [
    (["shoulder", "elbow"], [1.0, 2.0], [0.0, 0.0], [], "joint names \\['shoulder', 'elbow'\\] are not the model's"),
    (["j1", "j1"], [1.0, 2.0], [0.0, 0.0], [], "are not the model's"),
    (["j1", "j2"], [1.0], [0.0, 0.0], [], "1 positions, 2 velocities and 0 efforts for 2 joints"),
    (["j1", "j2"], [1.0, 2.0], [0.0, 0.0], [1.0], "and 1 efforts for 2 joints"),
    (["j1", "j2"], [1.0, math.nan], [0.0, 0.0], [], "position has a NaN"),
    (["j1", "j2"], [1.0, 2.0], [math.inf, 0.0], [], "velocity has a NaN or infinite"),
])
def test_joint_states_that_are_not_the_arms_are_refused_naming_what(names, q, dq, effort, why):
    with pytest.raises(MessageError, match=why):
        decode_plant_state(_joint_states(names, q, dq, effort), ("j1", "j2"))


def test_a_command_carries_the_stamp_it_answers_and_the_runs_tag():
    keyed, stranger = Authenticator("k" * 32), Authenticator("x" * 32)
    label = command_label(keyed, 3, 7_000_000, [1.0, -2.0])
    assert label.startswith("t_ns=7000000#")
    assert decode_command(keyed, 3, label, [1.0, -2.0], 2) == (7_000_000, (1.0, -2.0))
    with pytest.raises(Unauthenticated):
        decode_command(keyed, 3, label, [1.0, -2.5], 2)       # the efforts are not the tagged ones
    with pytest.raises(Unauthenticated):
        decode_command(stranger, 3, label, [1.0, -2.0], 2)
    with pytest.raises(Unauthenticated):
        decode_command(keyed, 4, label, [1.0, -2.0], 2)       # another agent's topic
    assert decode_command(Authenticator(None), 3, "", [0.5, 0.5], 2) == (None, (0.5, 0.5))   # ros2_control's
    with pytest.raises(MessageError, match="label 'step 3' is not t_ns="):
        decode_command(Authenticator(None), 3, "step 3", [0.5, 0.5], 2)


def test_a_plant_journal_resumes_from_its_last_whole_record_and_answers_a_command_it_took(tmp_path):
    path = tmp_path / "plant_3.journal"
    journal = PlantJournal(path, 2, keep=8)
    for n in range(1, 5):
        journal.append(PlantState(n, (0.1 * n, 0.2), (0.0, 1.0 * n), (0.5, -0.5)), (float(n), 0.0))
    journal.close()
    with open(path, "ab") as f:
        f.write(b"\x01\x02\x03")   # a record cut by the death of the process
    again = PlantJournal(path, 2, keep=8)
    assert again.last == PlantState(4, (0.4, 0.2), (0.0, 4.0), (0.5, -0.5))
    assert again.answer(2, (3.0, 0.0)) == PlantState(3, (0.30000000000000004, 0.2), (0.0, 3.0), (0.5, -0.5))
    assert again.answer(2, (3.5, 0.0)) is None                 # not the command taken then
    assert again.answer(9, (3.0, 0.0)) is None
