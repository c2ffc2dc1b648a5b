"""Delay between agents: emulated exactly in lockstep and the reference run as a whole number
of steps (a distributed run equals the reference with the same delay), and compensated, when the
scenario asks, by extrapolating each received sample with its own velocity."""
import numpy as np
import pytest
import yaml

from conftest import SCENARIOS
from el_bringup.launcher import collect_trajectories
from el_core.delay import DelayError, LinkDelay, extrapolated, received
from el_core.follower import AgentSample
from el_experiment.reference import run_reference
from el_experiment.scenario import ScenarioError, load_scenario, parse_scenario
from sysutil import el

CUT = 2.0


def _paper(tmp_path=None, **delay):
    raw = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    if delay:
        raw["delay"] = delay
    raw["duration_s"] = CUT
    if tmp_path is None:
        return parse_scenario(raw, "paper with delay")
    path = tmp_path / "delayed.yaml"
    path.write_text(yaml.safe_dump(raw))
    return load_scenario(path)


def test_a_delay_is_whole_steps_and_compensation_extrapolates_positions_with_their_own_velocity():
    assert LinkDelay(3).data_step(10) == 7 and LinkDelay(3).data_step(1) == 0
    for bad in (-1, 1.5, True):
        with pytest.raises(DelayError):
            LinkDelay(bad)
    s = AgentSample(2, 7, (1.0, 2.0), (0.5, -1.0), (0.0, 0.0), (0.1, 0.2), (1.0, 2.0))
    e = extrapolated(s, 0.004)
    assert e.q == pytest.approx((1.002, 1.996)) and e.r_hat == pytest.approx((0.104, 0.208))
    assert e.dq == s.dq and e.v_hat == s.v_hat
    assert received({2: s}, 4, 0.001, LinkDelay(4, compensate=False))[2] is s
    assert received({2: s}, 4, 0.001, LinkDelay(4, compensate=True))[2] == e
    with pytest.raises(ScenarioError, match=r"delay\.steps"):
        _paper(steps=-2)
    with pytest.raises(ScenarioError, match=r"delay\.compensate"):
        _paper(steps=2, compensate="yes")


def test_the_reference_run_uses_the_samples_of_k_minus_d():
    plain, none = run_reference(_paper()), run_reference(_paper(steps=0))
    assert np.array_equal(plain.q, none.q)
    late = run_reference(_paper(steps=5))
    # The first steps see the initial samples either way; a delay changes the run after that.
    assert np.array_equal(late.q[:2], plain.q[:2]) and not np.array_equal(late.q, plain.q)
    fixed = run_reference(_paper(steps=5, compensate=True))
    assert not np.array_equal(fixed.q, late.q)


@pytest.mark.system
def test_a_lockstep_run_with_a_delay_equals_the_reference_with_that_delay(tmp_path):
    # Compensated too: both the delayed inbox and the extrapolation must match the reference.
    sc = _paper(tmp_path, steps=4, compensate=True)
    out = tmp_path / "run"
    res = el("run", sc.source, "--out", out, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    got, ref = collect_trajectories(sc, out), run_reference(sc)
    for name in ("q", "dq", "r_hat", "v_hat", "effort"):
        assert not np.isnan(getattr(got, name)).any(), f"{name}: a step is missing"
        assert float(np.max(np.abs(getattr(got, name) - getattr(ref, name)))) <= 1e-9, name
    assert not np.array_equal(ref.q, run_reference(_paper()).q)
    assert not np.array_equal(ref.q, run_reference(_paper(steps=4)).q)


def test_a_realtime_run_refuses_an_emulated_delay(tmp_path):
    sc = _paper(tmp_path, steps=2)
    res = el("run", sc.source, "--mode", "realtime", "--out", tmp_path / "rt", timeout=120)
    assert res.returncode == 1 and "delay.steps = 2 is emulated in lockstep" in res.stderr, res.stderr
