"""``scripts/el sweep --search N`` (el_experiment.search): optuna's TPE over field ranges, each
trial a reference run and a row, the expected claims' margins as constraints."""
import csv
import json

import pytest

from conftest import SCENARIOS
from el_experiment.scenario import ScenarioError
from el_experiment.search import SearchField, parse_search_field, search
from sysutil import el

PAPER = str(SCENARIOS / "paper.yaml")


def test_a_search_field_is_a_range_a_log_range_or_choices():
    assert parse_search_field("controller.beta=5..60", PAPER) == SearchField("controller.beta", 5.0, 60.0)
    assert parse_search_field("controller.eta=1e-1..50:log", PAPER) == SearchField("controller.eta", 0.1, 50.0, True)
    assert parse_search_field("plant.engine=model,mujoco", PAPER).choices == ("model", "mujoco")
    for item, said in (("controller.beta=60..5", "needs LOW < HIGH"), ("controller.eta=0..5:log", "LOW > 0"),
                       ("controller.beta", "is not PATH=LOW..HIGH")):
        with pytest.raises(ScenarioError, match=said):
            parse_search_field(item, PAPER)


@pytest.mark.cli
def test_a_seeded_search_repeats_its_trials(tmp_path):
    fields = [parse_search_field("controller.beta=5..60", PAPER), parse_search_field("controller.eta=1..50:log", PAPER)]
    first = list(search(PAPER, fields, 2, tmp_path / "a", 0.1, jobs=1))
    again = list(search(PAPER, fields, 2, tmp_path / "b", 0.1, jobs=1))
    assert [(r["controller.beta"], r["controller.eta"]) for r in first] == [
        (r["controller.beta"], r["controller.eta"]) for r in again]


@pytest.mark.cli
def test_every_trial_is_a_row_within_its_ranges_and_the_command_names_the_best_feasible_one(tmp_path):
    res = el("sweep", "paper", "--duration", 0.2, "--search", 3, "--set", "controller.beta=5..60",
             "--set", "controller.eta=1..50:log", "--jobs", 1, "--out", tmp_path)
    assert res.returncode == 0, res.stderr
    assert "3 trials" in res.stdout and "best feasible trial" in res.stdout
    with open(tmp_path / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["trial"] for r in rows] == ["0", "1", "2"]
    for r in rows:
        beta, eta = json.loads(r["controller.beta"]), json.loads(r["controller.eta"])
        assert 5 <= beta <= 60 and 1 <= eta <= 50
        assert r["objective"] == r["err_q_tail_max"]
        assert r["feasible"] == "True"   # a 0.2 s run checks no claim, so none constrains it
    assert {p.suffix for p in tmp_path.glob("sweep_controller_beta.*")} == {".png", ".pdf", ".svg"}
