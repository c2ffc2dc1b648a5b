"""Teams of URDF robots as real processes, and the URDF arms of Table I against the analytic ones."""
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import SCENARIOS
from el_analysis.recording import read_recording
from el_analysis.report import analyse, write_report
from el_bringup.launcher import collect_trajectories
from el_experiment.metrics import actuation, metrics, stacked_errors
from el_experiment.reference import run_reference
from el_experiment.scenario import load_scenario
from sysutil import el

ROBOTS = SCENARIOS / "robots"
SERIES = ("q", "dq", "effort", "r_hat", "v_hat", "commanded")


@pytest.mark.system
def test_a_lockstep_run_of_the_six_joint_team_equals_its_reference_bit_for_bit(tmp_path):
    """Five processes simulating UR3, UR5, UR10 and two UR5s with payloads through pinocchio: the
    agents' own records and the bag both equal the in-process run exactly, and every message
    names its model's joints."""
    sc = load_scenario(ROBOTS / "ur_team.yaml").with_duration(0.25)
    res = el("run", ROBOTS / "ur_team.yaml", "--duration", 0.25, "--out", tmp_path / "run")
    assert res.returncode == 0, res.stdout + res.stderr
    ref = run_reference(sc)
    sent, bag = collect_trajectories(sc, tmp_path / "run"), read_recording(tmp_path / "run").traj
    for name in SERIES:
        assert np.array_equal(getattr(sent, name), getattr(ref, name)), name
        assert np.array_equal(getattr(bag, name), getattr(ref, name)), name
    # The actuators saturated (the run is within its ratings only by saturation), and applied no more.
    limits = np.array([a.effort_limit for a in sc.agents])
    assert (np.abs(ref.commanded[1:]) > limits).any()
    assert (np.abs(bag.effort[1:]) <= limits * (1 + 1e-12)).all()   # a mean of values at most the rating
    # The analysis of the bag gives the reference's actuation, and its report the Actuators table.
    doc = analyse(tmp_path / "run", figures=False)
    assert doc["actuation"] == actuation(ref, sc) and max(doc["actuation"]["agent_5"]["saturated_share"]) > 0
    write_report(read_recording(tmp_path / "run"), doc, [], tmp_path)
    report = (tmp_path / "report.md").read_text()
    assert "## Actuators" in report and "| agent_5 | wrist_3_joint | 28 |" in report
    names = {}
    with open(next((tmp_path / "run" / "bag").glob("*.mcap")), "rb") as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/el/leader/state", "/el/agent_3/state", "/el/agent_3/errors"]):
            names.setdefault(channel.topic, list(msg.name))
    assert names["/el/agent_3/state"] == list(sc.agent(3).model.joint_names) and len(names["/el/agent_3/state"]) == 6
    assert names["/el/leader/state"] == [f"joint{k}" for k in range(1, 7)]
    assert names["/el/agent_3/errors"][0] == "tracking/shoulder_pan_joint"


@pytest.mark.slow
def test_the_urdf_arms_of_table_i_reproduce_the_analytic_continuous_law_run():
    """The continuous law is smooth, so the two models' runs stay together: over six switches
    they differ by rounding (measured over the whole 40 s: 3e-16 rad in q, 2e-13 N m in the
    effort, docs/models.md), far below the tracking error."""
    cut = 6.0
    analytic = run_reference(load_scenario(SCENARIOS / "paper_eps.yaml").with_duration(cut))
    urdf = run_reference(load_scenario(ROBOTS / "paper_eps_urdf.yaml").with_duration(cut))
    for name in SERIES:
        diff = float(np.nanmax(np.abs(getattr(analytic, name) - getattr(urdf, name))))
        assert diff < 1e-11, (name, diff)
    assert float(np.nanmax(stacked_errors(analytic)["err_q"][-1000:])) > 1e-4   # what 1e-11 is small against


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur_team", "seven_joint_team"])
def test_a_shipped_team_reaches_the_leader_by_t_10_within_its_actuators_ratings(name):
    """Claim 1 of the shipped teams with their designed gains (scripts/el gains --design
    --within-limits), their payloads, heavier links and friction, and their actuators saturating
    at the URDFs' ratings; claims 2 and 3 need the whole 40 s (docs/models.md gives them)."""
    sc = load_scenario(ROBOTS / f"{name}.yaml").with_duration(10.5)
    traj = run_reference(sc)
    doc = metrics(traj, sc, "reference")
    claim1 = next(c for c in doc["claims"] if c["id"] == 1)
    assert claim1["pass"] is True, claim1
    limits = np.array([a.effort_limit for a in sc.agents])
    assert (np.abs(traj.effort[1:]) <= limits * (1 + 1e-12)).all()
    # Tracking, before the outage: the strong joints (rated 50 N m or more) saturate in under 1 %
    # of the periods; the wrists, rated 12 to 28 N m against the same scalar gains, in up to half
    # of them (docs/models.md).
    saturated = ~np.isclose(traj.commanded[5001:10000], traj.effort[5001:10000], rtol=1e-12, atol=0.0)
    assert saturated[:, limits >= 50.0].mean(axis=0).max() < 0.01
