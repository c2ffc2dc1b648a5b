"""The studies as presets of the sweep (el_experiment.presets): their grids are the studies'
grids in scenario fields, their tables resume, a study and ``sweep --preset`` are one thing, and
a run that diverges is a row. The studies' findings themselves: tests/test_theory_studies.py."""
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import SCENARIOS
from el_experiment import presets
from el_experiment.delay_study import DELAYS_MS, PERIODS_S
from el_experiment.gain_study import boundaries
from el_experiment.overrides import load_scenario_with
from el_experiment.reference import run_reference
from el_experiment.scenario import ScenarioError, load_scenario
from el_experiment.sweep import check_points, parse_field, run_point, split_link
from sysutil import el

PAPER = str(SCENARIOS / "paper.yaml")


def test_the_delay_preset_is_the_delay_studys_grid_in_scenario_fields(tmp_path):
    preset = presets.delay_preset(load_scenario(PAPER), tmp_path)
    (table,) = preset.tables
    assert [f.path for f in table.fields] == ["communication_period_s", "delay.steps", "delay.compensate"]
    expected = 0
    for period in PERIODS_S:
        steps = {round(d / 1e3 / period) for d in DELAYS_MS}
        expected += 1 + 2 * (len(steps) - 1)        # no compensation without delay
    assert len(table.points) == expected == 34
    check_points(PAPER, table.fields, table.points, 1.0)   # every point a scenario the loader takes
    sc = load_scenario_with(PAPER, [f.sets(v) for f, v in zip(table.fields, (0.005, 4, True))])
    assert sc.period_s == 0.005 and sc.delay.steps == 4 and sc.delay.compensate and sc.physics_step_s == 1e-4


def test_the_gains_preset_crosses_each_boundary_at_one_resolving_step(tmp_path):
    sc = load_scenario(PAPER)
    preset = presets.gains_preset(sc, tmp_path, names=("beta", "omega2"))
    bounds = boundaries(sc)
    assert [t.out.name for t in preset.tables] == ["gains_beta", "gains_omega2"]
    for table, gain in zip(preset.tables, ("beta", "omega2")):
        value, step = table.fields
        assert value.path == presets.GAIN_PATHS[gain] and len(step.values) == 1 and step.values[0] <= sc.physics_step_s
        assert min(value.values) < bounds[gain] < max(value.values)
    with pytest.raises(ScenarioError, match="unknown gain"):
        presets.gains_preset(sc, tmp_path, names=("kappa",))


def test_the_floor_presets_variants_are_scenario_fields(tmp_path):
    sc = load_scenario(PAPER)
    _, star, bypassed = presets.floor_preset(sc, tmp_path).tables
    assert [f.path for f in bypassed.fields] == ["observer.bypass", "physics_step_s"]
    star_sc = load_scenario_with(PAPER, [f.sets(f.values[0]) for f in star.fields])
    for graph in star_sc.topology.estimate:
        assert sorted((e.source, e.target) for e in graph.edges) == [(0, i) for i in sc.agent_ids]
    cut = load_scenario_with(PAPER, ["observer.bypass=true"]).with_duration(0.05)
    traj = run_reference(cut)
    assert np.array_equal(traj.r_hat, np.broadcast_to(traj.q0[:, None, :], traj.r_hat.shape))
    assert np.array_equal(traj.v_hat, np.broadcast_to(traj.dq0[:, None, :], traj.v_hat.shape))
    assert not np.array_equal(traj.q[1:], traj.q[:-1])      # only the estimate: the arms move
    plain = run_reference(replace(cut, observer_bypass=False))
    assert not np.array_equal(plain.r_hat, traj.r_hat)
    with pytest.raises(ScenarioError, match=r"observer\.bypass: must be true or false"):
        load_scenario_with(PAPER, ["observer.bypass=1"])


def test_link_fields_are_a_distributed_runs_network_and_are_checked():
    fields = [parse_field("link.delay_ms=null,5", PAPER), parse_field("link.loss_percent=null,20", PAPER)]
    points = [(None, None), (5, 20)]
    check_points(PAPER, fields, points, 1.0, mode="realtime")
    with pytest.raises(ScenarioError, match="a reference run has no network"):
        check_points(PAPER, fields, points, 1.0)
    assert split_link(["controller.beta=20", "link.delay_ms=5", "link.jitter_ms=null"], PAPER) == (
        ["controller.beta=20"], {"delay_ms": 5.0})
    for bad, said in (("link.loss_percent=120", r"a number in \[0, 100\]"), ("link.rate=5", "a link has"),
                      ("link.delay_ms=fast", r"a number in \[0, 10000\]")):
        with pytest.raises(ScenarioError, match=said) as err:
            split_link([bad], PAPER)
        assert "\n" not in str(err.value)


def test_a_set_number_is_read_as_yaml_1_2_as_the_files_are():
    assert parse_field("physics_step_s=5e-5,2.5e-05", PAPER).values == (5e-5, 2.5e-5)
    assert load_scenario_with(PAPER, ["physics_step_s=5e-05"]).substeps == 20


def test_a_run_that_diverges_is_a_row_whose_expected_claims_fail():
    row = run_point(PAPER, ["controller.eta=5000"], 0.3)
    assert row["diverged"] is True and all(row[f"claim{k}_pass"] is False for k in (1, 2, 3))
    assert run_point(PAPER, [], 0.3)["diverged"] is False


@pytest.mark.cli
def test_a_study_is_a_preset_of_the_sweep_and_resumes_over_its_folder(tmp_path):
    out = tmp_path / "exact"
    first = el("study", "exact", "paper", "--duration", "0.4", "--with", "beta=5", "--out", out, timeout=300)
    assert first.returncode == 0, first.stderr
    doc = json.loads((out / "exact.json").read_text())
    rows = (out / "exact" / "sweep.csv").read_text().splitlines()
    assert len(rows) == 4 and len(doc["floors"]) == 3 and all(math.isfinite(x) for x in doc["floors"])
    assert all('"controller.beta": 5.0' in r.replace('""', '"') for r in rows[1:])
    again = el("sweep", "paper", "--preset", "exact", "--set", "controller.beta=5", "--duration", "0.4",
               "--out", out, timeout=300)
    assert again.returncode == 0, again.stderr
    assert ": 0 reference runs" in again.stdout and json.loads((out / "exact.json").read_text()) == doc
    assert (out / "exact" / "sweep.csv").read_text().splitlines() == rows
    seeds = el("sweep", "paper", "--preset", "exact", "--seeds", "2", "--out", tmp_path / "x")
    assert seeds.returncode == 2 and "--seeds does not apply" in seeds.stderr
    many = el("study", "exact", "paper", "--set", "controller.beta=5,6", "--out", tmp_path / "y")
    assert many.returncode == 2 and "a study's --set takes one value" in many.stderr
    assert len(many.stderr.strip().splitlines()) == 1


@pytest.mark.cli
def test_a_distributed_run_refuses_the_observer_bypass():
    res = el("run", "paper", "--set", "observer.bypass=true", "--duration", "0.2", "--no-record", timeout=120)
    assert res.returncode == 1 and "observer.bypass" in res.stderr and "reference runs" in res.stderr
