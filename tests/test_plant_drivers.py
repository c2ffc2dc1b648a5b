"""The step drivers of an agent whose plant is outside it (el_core.plant_drivers), without ROS:
in lockstep, the round trips with a plant (el_core.outside_plant.HeldPlant) give the in-node
driver's samples bit for bit, and a repeated or an ahead state makes the agent send its last
command again; in realtime, stale states are named once and answered with zero effort."""
import numpy as np

from conftest import SCENARIOS
from el_core.drivers import LockstepDriver
from el_core.inbox import Inbox, Topology
from el_core.outside_plant import HeldPlant, OutsidePlantCore, PlantState
from el_core.plant_drivers import LockstepPlantDriver, RealtimePlantDriver
from el_experiment.overrides import load_scenario_with
from el_experiment.reference import make_follower, run_reference

MS = 1_000_000


def _scenario(seconds=0.03):
    return load_scenario_with(SCENARIOS / "robots" / "paper_urdf.yaml", ["plant.process=separate"]).with_duration(
        seconds)


def _feed(drv, sc, ref, k, me):
    for c, i in enumerate(sc.agent_ids):
        if i != me:
            drv.on_estimate(i, k, tuple(ref.r_hat[k, c]), tuple(ref.v_hat[k, c]))
            drv.on_state(i, k, tuple(ref.q[k, c]), tuple(ref.dq[k, c]))
    drv.on_leader(k, tuple(ref.q0[k]), tuple(ref.dq0[k]))


def _topology(sc):
    return Topology(0, -1, tuple(sc.topology.sensing_edges(0)), tuple(sc.topology.estimate_edges(0)))


def test_lockstep_round_trips_with_a_plant_give_the_in_node_drivers_samples_and_lost_commands_are_sent_again():
    sc = _scenario()
    ref = run_reference(sc)
    spec = next(a for a in sc.agents if a.agent_id == 3)
    plant = HeldPlant(spec, sc.period_s, sc.substeps)
    sent, emitted, in_node = [], [], []
    drv = LockstepPlantDriver(OutsidePlantCore(spec, sc.controller, sc.observer, sc.period_s, sc.substeps),
                              sc.n_steps, sc.controller.mu, emitted.append, lambda: None,
                              Inbox(3, sc.period_ns, horizon=80), lambda n, tau: sent.append((n, tau)))
    plain = LockstepDriver(make_follower(sc, 3), sc.n_steps, sc.controller.mu, in_node.append, lambda: None,
                           Inbox(3, sc.period_ns, horizon=80))
    for d in (drv, plain):
        d.on_topology(_topology(sc))
        d.begin()
    for k in range(sc.n_steps):
        _feed(plain, sc, ref, k, 3)
        _feed(drv, sc, ref, k, 3)
        n, tau = sent[-1]
        assert n == plant.state.n == k
        if k == 5:   # the command was lost: the plant sends its state again, the agent its command
            drv.on_plant(plant.state)
            assert sent[-1] == (n, tau) and len(sent) == k + 2
        drv.on_plant(plant.apply(tau))
    assert emitted == in_node and drv.report()["plant"]["commands_sent_again"] == 1
    assert np.array_equal([s.q for s in emitted], ref.q[1:, sc.agent_ids.index(3)])


def test_realtime_stale_states_are_named_once_and_answered_with_zero_effort():
    sc = _scenario(0.05)
    spec = next(a for a in sc.agents if a.agent_id == 2)
    epoch, sent, said, emitted = 1_000 * MS, [], [], []
    drv = RealtimePlantDriver(OutsidePlantCore(spec, sc.controller, sc.observer, sc.period_s, sc.substeps),
                              sc.n_steps, sc.controller.mu, emitted.append, lambda: None, sc.period_ns, 5, epoch,
                              lambda n, tau: sent.append((n, tau)), 5, said.append)
    drv.on_topology(_topology(sc))
    drv.begin()
    state = PlantState(0, spec.q0, spec.dq0, (0.0, 0.0))
    drv.on_plant(state, epoch)
    drv.tick(epoch + MS // 2)
    assert sent[-1][1] != (0.0, 0.0) and said == []          # a fresh state: the law's torque
    for t in (3, 8, 9, 10):                                    # no state since t = 0: stale after 5 ms
        drv.tick(epoch + t * MS)
    assert [tau for _, tau in sent[2:]] == [(0.0, 0.0)] * 3 and len(said) == 1
    assert "no joint_states younger than 0.005 s" in said[0]
    drv.on_plant(PlantState(0, spec.q0, spec.dq0, (1.0, 1.0)), epoch + 11 * MS)
    drv.tick(epoch + 11 * MS)
    assert sent[-1][1] != (0.0, 0.0) and drv.report()["realtime"]["stale_plant_commands"] == 3
    assert [s.k for s in emitted] == list(range(1, 12))
