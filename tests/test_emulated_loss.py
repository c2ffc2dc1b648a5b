"""Loss emulated in the reference run (el_core.delay.LinkLoss, the scenario's ``loss`` block):
each receiver holds the last sample it got of each sender, the same seed loses the same samples,
a distributed run refuses it (its loss is its links'), and a sweep's seed draws the pattern."""
import numpy as np
import pytest

from conftest import SCENARIOS
from el_core.delay import NO_DELAY, LinkDelay, LinkLoss, LossyReceivers
from el_core.follower import AgentSample
from el_experiment.overrides import load_scenario_with
from el_experiment.reference import run_reference
from el_experiment.scenario import ScenarioError
from el_experiment.sweep import seed_sets
from sysutil import el

PAPER = SCENARIOS / "paper.yaml"


def _sample(j: int, k: int) -> AgentSample:
    x = (float(k), float(j))
    return AgentSample(j, k, x, x, (0.0, 0.0), x, x)


def test_a_lost_sample_leaves_the_last_one_received_and_each_link_draws_its_own():
    loss = LinkLoss(50.0, seed=3)
    steps = 40
    receivers = LossyReceivers(loss, steps)
    lost = {(i, j): loss.lost(i, j, steps) for i in (1, 2) for j in (0, 1, 2)}
    assert not any(d[0] for d in lost.values()) and 0.3 < np.mean(lost[1, 0][1:]) < 0.7
    assert not np.array_equal(lost[1, 0], lost[2, 0])          # each link its own draws
    held = {(i, j): 0 for i in (1, 2) for j in (0, 1, 2)}
    for k in range(steps + 1):
        for i in (1, 2):
            got = receivers.used(i, {j: _sample(j, k) for j in (0, 1, 2)}, k, 1e-3, NO_DELAY)
            for j in (0, 1, 2):
                if j == i or not lost[i, j][k]:
                    held[i, j] = k
                assert got[j].k == held[i, j], (i, j, k)   # its own sample is never lost
    assert np.array_equal(LinkLoss(50.0, seed=3).lost(1, 0, steps), lost[1, 0])      # the same seed, the same loss
    assert not np.array_equal(LinkLoss(50.0, seed=4).lost(1, 0, steps), lost[1, 0])
    compensated = LossyReceivers(LinkLoss(99.0), 5)
    compensated.used(1, {2: _sample(2, 0)}, 0, 1e-3, LinkDelay(0, True))
    late = compensated.used(1, {2: _sample(2, 3)}, 3, 1e-3, LinkDelay(0, True))[2]
    assert late.k == 0 and late.q == (0.0 + 3e-3 * 0.0, 2.0 + 3e-3 * 2.0)      # carried forward by its age


def test_emulated_loss_changes_the_reference_run_and_repeats_with_its_seed():
    plain = run_reference(load_scenario_with(PAPER).with_duration(0.3))
    none = run_reference(load_scenario_with(PAPER, ["loss={percent: 0}"]).with_duration(0.3))
    lossy = [run_reference(load_scenario_with(PAPER, [f"loss={{percent: 30, seed: {s}}}"]).with_duration(0.3))
             for s in (1, 1, 2)]
    assert np.array_equal(none.q, plain.q)
    assert np.array_equal(lossy[0].q, lossy[1].q) and not np.array_equal(lossy[0].q, plain.q)
    assert not np.array_equal(lossy[0].q, lossy[2].q)


def test_bad_loss_fields_are_one_line_and_a_seed_draws_the_pattern():
    for sets, said in ((["loss={percent: 100}"], "loss.percent: must be below 100"),
                       (["loss={percent: -1}"], "loss.percent"), (["loss={percent: 5, seed: -1}"], "loss.seed"),
                       (["loss={percent: 5, burst: 2}"], "loss.burst: unknown key")):
        with pytest.raises(ScenarioError) as err:
            load_scenario_with(PAPER, sets)
        assert said in str(err.value) and "\n" not in str(err.value)
    assert "loss.seed=7" in seed_sets(str(PAPER), ["loss={percent: 10}"], 7)
    assert not any(s.startswith("loss") for s in seed_sets(str(PAPER), [], 7))


@pytest.mark.cli
def test_a_distributed_run_refuses_emulated_loss():
    res = el("run", "paper", "--set", "loss={percent: 10}", "--duration", "0.2", "--no-record", timeout=120)
    assert res.returncode == 1 and "loss.percent = 10 is emulated in the reference run" in res.stderr
