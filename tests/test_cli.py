"""The command line as a user types it: the demo drives the launcher library and the reference
run through their typed options, and prints every scenario's claims."""
import json
import os
import time
from pathlib import Path

import pytest

from conftest import SCENARIOS
from el_bringup.benchmarks.recording import write_reference_bag
from el_bringup.launcher import EXIT_CLAIMS_FAILED
from el_bringup.supervision.processes import DomainLease
from el_experiment.reference import run_reference
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario
from sysutil import el

pytestmark = pytest.mark.cli


def test_reference_demo_prints_each_scenarios_claims(tmp_path):
    res = el("demo", "--mode", "reference", "--duration", "1", "--out", tmp_path, timeout=240)
    assert res.returncode == 0, res.stdout + res.stderr
    for name in ("paper", "paper_mu4", "paper_eps"):
        assert f"{name}: reference run of 1 s in " in res.stdout
        doc = json.loads((tmp_path / RunDir(name).metrics).read_text())
        assert doc["scenario"] == name and doc["duration_s"] == 1.0
    # A 1 s cut reaches no claim's window: each is "n/a", none is judged.
    assert res.stdout.count("n/a (run ends before the claim's window)") >= 9
    assert res.stdout.rstrip().endswith(f"demo: runs are in {tmp_path}/; each run's report is RUN/report/report.html")


@pytest.mark.system
def test_a_run_takes_ros_domain_id_from_the_environment_as_ros_tools_do(tmp_path):
    lease = DomainLease()
    domain = lease.domain_id
    lease.release()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    res = el("run", "paper", "--duration", "0.2", "--no-record", "--out", tmp_path / "run", env=env, timeout=180)
    assert res.returncode == 0, res.stdout + res.stderr
    assert f"on ROS_DOMAIN_ID={domain} " in res.stdout
    assert "paper: lockstep run: 100% 0.2/0.2 s simulated [" in res.stdout, res.stdout
    assert json.loads((tmp_path / "run" / "run.json").read_text())["domain_id"] == domain
    # The run is over: a request to one of its nodes says so at once instead of waiting for a service.
    t0 = time.monotonic()
    ctl = el("ctl", tmp_path / "run", "param", "get", "agent_3", "mu", timeout=60)
    assert ctl.returncode == 1 and time.monotonic() - t0 < 15, ctl.stderr
    assert ctl.stderr.strip().splitlines() == [ctl.stderr.strip()] and "agent_3 (pid " in ctl.stderr, ctl.stderr
    assert "is not running" in ctl.stderr


@pytest.mark.parametrize("field, value, needle", [("domain_id", 300, "domain_id 300 is not a ROS_DOMAIN_ID"),
                                                  ("domain_id", True, "domain_id True is not"),
                                                  ("fastdds_profile", None, "no fastdds_profile")])
def test_a_bad_run_json_is_one_line_before_any_dds(tmp_path, field, value, needle):
    info = {"domain_id": 5, "fastdds_profile": "/nonexistent.xml", "pids": {}, field: value}
    RunDir(tmp_path).run_info.write_text(json.dumps(info))
    res = el("ctl", tmp_path, "param", "get", "agent_1", "mu", timeout=60)
    assert res.returncode == 2 and res.stderr.strip().splitlines() == [res.stderr.strip()], res.stderr
    assert needle in res.stderr, res.stderr


@pytest.mark.parametrize("value", ["300", "x"])
def test_a_malformed_ros_domain_id_in_the_environment_is_one_line_before_any_process(tmp_path, value):
    env = dict(os.environ, ROS_DOMAIN_ID=value)
    res = el("run", "paper", "--out", tmp_path / "never", env=env, timeout=60)
    assert res.returncode == 2 and res.stderr.strip().splitlines() == [res.stderr.strip()], res.stderr
    assert f"ROS_DOMAIN_ID='{value}' in the environment" in res.stderr and not (tmp_path / "never").exists()


def _failing_variant(tmp_path) -> Path:
    """paper_beta0 (no robust term: it fails claim 1, tests/test_reference_claims.py) claiming 1."""
    text = (SCENARIOS / "variants" / "paper_beta0.yaml").read_text()
    path = tmp_path / "beta0_claims_1.yaml"
    path.write_text(text.replace("expect_claims: []", "expect_claims: [1]"))
    assert "expect_claims: [1]" in path.read_text()
    return path


def test_a_reference_run_whose_expected_claim_fails_exits_with_the_claims_code(tmp_path):
    res = el("reference", _failing_variant(tmp_path), "--duration", "10", "--out", tmp_path / "ref", timeout=120)
    assert "*claim 1: FAIL" in res.stdout, res.stdout
    assert res.returncode == EXIT_CLAIMS_FAILED, res.stdout + res.stderr


def test_a_cut_run_judges_no_claim_whose_window_it_does_not_cover(tmp_path):
    res = el("reference", "paper", "--duration", "30", "--out", tmp_path / "ref", timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "*claim 1: PASS" in res.stdout and "*claim 3: n/a (run ends before the claim's window)" in res.stdout
    # Not on a terminal: progress as lines, with the elapsed time and an estimate of the rest.
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("paper: reference run: ")]
    assert lines[-1].startswith("paper: reference run: 100% 30/30 s simulated [") and "<" in lines[-1], res.stderr


def test_analyze_of_a_bag_whose_expected_claim_fails_exits_with_the_claims_code(tmp_path):
    sc = load_scenario(_failing_variant(tmp_path)).with_duration(10.0)
    write_reference_bag(sc, run_reference(sc), tmp_path / "run" / "bag")
    res = el("analyze", tmp_path / "run", "--no-figures", timeout=180)
    assert "*claim 1: FAIL" in res.stdout, res.stdout
    assert res.returncode == EXIT_CLAIMS_FAILED, res.stdout + res.stderr


@pytest.mark.system
@pytest.mark.slow
def test_a_distributed_run_whose_expected_claim_fails_exits_with_the_claims_code(tmp_path):
    res = el("run", _failing_variant(tmp_path), "--duration", "10", "--no-record", "--out", tmp_path / "run",
             timeout=300)
    assert "*claim 1: FAIL" in res.stdout, res.stdout + res.stderr
    assert res.returncode == EXIT_CLAIMS_FAILED, res.stdout + res.stderr
