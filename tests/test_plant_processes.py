"""Plants outside the agents (``plant: {process: separate | external}``): the run's own plant nodes
give their references bit for bit (the model engine and MuJoCo), survive a SIGKILL, and a plant a
user wrote with plain rclpy (tests/external_plant.py) is driven to track, in lockstep following
docs/protocol.md and in realtime (its stall named); an external plant that never speaks ends the run in one line."""
import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import SCENARIOS
from el_analysis.recording import read_recording
from el_bringup.launcher import collect_trajectories
from el_bringup.supervision.processes import DomainLease
from el_experiment.overrides import load_scenario_with
from el_experiment.reference import run_reference
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario
from sysutil import el, el_popen, kill_node, node_pid, probe_env, python, wait_for_simulated_time

PAPER_URDF = SCENARIOS / "robots" / "paper_urdf.yaml"
UR_TEAM = SCENARIOS / "robots" / "ur_team.yaml"
PLANT_SCRIPT = SCENARIOS.parent / "tests" / "external_plant.py"

pytestmark = pytest.mark.system
EXTERNAL_MU = 0.1
"""The paper's mu = 1.5 damps the light arms of Table I within 0.4 ms: a torque held over the
1 ms communication period (an outside plant's default control period) would make it unstable
(docs/models.md, "Where the plant runs")."""
REALTIME_PERIOD_S = 0.01
"""Realtime runs here command at 100 Hz: at 200 Hz a run's eleven processes saturate two cores
(measured: 130-187 Hz held, late ticks of 60-155 ms at the 99th percentile), at 100 Hz 97 Hz is held."""
REALTIME_GAINS = ("controller.mu=0.05", "controller.eta=4", "controller.beta=5", "controller.epsilon=0.05")


def _bag_counts(out):
    meta = yaml.safe_load((RunDir(out).bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}


def _equal_to_reference(sets, duration, out):
    sc = load_scenario_with(sets[0], sets[1]).with_duration(duration)
    ref = run_reference(sc)
    sent, bag = collect_trajectories(sc, out), read_recording(out).traj
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(sent, name), getattr(ref, name)), name
        assert np.array_equal(getattr(bag, name), getattr(ref, name)), name
    return sc


def test_separate_plant_nodes_give_the_reference_bit_for_bit_and_the_bag_has_their_topics(tmp_path):
    """Five plant nodes (pinocchio's tree), each commanded once per communication period."""
    sets = ["plant.process=separate"]
    res = el("run", PAPER_URDF, "--duration", 0.3, "--out", tmp_path, *(f"--set={s}" for s in sets))
    assert res.returncode == 0, res.stdout + res.stderr
    sc = _equal_to_reference((PAPER_URDF, sets), 0.3, tmp_path)
    counts = _bag_counts(tmp_path)
    steps = round(sc.duration_s / sc.period_s)
    for i in sc.agent_ids:
        # Every state from t = 0 to the end, and a command for every state but the last.
        assert counts[f"/el/agent_{i}/joint_states"] == steps + 1
        assert counts[f"/el/agent_{i}/effort_controller/commands"] == steps
        report = json.loads(RunDir(tmp_path).report(f"plant_{i}").read_text())
        assert report["conflicting_commands"] == 0 and report["dropped"] == 0


@pytest.mark.slow
def test_separate_mujoco_plants_of_an_industrial_team_give_the_reference_bit_for_bit(tmp_path):
    """UR arms in MuJoCo with their joint limits and ratings, a 0.5 ms control period."""
    sets = ["plant.process=separate", "plant.engine=mujoco", "control_period_s=0.0005"]
    res = el("run", UR_TEAM, "--duration", 0.1, "--out", tmp_path, *(f"--set={s}" for s in sets))
    assert res.returncode == 0, res.stdout + res.stderr
    sc = _equal_to_reference((UR_TEAM, sets), 0.1, tmp_path)
    counts = _bag_counts(tmp_path)
    assert counts["/el/agent_1/joint_states"] == 2 * round(sc.duration_s / sc.period_s) + 1


@pytest.mark.alone   # realtime
def test_a_realtime_run_with_separate_mujoco_plants_records_every_state_and_command(tmp_path):
    sets = ["plant.process=separate", "plant.engine=mujoco", "communication_period_s=0.005", *REALTIME_GAINS]
    res = el("run", PAPER_URDF, "--mode", "realtime", "--duration", 2.0, "--out", tmp_path,
             *(f"--set={s}" for s in sets))
    assert res.returncode == 0, res.stdout + res.stderr
    counts, run = _bag_counts(tmp_path), RunDir(tmp_path)
    for i in range(1, 6):
        plant = json.loads(run.report(f"plant_{i}").read_text())["published"]
        agent = json.loads(run.report(f"agent_{i}").read_text())["published"]
        states, commands = f"/el/agent_{i}/joint_states", f"/el/agent_{i}/effort_controller/commands"
        # Every message its nodes published is in the bag. Ticks a loaded machine skips are not sent:
        # thirteen processes at 200 Hz on two cores send 2 to 80 % of them (measured, runs alone), so
        # the count is only asked to show that the run ran.
        assert counts[states] == plant[states] > 0
        assert counts[commands] == agent[commands] > 0


def _joint_states(out, agent_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stamps [s], velocities and efforts of agent i's joint_states in the bag, as any MCAP reader sees them."""
    with open(RunDir(out).bag / "bag_0.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        rows = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.velocity, m.effort)
                for _, _, _, m in reader.iter_decoded_messages(topics=[f"/el/agent_{agent_id}/joint_states"])]
    stamps, dq, effort = zip(*rows)
    return np.array(stamps) - stamps[0], np.array(dq), np.array(effort)


@pytest.mark.alone   # realtime
def test_a_plant_node_applies_no_effort_while_its_stalled_agent_sends_none_and_the_arm_is_caught_again(tmp_path):
    """agent_1 (the lightest arm, its plant a node of its own) is frozen (SIGSTOP) for 0.2 s: the
    plant stops applying its last command 3 control periods after it came (a driver's watchdog),
    so the arm coasts rather than being driven by a stale torque, and it is caught again."""
    sets = ["agents[0].plant.process=separate", f"communication_period_s={REALTIME_PERIOD_S}", *REALTIME_GAINS]
    run = el_popen("run", PAPER_URDF, "--mode", "realtime", "--duration", 3.0, "--out", tmp_path,
                   *(f"--set={s}" for s in sets))
    try:
        wait_for_simulated_time(tmp_path, 1.2, timeout=120)
        pid = node_pid(tmp_path, "agent_1")
        os.kill(pid, signal.SIGSTOP)
        time.sleep(0.2)
        os.kill(pid, signal.SIGCONT)
        out, _ = run.communicate(timeout=300)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, out
    report = json.loads(RunDir(tmp_path).report("plant_1").read_text())
    assert report["timed_out_periods"] >= 0.1 / REALTIME_PERIOD_S, report
    t, dq, effort = _joint_states(tmp_path, 1)
    coasting = np.all(effort == 0.0, axis=1) & (t > 1.0)
    assert coasting.sum() >= 0.1 / REALTIME_PERIOD_S           # the states of the stall say: no effort
    speed = np.linalg.norm(dq, axis=1)
    # No faster during the stall than in the first second's transient.
    assert speed[coasting].max() <= speed[t < 1.0].max(), (speed[coasting].max(), speed[t < 1.0].max())
    traj = read_recording(tmp_path).traj
    err = np.linalg.norm(traj.q[:, 0] - traj.q0, axis=1)
    last = err[-round(0.5 / REALTIME_PERIOD_S):]
    assert np.median(last[np.isfinite(last)]) < 0.3 * err[0], (err[0], last)   # a step a late tick missed: NaN


@pytest.mark.slow
def test_a_plant_node_killed_mid_run_is_started_again_and_the_run_equals_its_reference(tmp_path):
    sets = ["plant.process=separate"]
    run = el_popen("run", PAPER_URDF, "--duration", 1.5, "--out", tmp_path, "--respawn", "plant_3",
                   "--stall-timeout", 300, *(f"--set={s}" for s in sets))
    try:
        wait_for_simulated_time(tmp_path, 0.5, timeout=120)
        kill_node(tmp_path, "plant_3")
        out, _ = run.communicate(timeout=300)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, out
    _equal_to_reference((PAPER_URDF, sets), 1.5, tmp_path)
    report = json.loads(RunDir(tmp_path).report("plant_3").read_text())
    assert report["resumed_from_step"] is not None


def _external(tmp_path, mode: str, duration: float, bad: bool = False, period_s: float = 0.001,
              gains: tuple[str, ...] = (f"controller.mu={EXTERNAL_MU}",), pause_at: float | None = None):
    """Agent 1's plant is tests/external_plant.py, started before the run, 0.2 rad off the
    scenario's q0 (the run must take the plant's), commanded once per communication period."""
    lease = DomainLease()
    domain = lease.domain_id
    lease.release()
    arm = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())["agents"][0]["arm"]
    params = ",".join(str(arm[k]) for k in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2"))
    q0 = "0.3,1.1"
    plant = subprocess.Popen([python(), str(PLANT_SCRIPT), "1", mode, str(round(period_s * 1e9)), "1e-4", q0, "-0.5,-0.6", params,
                              *(["--bad"] if bad else [])], env=probe_env(domain), stdout=subprocess.PIPE, text=True)
    try:
        args = ("run", PAPER_URDF, "--mode", mode, "--duration", duration, "--out", tmp_path, "--domain-id", domain,
                "--set", "agents[0].plant.process=external", *(f"--set={g}" for g in gains),
                "--set", f"communication_period_s={period_s}")
        if pause_at is None:
            res = el(*args)
        else:
            run = el_popen(*args)
            wait_for_simulated_time(tmp_path, pause_at, timeout=120)
            plant.send_signal(signal.SIGUSR1)          # the robot's driver sends nothing for 0.3 s
            out, _ = run.communicate(timeout=300)
            res = subprocess.CompletedProcess(args, run.returncode, out, "")
    finally:
        plant.send_signal(signal.SIGTERM)
        said, _ = plant.communicate(timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    traj = read_recording(tmp_path).traj
    return traj, json.loads(said.strip().splitlines()[-1]), json.loads(RunDir(tmp_path).report("agent_1").read_text())


def _tracking(traj, agent_index: int = 0) -> tuple[float, float]:
    err = np.linalg.norm(traj.q[:, agent_index] - traj.q0, axis=1)
    return float(err[0]), float(err[-1])


@pytest.mark.slow
def test_a_plain_rclpy_plant_is_driven_to_track_in_lockstep_following_the_protocol(tmp_path):
    traj, plant, report = _external(tmp_path, "lockstep", 3.0, bad=True)
    assert np.allclose(traj.q[0, 0], [0.3, 1.1])              # the plant's initial state, recorded
    start, end = _tracking(traj)
    assert end < 0.1 * start, (start, end)
    assert plant["n"] == 3000                                  # one round trip per communication period
    assert report["dropped"] >= plant["bad_sent"] == 2         # wrong names, a NaN: refused


@pytest.mark.alone   # realtime: the other worker's runs would take the cores its ticks need
def test_a_plain_rclpy_plant_is_driven_to_track_in_realtime_and_its_stall_is_named(tmp_path):
    """With gains a 10 ms hold and a period's latency keep stable (the paper's diverge: measured,
    velocities of 1e4 rad/s); the plant sends nothing for 0.3 s from t = 1 s: the agent names the
    stale states and sends zero effort meanwhile, then tracks again."""
    traj, _, report = _external(tmp_path, "realtime", 4.0, period_s=REALTIME_PERIOD_S, pause_at=1.0,
                                    gains=REALTIME_GAINS)
    err = np.linalg.norm(traj.q[:, 0] - traj.q0, axis=1)
    last = err[-round(0.5 / REALTIME_PERIOD_S):]
    assert np.median(last[np.isfinite(last)]) < 0.3 * err[0], (err[0], last)
    # Ticks a loaded machine skips are not sent (30 to 95 % of them are: measured).
    assert report["published"]["/el/agent_1/effort_controller/commands"] > 0.25 * 4.0 / REALTIME_PERIOD_S
    assert report["realtime"]["stale_plant_commands"] > 0
    assert "no joint_states younger than" in (RunDir(tmp_path).logs / "agent_1.log").read_text()


def test_an_external_plant_that_never_publishes_ends_the_run_naming_agent_and_topic(tmp_path):
    res = el("run", PAPER_URDF, "--duration", 1.0, "--out", tmp_path, "--set", "agents[1].plant.process=external",
             timeout=120)
    assert res.returncode == 1
    assert "agent_2: no joint_states on /el/agent_2/joint_states" in res.stdout + res.stderr


def test_a_plant_outside_the_agent_needs_a_urdf_model(tmp_path):
    res = el("run", SCENARIOS / "paper.yaml", "--duration", 0.1, "--out", tmp_path, "--set", "plant.process=separate")
    assert res.returncode == 2
    assert "plant.process (for agents[0]): separate: a plant outside the agent needs a URDF model" in res.stdout + \
        res.stderr
    assert load_scenario(PAPER_URDF).agents[0].process == "node"
