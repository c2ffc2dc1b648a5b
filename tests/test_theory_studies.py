"""The theory as a tool: exactness by refinement, the gain study around a certified boundary,
and every claim's margin against its threshold."""
import json
import math

import numpy as np
import pytest
import yaml

from conftest import SCENARIOS
from el_bringup.studies.presets import run_preset
from el_experiment import presets
from el_experiment.exactness import fitted_order
from el_experiment.gain_study import boundaries
from el_experiment.metrics import metrics, summary
from el_experiment.reference import run_reference
from el_experiment.scenario import parse_scenario
from el_experiment.sweep import SweptField


def _settled_paper(folder, duration: float = 6.0):
    """The paper's network started on the leader (no transient) and without the outage: the
    tail error is the sampled sign law's floor alone. Its file's path and the scenario."""
    raw = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    sc = parse_scenario(raw, "paper")
    q0, dq0 = list(sc.leader.position(0.0)), list(sc.leader.velocity(0.0))
    for a in raw["agents"]:
        a.update(q0=q0, dq0=dq0, r_hat0=q0, v_hat0=dq0)
    raw.pop("outages", None)
    raw.update(duration_s=duration, expect_claims=[1], name="paper_settled")
    path = folder / "paper_settled.yaml"
    path.write_text(json.dumps(raw))   # JSON is YAML, and has no aliases for the shared lists
    return str(path), parse_scenario(raw, str(path))


def _quiet(line: str) -> None:
    pass


def test_the_fitted_order_is_the_slope_of_the_floor_against_the_step():
    assert fitted_order([1e-4, 5e-5, 2.5e-5], [4e-2, 2e-2, 1e-2]) == pytest.approx(1.0)
    assert fitted_order([1e-4, 5e-5], [3e-2, 3e-2]) == pytest.approx(0.0)
    assert math.isnan(fitted_order([1e-4, 5e-5], [0.0, 1.0]))


@pytest.mark.slow
def test_refinement_calls_the_sign_law_exact_and_a_law_without_it_biased(tmp_path):
    path, sc = _settled_paper(tmp_path)
    exact = run_preset(presets.exact_preset(sc, tmp_path / "exact"), path, tmp_path / "exact", None, 2, say=_quiet)
    assert exact.exact and exact.order > 0.5 and exact.floors[0] > exact.floors[-1]
    no_sign = presets.exact_preset(sc, tmp_path / "biased", [SweptField("controller.beta", (0.0,))])
    biased = run_preset(no_sign, path, tmp_path / "biased", None, 2, say=_quiet)
    # Without the sign term gravity and the disturbance leave a steady error a finer step keeps.
    assert not biased.exact and abs(biased.order) < 0.2 and biased.floors[-1] > 10 * exact.floors[-1]


def test_each_gain_boundary_is_the_one_its_own_conditions_set():
    sc = parse_scenario(yaml.safe_load((SCENARIOS / "paper.yaml").read_text()), "paper")
    b = boundaries(sc)
    assert b["omega2"] == pytest.approx(3.72, abs=0.01) and b["omega1"] == 0.0
    assert b["beta"] == pytest.approx(37.6, abs=0.1) and b["mu"] == pytest.approx(1.551, abs=0.001)
    assert 1.0 <= b["eta"] < math.inf


@pytest.mark.slow
def test_the_gain_study_confirms_the_omega2_certificate_with_reference_runs(tmp_path):
    path = str(SCENARIOS / "paper.yaml")
    sc = parse_scenario(yaml.safe_load((SCENARIOS / "paper.yaml").read_text()), path)
    preset = presets.gains_preset(sc, tmp_path, names=["omega2"], values={"omega2": [2.98, 4.66]})  # about 3.72
    rows = run_preset(preset, path, tmp_path, None, 2, say=_quiet)
    below = [r for r in rows if r.value < 3.72]
    above = [r for r in rows if r.value > 3.72]
    assert below and above and all(not r.certified for r in below) and all(r.certified for r in above)
    # Certified: the observers re-converge and claim 3 holds; below the bound it fails.
    assert all(r.claims[3] for r in above) and not any(r.claims[3] for r in below)
    json.dumps([r.__dict__ for r in rows])


@pytest.mark.slow
def test_every_claim_carries_a_finite_margin_against_its_threshold():
    sc = parse_scenario(yaml.safe_load((SCENARIOS / "paper_eps.yaml").read_text()), "paper_eps").with_duration(21.0)
    base = parse_scenario(yaml.safe_load((SCENARIOS / "paper.yaml").read_text()), "paper").with_duration(21.0)
    baseline = dict(summary(run_reference(base), base), mu=base.controller.mu)
    doc = metrics(run_reference(sc), sc, "reference", baseline=baseline)
    for c in doc["claims"]:
        assert math.isfinite(c["threshold"]) and math.isfinite(c["margin"]), c
        assert c["margin"] == pytest.approx(c["threshold"] - c["measured"])
    c2 = next(c for c in doc["claims"] if c["id"] == 2)
    assert c2["threshold"] == pytest.approx(c2["detail"]["threshold"]) and c2["margin"] > 0
    assert np.isfinite(doc["summary"]["observer_t1_estimate_s"])
