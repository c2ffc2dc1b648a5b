"""A plugin law's live parameters: set while a lockstep run goes, as the paper's gains are, recorded
with the step they hold from, replayed by the reference bit for bit (from the agent's report and
from the bag), kept by an agent started again; a fixed parameter and a bad value are refused."""
import json

import numpy as np
import pytest
import yaml

from conftest import SCENARIOS, stopped_leader
from el_analysis.recording import read_recording
from el_bringup.launcher import collect_trajectories
from el_core.control_laws import LawChoice, LawError, LawInput, build_law, check_live_values, check_values
from el_experiment.overrides import load_scenario_with
from el_experiment.reference import GainChange, run_reference
from el_experiment.run_dir import RunDir
from sysutil import el, el_popen, kill_node, resume, wait_for_simulated_time

PAPER_URDF = SCENARIOS / "robots" / "paper_urdf.yaml"


def test_the_shipped_baselines_take_their_live_values_from_the_next_call_and_refuse_fixed_or_bad_ones():
    sc = load_scenario_with(PAPER_URDF, ["controller={type: computed_torque}"])
    assert check_live_values("computed_torque", {"kd": 5}) == {"kd": 5.0}
    with pytest.raises(LawError, match=r"kd: .*(out of range|must be)"):
        check_live_values("computed_torque", {"kd": -1.0})
    with pytest.raises(LawError, match="has no parameter 'ki'"):
        check_live_values("computed_torque", {"ki": 1.0})
    law = build_law(LawChoice("computed_torque", tuple(check_values("computed_torque", {}).items())), 2,
                    sc.agents[0].model)
    x = LawInput(0.0, (0.3, 0.2), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    before = law.torque(x)
    law.set_values({"kp": 7.0})
    assert law.values == {"kp": 7.0, "kd": 20.0} and law.torque(x) != before


def test_a_recorded_law_change_alters_the_reference_from_its_step_on():
    sc = load_scenario_with(PAPER_URDF, ["controller={type: computed_torque}"]).with_duration(0.1)
    plain = run_reference(sc)
    k, col = 40, sc.agent_ids.index(3)
    change = GainChange.recorded(3, {"k": k, "mu": 1.5, "eta": 16.0, "beta": 25.0, "epsilon": 0.0, "omega1": 1.0,
                                     "omega2": 5.0, "law.kp": 400.0})
    assert change.law == (("kp", 400.0),)
    changed = run_reference(sc, gain_changes=[change])
    assert np.array_equal(changed.q[:k + 1], plain.q[:k + 1])
    assert not np.array_equal(changed.q[k + 1:, col], plain.q[k + 1:, col])


@pytest.mark.system
@pytest.mark.slow
def test_a_plugin_law_parameter_set_live_is_replayed_by_the_reference_bit_for_bit_through_a_restart(
        tmp_path, monkeypatch, plugin_site):
    """held_pd (tests/plugin_package): law.kp is live, law.kd fixed. agent_3's kp is set to 60
    while the run stands paused; agent_3 is then SIGKILLed and started again (--respawn): it
    resumes with kp = 60 from its journal."""
    site, env = plugin_site
    sets = ["controller={type: held_pd}"]
    out = tmp_path / "run"
    run = el_popen("run", PAPER_URDF, "--duration", 1.0, "--out", out, "--stall-timeout", 600, "--respawn", "agent_3",
                   *(f"--set={s}" for s in sets), env=env)
    leader = None
    try:
        wait_for_simulated_time(out, 0.2, timeout=120)
        leader = stopped_leader(out)
        fixed = el("ctl", out, "param", "set", "agent_3", "law.kd", "9", timeout=60, env=env)
        bad = el("ctl", out, "param", "set", "agent_3", "law.kp", "-1", timeout=60, env=env)
        ok = el("ctl", out, "param", "set", "agent_3", "law.kp", "60", timeout=60, env=env)
        resume(leader)
        leader = None
        wait_for_simulated_time(out, 0.6, timeout=120)
        kill_node(out, "agent_3")
        text, _ = run.communicate(timeout=300)
    finally:
        resume(leader)
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, text
    assert ok.returncode == 0 and "agent_3 law.kp = 60.0: set" in ok.stdout, ok.stdout + ok.stderr
    assert fixed.returncode != 0 and "read-only" in fixed.stdout + fixed.stderr, fixed.stdout + fixed.stderr
    assert bad.returncode != 0 and "law.kp" in bad.stdout + bad.stderr, bad.stdout + bad.stderr
    report = json.loads(RunDir(out).report("agent_3").read_text())
    assert report["resumed_from_step"] is not None
    changes = report["gain_changes"]
    assert len(changes) == 1 and changes[0]["law.kp"] == 60.0 and changes[0]["changed"] == ["law.kp"]
    # Sent again by the agent started again, the same bytes: the bag holds it once.
    meta = yaml.safe_load((RunDir(out).bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in meta["topics_with_message_count"]}["/el/agent_3/gains"] == 1
    monkeypatch.syspath_prepend(str(site))          # this process finds the plugin as the nodes did
    rec = read_recording(out)
    assert [GainChange.recorded(c["agent"], c) for c in rec.gain_changes] == [GainChange.recorded(3, changes[0])]

    sc = load_scenario_with(PAPER_URDF, sets).with_duration(1.0)
    ref = run_reference(sc, gain_changes=[GainChange.recorded(3, changes[0])])
    plain = run_reference(sc)
    sent = collect_trajectories(sc, out)
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(sent, name), getattr(ref, name)), name
        assert np.array_equal(getattr(rec.traj, name), getattr(ref, name)), name
    k, col = changes[0]["k"], sc.agent_ids.index(3)
    assert np.array_equal(sent.q[:k + 1], plain.q[:k + 1])
    assert not np.array_equal(sent.q[k + 1:, col], plain.q[k + 1:, col])
    res = el("analyze", out, timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    row = next(line for line in (out / "report" / "report.md").read_text().splitlines()
               if line.startswith(f"| agent_3 | {k * sc.period_s:.4g} | {k} | law.kp |"))
    assert row.endswith("| kp = 60 |"), row
