"""The reference runs of the three paper scenarios reproduce the paper's claims (docs/experiment.md)."""
import json

import pytest

from el_experiment.metrics import metrics, summary
from el_experiment.reference import run_reference
from el_experiment.scenario import load_scenario
from conftest import SCENARIOS

pytestmark = [pytest.mark.slow]


@pytest.fixture(scope="module")
def paper_run():
    sc = load_scenario(SCENARIOS / "paper.yaml")
    traj = run_reference(sc)
    return sc, traj, dict(summary(traj, sc), mu=sc.controller.mu)


def claim(doc, cid):
    return next(c for c in doc["claims"] if c["id"] == cid)


def test_paper_claims_1_to_3(paper_run):
    sc, traj, _ = paper_run
    doc = metrics(traj, sc, "reference")
    for cid in (1, 2, 3):
        assert claim(doc, cid)["pass"], claim(doc, cid)
    per = doc["per_second"]
    assert len(per["err_q_max"]) == 40
    # The shape a reader of the paper expects: converged by 10 s, disturbed in [10, 20), back after.
    assert per["err_q_max"][9] < 0.05 * per["err_q_max"][0]
    assert max(per["err_rhat_max"][11:20]) > 10 * max(per["err_rhat_max"][2:10])
    assert per["err_rhat_max"][-1] < 0.02
    json.dumps(doc)


def test_mu4_claim_4(paper_run):
    sc = load_scenario(SCENARIOS / "paper_mu4.yaml")
    doc = metrics(run_reference(sc), sc, "reference", paper_run[2])
    assert claim(doc, 4)["pass"], claim(doc, 4)


def test_eps_claim_5(paper_run):
    sc = load_scenario(SCENARIOS / "paper_eps.yaml")
    doc = metrics(run_reference(sc), sc, "reference", paper_run[2])
    assert claim(doc, 5)["pass"], claim(doc, 5)
