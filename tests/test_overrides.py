"""``--set PATH=VALUE`` (el_experiment.overrides): scenario fields changed by their dotted paths,
checked by the loader, and carried by the run into its bag and its reference copy."""
import numpy as np
import pytest
import yaml

from conftest import SCENARIOS
from el_analysis.recording import read_recording
from el_bringup.launcher import collect_trajectories
from el_experiment.overrides import load_scenario_with
from el_experiment.reference import run_reference
from el_experiment.scenario import ScenarioError, load_scenario, scenario_text
from sysutil import el

PAPER = SCENARIOS / "paper.yaml"
UR = SCENARIOS / "robots" / "ur_team.yaml"


def test_fields_change_by_their_dotted_paths():
    sc = load_scenario_with(UR, ["controller.beta=10", "agents[3].model.payload.mass_kg=3.5", "plant.engine=mujoco",
                                 "agents[0].q0=[0.0, -1.0, 1.0, -1.0, -1.0, 0.5]", "delay.steps=2"])
    assert sc.controller.beta == 10.0 and sc.delay.steps == 2
    assert sc.agent(4).model.spec.perturbation.payload_kg == 3.5
    assert {a.engine for a in sc.agents} == {"mujoco"} and sc.agent(1).q0 == (0.0, -1.0, 1.0, -1.0, -1.0, 0.5)
    assert sc.overrides == ("controller.beta=10", "agents[3].model.payload.mass_kg=3.5", "plant.engine=mujoco",
                            "agents[0].q0=[0.0, -1.0, 1.0, -1.0, -1.0, 0.5]", "delay.steps=2")
    # The file itself is untouched, and the scenario as run says what was changed.
    assert load_scenario(UR).controller.beta == 14.0
    assert yaml.safe_load(scenario_text(sc))["controller"]["beta"] == 10


@pytest.mark.parametrize("item, said", [
    ("controller.beta", "--set controller.beta: 'controller.beta' is not PATH=VALUE"),
    ("=3", "--set =3: '=3' is not PATH=VALUE"),
    ("controller..beta=1", "--set controller..beta: 'controller..beta' is not a field path"),
    ("agents[9].q0=[0, 0]", "--set agents[9].q0: agents[9]: no entry 9 (agents is a list of 5)"),
    ("controller.beta=[1,", "--set controller.beta: '[1,' is not a YAML value"),
    ("name.x=1", "--set name.x: name.x: name is not a mapping"),
    ("controller.beta=-1", "controller.beta: "),
    ("controller.betta=1", "controller.betta: unknown key (allowed: beta, epsilon, eta, mu, type)"),
    ("agents[0].q0=[1]", "agents[0].q0: "),
])
def test_a_bad_set_is_one_line_naming_it(item, said):
    with pytest.raises(ScenarioError) as err:
        load_scenario_with(PAPER, [item])
    text = str(err.value)
    assert text.startswith(f"{PAPER}: ") and said in text and "\n" not in text, text


@pytest.mark.cli
def test_the_reference_command_runs_the_changed_scenario_and_keeps_it(tmp_path):
    res = el("reference", "paper", "--duration", 0.2, "--set", "controller.eta=20", "--set", "controller.beta=30",
             "--out", tmp_path / "ref")
    assert res.returncode in (0, 4), res.stderr   # claims of a cut run may fail; the run itself ran
    copy = yaml.safe_load((tmp_path / "ref" / "scenario.yaml").read_text())
    assert copy["controller"] == {"mu": 1.5, "eta": 20, "beta": 30, "epsilon": None}
    bad = el("reference", "paper", "--set", "controller.beta=-1", "--out", tmp_path / "bad")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert "controller.beta" in bad.stderr and not (tmp_path / "bad").exists()


@pytest.mark.system
def test_a_run_with_set_equals_the_changed_reference_and_its_bag_carries_the_change(tmp_path):
    sets = ["controller.eta=20", "agents[1].dq0=[0.5, -1.0]"]
    res = el("run", "paper", "--duration", 0.3, *(x for s in sets for x in ("--set", s)), "--out", tmp_path / "run")
    assert res.returncode == 0, res.stdout + res.stderr
    sc = load_scenario_with(PAPER, sets).with_duration(0.3)
    ref, plain = run_reference(sc), run_reference(load_scenario(PAPER).with_duration(0.3))
    rec = read_recording(tmp_path / "run")
    assert rec.scenario.controller.eta == 20.0 and rec.scenario.agent(2).dq0 == (0.5, -1.0)
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(collect_trajectories(sc, tmp_path / "run"), name), getattr(ref, name)), name
        assert np.array_equal(getattr(rec.traj, name), getattr(ref, name)), name
    assert not np.array_equal(ref.q, plain.q)   # the change changed the run
