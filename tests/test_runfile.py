"""The run file: written readable by its owner only, read back whole, and every damaged,
foreign, exposed or edited copy refused in one line naming the file."""
import dataclasses
import json
import os
import stat

import pytest

from conftest import SCENARIOS
from el_experiment.runfile import RunFileError, new_run_file, read_run_file, write_run_file
from el_experiment.scenario import load_scenario

PAPER = load_scenario(SCENARIOS / "paper.yaml")


@pytest.fixture
def written(tmp_path):
    path = tmp_path / "lab.run"
    rf = new_run_file(PAPER, 55, "lockstep", duration_s=3.0, discovery_server="10.0.0.1:11811",
                      interfaces=("veth0",))
    write_run_file(rf, path)
    return rf, path


def test_a_run_file_reads_back_as_written_and_is_its_owners_only(written, tmp_path):
    rf, path = written
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    back = read_run_file(path)
    assert back == rf and len(bytes.fromhex(back.key)) == 32
    sc = back.scenario(tmp_path / "scenario.yaml")
    assert sc.duration_s == 3.0 and sc.agents == PAPER.agents and sc.topology == PAPER.topology
    assert back.same_scenario(PAPER) and not back.same_scenario(load_scenario(SCENARIOS / "paper_mu4.yaml"))
    other = new_run_file(PAPER, 55, "lockstep")
    assert other.key != rf.key and other.run_id != rf.run_id


def _rewrite(path, text):
    path.write_text(text)
    os.chmod(path, 0o600)


@pytest.mark.parametrize("damage, needle", [
    (lambda p: os.chmod(p, 0o644), "may be read by others (mode 0644)"),
    (lambda p: _rewrite(p, p.read_text()[:200]), "is truncated or not JSON"),
    (lambda p: _rewrite(p, p.read_text().replace('"domain_id": 55', '"domain_id": 56')), "its checksum does not hold"),
    (lambda p: _rewrite(p, json.dumps({"format": "rosbag2", "x": 1})), "is not a run file of this project"),
    (lambda p: _rewrite(p, "[1, 2]"), "is not a run file of this project"),
    (lambda p: p.unlink(), "cannot be read: No such file or directory"),
    (lambda p: (p.unlink(), p.mkdir()), "is not a regular file"),
])
def test_a_damaged_exposed_or_foreign_run_file_is_one_line_naming_it(written, damage, needle):
    _, path = written
    damage(path)
    with pytest.raises(RunFileError) as err:
        read_run_file(path)
    text = str(err.value)
    assert needle in text and str(path) in text and "\n" not in text


def test_a_run_file_whose_fields_were_rewritten_consistently_is_still_checked(written):
    rf, path = written
    write_run_file(dataclasses.replace(rf, domain_id=500), path)    # a valid checksum over a bad field
    with pytest.raises(RunFileError, match=r"domain_id 500 is not in 0\.\.101"):
        read_run_file(path)


def test_a_run_directory_names_every_file_of_a_run_and_a_fresh_start_finds_what_to_remove(tmp_path):
    """RunDir: each node's files where the launcher, the analysis and the user guide say, run.json
    written whole, and the files a restarted node resumes from (journals, an agent's gain changes,
    the leader's epoch) are those a fresh start into the directory removes."""
    from el_experiment.run_dir import RunDir
    run = RunDir(tmp_path / "run")
    run.make()
    assert {p.name for p in run.root.iterdir()} == {"logs", "params", "reports", "samples"}
    assert run.report("agent_3") == tmp_path / "run" / "reports" / "agent_3.json"
    assert run.journal("leader").parent == run.progress("agent_3").parent == run.samples
    run.write_run_info({"domain_id": 7, "pids": {}})
    assert run.read_run_info() == {"domain_id": 7, "pids": {}} and not list(run.root.glob("*.tmp"))
    run.run_info.write_text("[1, 2]")
    with pytest.raises(ValueError, match="not a JSON object"):
        run.read_run_info()
    assert run.resumable() == []
    for p in (run.journal("agent_1"), run.samples / "agent_1.gains.jsonl", run.leader_start, run.progress("agent_1"),
              run.agent_samples(1)):
        p.write_text("x")
    assert [p.name for p in run.resumable()] == ["agent_1.gains.jsonl", "agent_1.journal", "leader.start"]
