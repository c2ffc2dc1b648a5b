"""Live control: the agents' gains change while the run goes, from a recorded step on;
every other parameter refuses to change; a bad value is refused with its reason."""
import json

import numpy as np
import pytest

from conftest import LIVE_DURATION_S, SCENARIOS
from el_bringup.launcher import collect_trajectories
from el_core.controller import ControllerGains
from el_core.observer import ObserverGains
from el_experiment.reference import GainChange, run_reference
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario
from sysutil import el

PAPER = load_scenario(SCENARIOS / "paper.yaml")


def test_a_replayed_gain_change_alters_the_reference_from_its_step_on():
    sc = PAPER.with_duration(0.2)
    plain = run_reference(sc)
    k = 100
    change = GainChange(3, k, ControllerGains(4.0, 16.0, 25.0, None), ObserverGains(1.0, 5.0))
    changed = run_reference(sc, gain_changes=[change])
    col = sc.agent_ids.index(3)
    assert np.array_equal(changed.q[:k + 1], plain.q[:k + 1])          # up to sample k: as before
    assert not np.array_equal(changed.q[k + 1:, col], plain.q[k + 1:, col])
    with pytest.raises(ValueError, match="agent 9"):
        run_reference(sc, gain_changes=[GainChange(9, 1, change.controller, change.observer)])


@pytest.mark.system
def test_live_mu_holds_from_a_recorded_step_and_bad_sets_are_refused(live_run):
    out, ok = live_run.out, live_run.ok
    assert live_run.returncode == 0, live_run.text
    # The command a user without ros2cli has (an integer for a double parameter is taken as it)...
    assert ok.returncode == 0 and "agent_3 mu = 4.0: set" in ok.stdout, ok.stdout + ok.stderr
    # ... and the same services straight from rclpy, several requests in one process.
    negative, huge, read_only, got, replayed, anonymous, stranger_hold = \
        json.loads(live_run.probe.stdout.strip().splitlines()[-1])
    assert not negative["ok"] and "refused mu = -1" in negative["error"] and "out of range" in negative["error"]
    assert not huge["ok"] and "eta" in huge["error"] and "out of range" in huge["error"]
    assert not read_only["ok"] and "read-only" in read_only["error"], read_only
    assert got == {"get": "mu", "ok": True, "value": 4.0}
    # Without the run's key nothing changes the run: no unsealed change, no seal read back and sent again.
    assert not replayed["ok"] and "used before" in replayed["error"], replayed
    assert replayed["read_back"] == "", replayed   # no node keeps a seal anyone could read back
    assert not anonymous["ok"] and "must be sealed with the run's key" in anonymous["error"], anonymous
    assert not stranger_hold["ok"] and "must be sealed" in stranger_hold["error"], stranger_hold
    manager = json.loads((RunDir(out).report("topology_manager")).read_text())
    assert manager["requests"] == [], manager["requests"]

    changes = json.loads((RunDir(out).report("agent_3")).read_text())["gain_changes"]
    assert len(changes) == 1 and changes[0]["mu"] == 4.0 and changes[0]["changed"] == ["mu"]
    k = changes[0]["k"]
    sc = PAPER.with_duration(LIVE_DURATION_S)
    assert 200 <= k < sc.n_steps   # set while the run stood paused after t = 0.2 s
    traj = collect_trajectories(sc, out)
    replay = run_reference(sc, gain_changes=[GainChange(3, k, ControllerGains(4.0, 16.0, 25.0, None),
                                                        ObserverGains(1.0, 5.0))])
    assert np.array_equal(traj.q, replay.q) and np.array_equal(traj.v_hat, replay.v_hat)
    plain = run_reference(sc)
    col = sc.agent_ids.index(3)
    assert np.array_equal(traj.q[:k + 1], plain.q[:k + 1])
    assert not np.array_equal(traj.q[k + 1:, col], plain.q[k + 1:, col])

    res = el("analyze", out, timeout=300)
    assert res.returncode == 0, res.stderr
    report = (out / "report" / "report.md").read_text()
    assert "## Live gain changes" in report and f"| agent_3 | {k * sc.period_s:.4g} | {k} | mu | 4 |" in report
    doc = json.loads((out / "report" / "metrics.json").read_text())
    assert doc["gain_changes"][0]["k"] == k
