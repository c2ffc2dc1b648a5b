"""Control laws as plugins (el_core.control_laws): the registry and its one-line refusals, what a
law is given (its own state, estimate and held neighbour samples; a nominal model only if it asks),
a law that fails stopping with its name, the computed-torque baseline tracking, and a plugin
package installed from a folder outside the project running in the reference and in lockstep,
bit for bit."""
import csv
import json
import math
import re

import numpy as np
import pytest

from conftest import SCENARIOS
from el_analysis.recording import read_recording
from el_bringup.launcher import collect_trajectories
from el_core.control_laws import (
    ControlLaw,
    LawChoice,
    LawError,
    LawInput,
    applied_torque,
    build_law,
    law_class,
    nominal_model,
    registered,
)
from el_core.models.robots import robot
from el_core.models.urdf import Perturbation, UrdfSpec, build_model
from el_experiment.overrides import load_scenario_with
from el_experiment.reference import make_follower, run_reference
from el_experiment.run_dir import RunDir
from el_experiment.scenario import ScenarioError
from el_experiment.sweep import run_point
from sysutil import el

PAPER_URDF = SCENARIOS / "robots" / "paper_urdf.yaml"
CT = "controller={type: computed_torque, kp: 400, kd: 40}"


def test_the_paper_laws_and_the_baselines_are_registered_and_an_unknown_type_lists_them():
    assert {"sign", "continuous", "computed_torque", "slotine_li"} <= set(registered())
    with pytest.raises(LawError, match=r"'pid' is not a known controller \(known: .*computed_torque.*sign"):
        law_class("pid")
    for sets, why in ((["controller={type: pid}"], "controller.type: 'pid' is not a known controller"),
                      (["controller={type: computed_torque, kp: -1}"], "controller.kp: must be in [0, 1e+06]"),
                      (["controller={type: computed_torque, ki: 1}"], "controller.ki: computed_torque has no "
                                                                         "parameter 'ki'"),
                      (["controller={type: continuous, mu: 1.5, eta: 16, beta: 25}"],
                       "controller.epsilon: type: continuous needs epsilon")):
        with pytest.raises(ScenarioError) as err:
            load_scenario_with(PAPER_URDF, sets)
        assert why in str(err.value) and "\n" not in str(err.value)
    # A law that needs a model, on agents that have none to give (the closed-form arms):
    with pytest.raises(ScenarioError) as err:
        load_scenario_with(SCENARIOS / "paper.yaml", ["controller={type: slotine_li}"])
    assert "controller.type: slotine_li uses each agent's nominal model, a URDF; agent 1" in str(err.value)


def test_a_scenario_without_a_type_keeps_the_papers_law():
    sc = load_scenario_with(PAPER_URDF, [])
    assert sc.law is None and sc.controller.epsilon is None
    assert load_scenario_with(PAPER_URDF, ["controller.type=sign"]).law is None
    ct = load_scenario_with(PAPER_URDF, ["controller={type: computed_torque}"]).law
    assert ct == LawChoice("computed_torque", (("kd", 20.0), ("kp", 100.0)))   # its defaults


def test_a_model_based_law_gets_the_nominal_model_not_the_plant():
    path, locked = robot("ur5")
    plant = build_model(UrdfSpec(str(path), locked, Perturbation(payload_kg=2.0, viscous=(0.5,) * 6), robot="ur5"))
    law = build_law(LawChoice("computed_torque", (("kd", 1.0), ("kp", 1.0))), 6, plant)
    q = (0.1, -1.0, 1.0, 0.0, 0.5, 0.0)
    assert law.model is not plant and law.model.spec.perturbation == Perturbation()
    assert np.allclose(law.model.gravity(q), nominal_model(plant).gravity(q))
    assert not np.allclose(law.model.gravity(q), plant.gravity(q))          # the payload is the plant's alone
    assert build_law(LawChoice("sign"), 6, plant).model is None             # a law that asks for none has none


class _Broken(ControlLaw):
    name = "broken"

    def __init__(self, result):
        super().__init__({}, 2, None)
        self.result = result

    def torque(self, x):
        if isinstance(self.result, Exception):
            raise self.result
        return self.result


@pytest.mark.parametrize(("result", "why"), [
    (ZeroDivisionError("float division by zero"), "controller broken raised ZeroDivisionError: float division"),
    ([1.0], "controller broken returned 1 torques for 2 joints"),
    ([1.0, math.nan], "controller broken returned a torque that is not finite"),
])
def test_a_law_that_raises_or_returns_a_wrong_shape_or_nan_is_named(result, why):
    x = LawInput(0.0, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    with pytest.raises(LawError, match=why):
        applied_torque(_Broken(result), x)


@pytest.mark.slow
def test_computed_torque_on_the_estimate_tracks_the_leader_on_the_papers_arms():
    sc = load_scenario_with(PAPER_URDF, [CT]).with_duration(4.0)
    traj = run_reference(sc)
    err = np.linalg.norm(traj.q - traj.q0[:, None, :], axis=2)
    assert err[-1].max() < 0.1 < err[0].max()


@pytest.mark.system
def test_a_plugin_package_installed_from_its_folder_runs_in_the_reference_and_in_lockstep_bit_for_bit(
        tmp_path, monkeypatch, plugin_site):
    """The installed plugin found through its entry point by the reference run and by every
    agent node of a lockstep run."""
    site, env = plugin_site
    sets = ["controller={type: held_pd, kp: 40}"]
    out = tmp_path / "run"
    res = el("run", PAPER_URDF, "--duration", 0.3, "--out", out, "--set", sets[0], env=env)
    assert res.returncode == 0, res.stdout + res.stderr
    report = json.loads(RunDir(out).report("agent_2").read_text())
    assert report["controller"] == {"type": "held_pd", "uses_model": False, "citation": "tests/plugin_package"}
    assert "controller held_pd on agents 1, 2, 3, 4, 5: model-free" in res.stdout   # the run says it too
    assert json.loads(RunDir(out).metrics.read_text())["controllers"]["agent_3"] == report["controller"]
    monkeypatch.syspath_prepend(str(site))          # this process finds the plugin as the nodes did
    assert registered()["held_pd"].__module__ == "el_test_law"
    sc = load_scenario_with(PAPER_URDF, sets).with_duration(0.3)
    ref = run_reference(sc)
    sent, bag = collect_trajectories(sc, out), read_recording(out).traj
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(sent, name), getattr(ref, name)), name
        assert np.array_equal(getattr(bag, name), getattr(ref, name)), name
    err = np.linalg.norm(ref.q - ref.q0[:, None, :], axis=2)
    assert err[-1].max() < err[0].max()                   # it drives the arms toward the leader


def test_each_agent_says_which_law_it_runs_and_whether_it_uses_a_model():
    ct = make_follower(load_scenario_with(PAPER_URDF, ["controller={type: computed_torque}"]), 1)
    assert ct.controller_report["type"] == "computed_torque" and ct.controller_report["uses_model"] is True
    assert make_follower(load_scenario_with(PAPER_URDF, []), 1).controller_report == {"type": "sign",
                                                                                     "uses_model": False}


def _regulate(gamma: float, seconds: float = 2.0, h: float = 5e-4) -> float:
    """A UR5 carrying 3 kg its controller is not told of, held at a fixed point by slotine_li
    (plain semi-implicit Euler of the plant's own dynamics): the final ||q - target|| [rad]."""
    path, locked = robot("ur5")
    plant = build_model(UrdfSpec(str(path), locked, Perturbation(payload_kg=3.0), robot="ur5"))
    law = build_law(LawChoice("slotine_li", (("gamma", gamma), ("kd", 40.0), ("lambda", 5.0))), 6, plant)
    target = np.array([0.3, -1.2, 1.0, -0.5, 0.4, 0.1])
    q, dq = target + 0.2, np.zeros(6)
    for k in range(round(seconds / h)):
        tau = law.torque(LawInput(k * h, tuple(q), tuple(dq), tuple(target), (0.0,) * 6))
        dq = dq + h * np.array(plant.forward_dynamics(q, dq, tau))
        q = q + h * dq
    return float(np.linalg.norm(q - target))


def test_slotine_li_learns_the_payload_its_model_lacks_and_without_adaptation_keeps_an_offset():
    fixed, adaptive = _regulate(0.0), _regulate(1.0)
    # Without adaptation the payload's weight is carried by kd s alone: a steady offset.
    assert fixed > 0.1 and adaptive < 0.05 * fixed


def test_slotine_lis_regressor_is_the_models_dynamics_and_its_state_comes_back_whole():
    plant = build_model(UrdfSpec(*_ur5(), Perturbation(), robot="ur5"))
    rng = np.random.default_rng(4)
    q, dq, v_r, a_r = (rng.uniform(-1, 1, 6) for _ in range(4))
    tau = plant.slotine_li_regressor(q, dq, v_r, a_r) @ plant.inertial_parameters() + plant.armature * a_r
    expected = plant.mass_matrix(q) @ a_r + plant.coriolis(q, dq) @ v_r + plant.gravity(q)
    assert np.allclose(tau, expected, rtol=1e-12, atol=1e-12)
    choice = LawChoice("slotine_li", (("gamma", 0.5), ("kd", 10.0), ("lambda", 5.0)))
    first, second = build_law(choice, 6, plant), build_law(choice, 6, plant)
    inputs = [LawInput(k * 1e-3, tuple(q + 0.01 * k), tuple(dq), (0.0,) * 6, (0.0,) * 6) for k in range(6)]
    for x in inputs[:3]:
        first.torque(x)
    second.restore(first.state())
    assert [first.torque(x) for x in inputs[3:]] == [second.torque(x) for x in inputs[3:]]
    assert len(first.state()) == 2 + 2 * 60 and build_law(LawChoice("sign"), 6, plant).state() == ()


def _ur5():
    path, locked = robot("ur5")
    return str(path), locked


@pytest.mark.system
def test_an_adaptive_agent_killed_mid_run_resumes_its_estimate_and_the_run_is_the_reference(tmp_path):
    """slotine_li's parameter estimate is journaled with each sample: agents SIGKILLed and started
    again go on from it, and the lockstep run equals the reference bit for bit."""
    sets = ["controller={type: slotine_li, gamma: 0.05}"]
    out, duration = tmp_path / "run", 0.6
    res = el("run", PAPER_URDF, "--duration", duration, "--out", out, "--set", sets[0], "--fault-storm", 0.15,
             "--fault-seed", 1, timeout=400)
    assert res.returncode == 0, res.stdout + res.stderr
    killed = re.findall(r"event: (\w+) killed \(SIGKILL\)", res.stdout)
    assert any(name.startswith("agent_") for name in killed), res.stdout
    sc = load_scenario_with(PAPER_URDF, sets).with_duration(duration)
    ref = run_reference(sc)
    sent, bag = collect_trajectories(sc, out), read_recording(out).traj
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(sent, name), getattr(ref, name)), name
        assert np.array_equal(getattr(bag, name), getattr(ref, name)), name


@pytest.mark.cli
def test_compare_runs_every_controller_under_every_condition_and_tabulates_the_runs(tmp_path):
    out = tmp_path / "cmp"
    res = el("compare", PAPER_URDF, "--controllers", "sign,{type: computed_torque, kp: 400}", "--set",
             "delay.steps=0,3", "--duration", 0.4, "--out", out, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    with open(out / "compare.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted((r["controller"], json.loads(r["condition"])["delay.steps"]) for r in rows) == [
        ("computed_torque (kp 400)", 0), ("computed_torque (kp 400)", 3), ("sign", 0), ("sign", 3)]
    # Each row is its run: the same numbers as a reference run of that law and condition alone.
    ct = next(r for r in rows if r["controller"].startswith("computed") and '"delay.steps": 3' in r["condition"])
    alone = run_point(str(PAPER_URDF), ["controller={type: computed_torque, kp: 400}", "delay.steps=3"], 0.4)
    assert float(ct["err_q_tail_max"]) == alone["err_q_tail_max"]
    assert float(ct["peak_over_rating"]) == alone["peak_over_rating"] > 0
    assert (out / "compare.png").read_bytes().startswith(b"\x89PNG") and (out / "compare.svg").exists()
    for args, said in ((["--controllers", "sign,pid"], "'pid' is not a known controller"),
                       (["--controllers", "sign", "--law", "computed_torque.kp=1"], "--controllers does not name"),
                       (["--controllers", "continuous"], "continuous needs an epsilon"),
                       (["--controllers", "computed_torque", "--law", "computed_torque.kp=-1"], "must be in")):
        bad = el("compare", PAPER_URDF, *args, "--out", tmp_path / "bad")
        assert bad.returncode == 2 and said in bad.stderr, bad.stderr
        assert len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.system
def test_a_plugin_that_raises_mid_run_stops_its_agent_in_one_line_and_the_bag_keeps_what_came_before(
        tmp_path, monkeypatch, plugin_site):
    site, env = plugin_site
    monkeypatch.syspath_prepend(str(site))          # the bag's scenario names the plugin
    out = tmp_path / "run"
    res = el("run", PAPER_URDF, "--duration", 0.5, "--out", out, "--set", "controller={type: fails_at, at_s: 0.2}",
             env=env, timeout=300)
    assert res.returncode == 1, res.stdout + res.stderr
    first = res.stderr.strip().splitlines()[0]
    assert "died" in first and "controller fails_at raised RuntimeError: the plugin's own bug at t = 0.2 s" in first
    traj = read_recording(out).traj
    recorded = np.isfinite(traj.q[:, :, 0]).all(axis=1)     # the steps every agent's state reached the bag
    assert recorded[:150].all() and not recorded[-1]       # 0.15 s of 0.2 kept; nothing past the fault
