"""The reference runs of the three paper scenarios reproduce the paper's claims (docs/experiment.md)."""
import json
import math
from concurrent.futures import ProcessPoolExecutor

import pytest

from conftest import SCENARIOS
from el_experiment.metrics import claims, metrics, summary
from el_experiment.reference import run_reference
from el_experiment.scenario import load_scenario
from sysutil import el

pytestmark = [pytest.mark.slow]


VARIANTS = SCENARIOS / "variants"


def _reference_of(path):
    sc = load_scenario(path)
    return sc, run_reference(sc)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Every 40 s reference run this module checks, two at a time (one per core), longest first:
    the gains the theory designs, the three ablations, the paper's three scenarios."""
    designed = tmp_path_factory.mktemp("designed") / "designed.yaml"
    res = el("gains", SCENARIOS / "paper.yaml", "--design", "--out", designed, timeout=120)
    assert res.returncode == 0, res.stderr
    paths = {"designed": designed, **{n: VARIANTS / f"paper_{n}.yaml" for n in ("beta0", "eta0", "blind_observer")},
             "mu4": SCENARIOS / "paper_mu4.yaml", "eps": SCENARIOS / "paper_eps.yaml", "paper": SCENARIOS / "paper.yaml"}
    with ProcessPoolExecutor(max_workers=2) as pool:
        futures = {n: pool.submit(_reference_of, p) for n, p in paths.items()}
        return {n: f.result() for n, f in futures.items()}


@pytest.fixture(scope="module")
def paper_run(runs):
    sc, traj = runs["paper"]
    return sc, traj, dict(summary(traj, sc), mu=sc.controller.mu)


def claim(doc, cid):
    return next(c for c in doc["claims"] if c["id"] == cid)


def test_paper_run_holds_claims_1_to_3(paper_run):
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


def test_mu_4_run_holds_claim_4_against_the_paper_run(runs, paper_run):
    sc, traj = runs["mu4"]
    doc = metrics(traj, sc, "reference", paper_run[2])
    assert claim(doc, 4)["pass"], claim(doc, 4)


def test_continuous_law_run_holds_claim_5(runs, paper_run):
    sc, traj = runs["eps"]
    doc = metrics(traj, sc, "reference", paper_run[2])
    assert claim(doc, 5)["pass"], claim(doc, 5)


def test_designed_scenario_tracks_the_leader_in_the_reference_run(runs):
    """Claims 1 and 3 with the gains the theory gives (scripts/el gains --design), over the whole
    40 s experiment (the observers need until about t = 33 s to re-converge after G_B returns at 20 s)."""
    sc, traj = runs["designed"]
    assert sc.controller.mu != 1.5 or sc.controller.beta != 25.0      # the design changed the gains
    result = {c["id"]: c for c in claims(traj, sc)}
    assert result[1]["pass"], result[1]
    assert result[3]["pass"], result[3]


# -- the claims discriminate: each ablation fails the claims that must catch it --

@pytest.fixture(scope="module")
def ablations(runs):
    return {n: (*runs[n], metrics(runs[n][1], runs[n][0], "reference")) for n in ("beta0", "eta0", "blind_observer")}


def test_no_robust_term_fails_claims_1_and_3(ablations):
    doc = ablations["beta0"][2]
    assert claim(doc, 1)["pass"] is False and claim(doc, 3)["pass"] is False
    assert claim(doc, 1)["measured"] > 2 * 0.02      # ten times the paper run's 0.0084
    assert not any(c["claimed"] for c in doc["claims"])


def test_no_consensus_term_fails_claim_2(ablations):
    doc = ablations["eta0"][2]
    assert claim(doc, 2)["pass"] is False
    # Without the consensus term nothing holds the agents (no finite bound), and they drift far.
    assert claim(doc, 2)["threshold"] == math.inf and math.isnan(claim(doc, 2)["margin"])
    assert claim(doc, 2)["measured"] > 4 * 4.35     # the paper gains' bound


def test_observer_deaf_to_g_b_fails_claims_1_and_3_through_its_estimates(ablations):
    doc = ablations["blind_observer"][2]
    c3 = claim(doc, 3)
    assert claim(doc, 1)["pass"] is False and c3["pass"] is False
    assert c3["detail"]["err_rhat_tail_max"] > c3["detail"]["observer_tol_r"]
    assert c3["detail"]["err_vhat_tail_max"] > c3["detail"]["observer_tol_v"]


def test_claim_4_rejects_the_no_robust_term_run_as_if_it_were_the_mu_4_run(ablations, paper_run):
    """beta = 0 also has a smaller ball and a small ||dq~|| / ||q~||; it does not converge later."""
    sc, traj, _ = ablations["beta0"]
    as_mu4 = sc.__class__(**{**sc.__dict__, "controller": sc.controller.__class__(4.0, 16.0, 0.0, None)})
    c4 = claim(metrics(traj, as_mu4, "reference", paper_run[2]), 4)
    assert c4["detail"]["outage_ball_ratio"] < 0.95            # the ball part alone would pass it
    assert c4["detail"]["settle_q_s"] < 1.5 * c4["detail"]["baseline_settle_q_s"]
    assert c4["pass"] is False


def test_paper_run_observers_reconverge_within_their_tolerance(paper_run):
    sc, traj, _ = paper_run
    c3 = claim(metrics(traj, sc, "reference"), 3)
    times = c3["detail"]["observer_reconvergence_s"]
    # After 10 s blind, r_hat is several rad off and closes at omega1 = 1 rad/s: about 8 s, before
    # the claim's last-5-s window.
    assert len(times) == 5 and all(1.0 < t < 15.0 for t in times), times
    assert c3["detail"]["err_vhat_tail_max"] <= c3["detail"]["observer_tol_v"]


@pytest.mark.cli
def test_floor_study_writes_its_table_and_figure(tmp_path):
    res = el("study", "floor", "paper", "--duration", "0.2", "--out", tmp_path, timeout=300)
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / "floor.json").read_text())
    rows = doc["rows"]
    assert len(rows) == 9 and {r["physics_step_s"] for r in rows} == {1e-4, 5e-5, 2.5e-5}
    assert all(r["rms_err_q"] > 0 for r in rows)
    assert (tmp_path / "floor.csv").read_text().count("\n") == 10
    assert (tmp_path / "floor.png").read_bytes().startswith(b"\x89PNG")
