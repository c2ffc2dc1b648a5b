"""Starts of a run file: a tag or a seal of one start holds in no other (el_msgs_shim.starts), a
launcher joins the start its run's leader is in, and one started again into its own directory
rejoins the start it left."""
import json
import os
import select
import subprocess

import numpy as np
import pytest

from conftest import SCENARIOS
from el_analysis.recording import read_recording
from el_bringup.launcher import collect_trajectories
from el_bringup.runinfo import ctl_command
from el_bringup.supervision.processes import DomainLease, LaunchError
from el_bringup.supervision.run_start import Start, choose_start, unended_start
from el_core.controller import ControllerGains
from el_core.observer import ObserverGains
from el_experiment.reference import GainChange, run_reference
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario
from el_msgs_shim import conventions as cv
from el_msgs_shim.auth import Authenticator
from el_msgs_shim.errors import Unauthenticated
from el_msgs_shim.operator import OperatorGate, seal
from el_msgs_shim.starts import (
    AnswerBudget,
    StartError,
    check_start_id,
    decode_query,
    encode_answer,
    encode_query,
    new_nonce,
    new_start_id,
    start_key,
    verify_answer,
)
from sysutil import ROOT, el, el_popen, pause_leader, probe_env, python, resume, wait_for_simulated_time

RUN_KEY = "5e" * 32


def test_each_start_has_its_own_key_and_a_seal_of_one_is_refused_in_another():
    one, two = new_start_id(), new_start_id()
    assert one != two and start_key(RUN_KEY, one) != start_key(RUN_KEY, two) != RUN_KEY
    assert start_key(RUN_KEY, one) == start_key(RUN_KEY, one)
    token = seal(start_key(RUN_KEY, one), "agent_3", {"mu": 4.0})
    assert OperatorGate("agent_3", start_key(RUN_KEY, one)).admit({"mu": 4.0, "operator_token": token})
    with pytest.raises(Unauthenticated, match="does not hold"):
        OperatorGate("agent_3", start_key(RUN_KEY, two)).admit({"mu": 4.0, "operator_token": token})
    # A sample tagged in one start is refused in the next.
    first, second = Authenticator(start_key(RUN_KEY, one)), Authenticator(start_key(RUN_KEY, two))
    msg = cv.encode_header_bytes(5, cv.RECORDER_FRAME, cv.RECORDER_PROGRESS_TOPIC, first)
    first.check(cv.RECORDER_PROGRESS_TOPIC, msg)
    with pytest.raises(Unauthenticated):
        second.check(cv.RECORDER_PROGRESS_TOPIC, msg)
    with pytest.raises(StartError, match=r"run\.json"):
        check_start_id("0" * 31, "run.json")


def test_an_answer_holds_only_for_its_own_query_and_run_key():
    start, nonce = new_start_id(), new_nonce()
    assert decode_query(encode_query(nonce)) == nonce
    answer = encode_answer(start, nonce, Authenticator(start_key(RUN_KEY, start)))
    assert verify_answer(answer, RUN_KEY, nonce) == start
    assert verify_answer(answer, RUN_KEY, new_nonce()) is None          # recorded earlier, replayed
    assert verify_answer(answer, "77" * 32, nonce) is None              # another run file's
    forged = encode_answer(start, nonce, Authenticator("00" * 32))      # a stranger's
    assert verify_answer(forged, RUN_KEY, nonce) is None
    assert verify_answer(answer[:-8], RUN_KEY, nonce) is None           # cut short


def test_a_flood_of_queries_gets_a_bounded_number_of_answers():
    now = [0.0]
    budget = AnswerBudget(per_s=20, burst=10, clock=lambda: now[0])
    assert sum(budget.take() for _ in range(1000)) == 10
    now[0] += 1.0
    assert sum(budget.take() for _ in range(1000)) == 10   # the burst again, no more


def _run_json(out, **fields):
    out.mkdir(parents=True, exist_ok=True)
    RunDir(out).run_info.write_text(json.dumps({"run_id": "r1", **fields}))


def test_the_leader_s_launcher_rejoins_an_unended_start_and_begins_a_new_one_otherwise(tmp_path):
    start = new_start_id()
    never_asked = lambda: pytest.fail("the leader's launcher asks nobody")  # noqa: E731
    assert choose_start(tmp_path / "fresh", "r1", True, never_asked).rejoined is False
    _run_json(tmp_path / "killed", start_id=start)
    assert choose_start(tmp_path / "killed", "r1", True, never_asked) == Start(start, True)
    _run_json(tmp_path / "ended", start_id=start, ended=True)
    again = choose_start(tmp_path / "ended", "r1", True, never_asked)
    assert not again.rejoined and again.start_id != start
    _run_json(tmp_path / "other_run", start_id=start)
    assert unended_start(tmp_path / "other_run", "r2") is None
    assert unended_start(tmp_path / "other_run", None) is None


def test_another_launcher_joins_the_leader_s_start_and_refuses_a_directory_of_an_unended_other(tmp_path):
    start, other = new_start_id(), new_start_id()
    assert choose_start(tmp_path / "fresh", "r1", False, lambda: start) == Start(start, False)
    _run_json(tmp_path / "same", start_id=start)
    assert choose_start(tmp_path / "same", "r1", False, lambda: start) == Start(start, True)
    _run_json(tmp_path / "ended", start_id=other, ended=True)
    assert choose_start(tmp_path / "ended", "r1", False, lambda: start) == Start(start, False)
    _run_json(tmp_path / "stale", start_id=other)
    with pytest.raises(LaunchError, match=f"holds start {other[:8]} .* leader is in start {start[:8]}"):
        choose_start(tmp_path / "stale", "r1", False, lambda: start)
    # What the nodes get: the start's key, never the run file's.
    env = Start(start, False).node_env(RUN_KEY)
    assert env["EL_RUN_KEY"] == start_key(RUN_KEY, start) and env["EL_RUN_START"] == start


DURATION = 3.0


def _secrets_in(run_dir, secret: str) -> list[str]:
    """Files of the run directory whose bytes hold ``secret``."""
    return [str(p) for p in run_dir.rglob("*") if p.is_file() and secret.encode() in p.read_bytes()]


def _start_one(tmp_path, run_file, domain):
    """The first start: agent_3's mu set to 4 while the run stands (its leader stopped), by a
    client whose seal a stranger on the domain sees go by (the probe prints it)."""
    out = tmp_path / "r1"
    run = el_popen("run", "--run-file", run_file, "--out", out, "--stall-timeout", 600)
    leader = None
    try:
        wait_for_simulated_time(out, 0.1, timeout=120)
        leader = pause_leader(out)
        _, env = ctl_command(RunDir(out).read_run_info())
        env["PYTHONPATH"] = os.pathsep.join(str(p) for p in sorted((ROOT / "ros_ws" / "src").iterdir()))
        probe = subprocess.run([python(), str(ROOT / "tests" / "ctl_probe.py"), "agent_3", "mu=4", "operator_token"],
                               capture_output=True, text=True, timeout=120, env=env)
    finally:
        resume(leader)
        text, _ = run.communicate(timeout=300)
    assert run.returncode == 0, text
    assert probe.returncode == 0, probe.stderr
    changed, read_back = json.loads(probe.stdout.strip().splitlines()[-1])
    assert changed["ok"] and changed["value"] == 4.0, changed
    assert read_back == {"get": "operator_token", "ok": True, "value": ""}, read_back
    return out, changed["seal"]


@pytest.mark.system
@pytest.mark.slow
def test_a_seal_and_the_samples_of_one_start_change_nothing_in_the_next_start_of_the_same_run_file(tmp_path):
    """Start 1 of a run file takes a sealed change of agent_3's mu; a stranger without the key
    sends that seal into start 2 of the same run file, and replays start 1's recorded samples of
    agent_3 (which differ from start 2's after that change) for the steps agent_3 takes next.
    Start 2 refuses both, counts the samples as unauthenticated, restarts a node the fault storm
    kills into its own start, and equals the reference without the change bit for bit. No file
    of either start holds the seal."""
    lease = DomainLease()
    domain = lease.domain_id
    lease.release()
    run_file = tmp_path / "lab.run"
    res = el("run-file", SCENARIOS / "paper.yaml", run_file, "--duration", DURATION, "--domain-id", domain)
    assert res.returncode == 0, res.stderr
    first, token = _start_one(tmp_path, run_file, domain)
    sc = load_scenario(SCENARIOS / "paper.yaml").with_duration(DURATION)
    k = json.loads((RunDir(first).report("agent_3")).read_text())["gain_changes"][0]["k"]
    changed = run_reference(sc, gain_changes=[GainChange(3, k, ControllerGains(4.0, 16.0, 25.0, None),
                                                         ObserverGains(1.0, 5.0))])
    assert np.array_equal(collect_trajectories(sc, first).q, changed.q)   # start 1 took the change

    env = probe_env(domain)
    env["PYTHONPATH"] = os.pathsep.join(str(p) for p in sorted((ROOT / "ros_ws" / "src").iterdir()))
    inject = subprocess.Popen([python(), str(ROOT / "tests" / "inject_replay.py"), str(RunDir(first).bag), token],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    up = select.select([inject.stdout], [], [], 60)[0]
    if not up:
        inject.kill()
    assert up and inject.stdout.readline().strip() == "ready", inject.communicate(timeout=30)
    second = tmp_path / "r2"
    run = el_popen("run", "--run-file", run_file, "--out", second, "--fault-storm", 1.5, "--fault-seed", 3)
    sent, errors = inject.communicate(timeout=180)
    text, _ = run.communicate(timeout=300)
    assert run.returncode == 0, text
    sent = json.loads(sent.strip().splitlines()[-1])
    assert sent["seal"] == {"ok": False, "reason": sent["seal"]["reason"]}, sent
    assert "its seal does not hold" in sent["seal"]["reason"], sent
    assert sent["samples"] >= 1000, (sent, errors)
    assert json.loads((RunDir(second).report("agent_3")).read_text())["gain_changes"] == []

    one, two = (RunDir(d).read_run_info() for d in (first, second))
    assert one["run_id"] == two["run_id"] and one["start_id"] != two["start_id"], (one, two)
    assert "restart: " in text and "started again" in text, text    # the storm's node rejoined start 2
    reference = run_reference(sc)
    traj, bag = collect_trajectories(sc, second), read_recording(second).traj
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(traj, name), getattr(reference, name)), name
        assert np.array_equal(getattr(bag, name), getattr(reference, name)), name
    reports = [json.loads((RunDir(second).report(f"agent_{i}")).read_text()) for i in sc.agent_ids]
    assert sum(r["unauthenticated"] for r in reports) > 100, [r["unauthenticated"] for r in reports]
    assert all(r["conflicting_samples"] == 0 for r in reports), reports
    tag = token.partition(":")[2]
    assert _secrets_in(first, tag) == [] and _secrets_in(second, tag) == []

