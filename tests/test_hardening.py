"""Adversarial cases, each as a user would meet it: stray and forged traffic during a
run, legal fast switching, bad files and arguments, a stalled node, a full disk, an interrupted
launcher, a realtime run that cannot hold its rate, and the sockets of a single-host run."""
import contextlib
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import SCENARIOS
from el_analysis.report import published_not_recorded
from el_bringup.benchmarks.recording import write_reference_bag
from el_bringup.launcher import collect_trajectories, stray_traffic
from el_bringup.supervision.processes import DomainLease
from el_experiment.reference import run_reference
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario
from sysutil import (
    ROOT,
    el,
    el_popen,
    node_pid,
    node_processes,
    probe_env,
    python,
    udp_bindings,
    wait_for_simulated_time,
)

PAPER = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())


def _free_domain() -> int:
    lease = DomainLease()
    domain = lease.domain_id
    lease.release()
    return domain


def _max_diff(a, b) -> float:
    return max(float(np.max(np.abs(getattr(a, n) - getattr(b, n)))) for n in ("q", "dq", "effort", "r_hat", "v_hat"))


def _reports(out: Path) -> dict:
    return {p.stem: json.loads(p.read_text()) for p in (RunDir(out).reports).glob("agent_*.json")}


# -- bad files and arguments: one line, fast, small --

def _bad_files(tmp: Path) -> dict[str, Path]:
    files = {}

    def put(name, text=None, data=None):
        path = tmp / f"{name}.yaml"
        if data is not None:
            path.write_bytes(data)
        else:
            path.write_text(text)
        files[name] = path

    rows = [f"l{k}: &l{k} [" + ", ".join([f"*l{k - 1}"] * 9) + "]" for k in range(1, 10)]
    put("alias bomb", 'l0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n' + "\n".join(rows))
    put("deep nesting", "[" * 50000 + "]" * 50000)
    put("binary", data=bytes(range(256)) * 8)
    generated = {k: v for k, v in PAPER.items() if k not in ("agents", "graphs")}
    put("100000 generated agents", yaml.safe_dump(dict(generated, generate={"agents": 100000, "seed": 1})))
    big_mu = dict(PAPER, controller=dict(PAPER["controller"], mu=2e6))
    put("mu the nodes refuse", yaml.safe_dump(big_mu))
    tiny_h = dict(PAPER, communication_period_s=5e-7, physics_step_s=5e-8)
    put("period the nodes refuse", yaml.safe_dump(tiny_h))
    agents = [dict(a) for a in PAPER["agents"]]
    agents[0]["dq0"] = [1e200, 0.0]
    put("dq0 1e200", yaml.safe_dump(dict(PAPER, agents=agents)))
    put("escaping name", yaml.safe_dump(dict(PAPER, name="../../../x")))
    return files


EXPECTED = {"alias bomb": "alias", "deep nesting": "nest", "binary": "not UTF-8 text",
            "100000 generated agents": "at most 200", "mu the nodes refuse": "controller.mu: must be in (0, 10000]",
            "period the nodes refuse": "communication_period_s: must be in [1e-05, 1] s",
            "dq0 1e200": "agents[0].dq0[0]: must be in [-1000, 1000] rad/s",
            "escaping name": "name: must be 1-64 letters"}


# Runs a command and prints its exit code, wall time and peak memory. Measured from a small
# process: a child forked from pytest itself starts with pytest's memory high-water mark (Linux
# keeps it across exec), so wait4 on it reports pytest's size, not the command's.
# The work a refusal costs is its CPU time, which another job on the machine does not stretch as
# it does the wall time.
_MEASURE = ("import json, resource, subprocess, sys\n"
            "p = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)\n"
            "u = resource.getrusage(resource.RUSAGE_CHILDREN)\n"
            "print(json.dumps([p.returncode, u.ru_utime + u.ru_stime, u.ru_maxrss, p.stderr]))\n")


@pytest.mark.cli
def test_each_bad_file_gets_one_line_within_5_cpu_seconds_and_200_mb(tmp_path):
    for name, path in _bad_files(tmp_path).items():
        res = subprocess.run([python(), "-c", _MEASURE, str(ROOT / "scripts" / "el"), "check", str(path)],
                             capture_output=True, text=True, timeout=60)
        code, cpu_s, maxrss, err = json.loads(res.stdout)
        lines = err.strip().splitlines()
        assert code == 2, (name, err)
        assert len(lines) == 1 and lines[0].startswith(f"error: {path}: "), (name, err)
        assert EXPECTED[name] in lines[0], (name, lines[0])
        assert cpu_s < 5.0, (name, cpu_s)   # the command itself, imports included, is about 2
        assert maxrss < 200 * 1024, (name, maxrss)  # KiB


@pytest.mark.cli
def test_yaml_12_numbers_are_numbers_and_bad_arguments_one_line(tmp_path):
    text = (SCENARIOS / "paper.yaml").read_text().replace("physics_step_s: 0.0001 ", "physics_step_s: 1e-4 ")
    text = text.replace("duration_s: 40.0", "duration_s: 4.0e1")
    assert "1e-4" in text and "4.0e1" in text
    (tmp_path / "p.yaml").write_text(text)
    res = el("check", tmp_path / "p.yaml")
    assert res.returncode == 0 and "40 s, h = 1 ms, physics 0.1 ms" in res.stdout, res.stderr
    for args, needle in ((("--duration", "nan"), "--duration: must be a positive, finite"),
                         (("--duration", "0"), "--duration: must be a positive, finite"),
                         (("--domain-id", "300"), "--domain-id: must be in 0..101")):
        res = el("run", "paper", *args, "--out", tmp_path / "never")
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and needle in res.stderr, res.stderr
        assert not (tmp_path / "never").exists()


# -- stray and forged traffic: dropped, reported, and the run equals the reference --

def _inject_run(tmp_path, kinds, duration=5.0):
    domain = _free_domain()
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", duration, "--out", out, "--domain-id", domain)
    env = probe_env(domain)
    env["PYTHONPATH"] = ":".join(str(p) for p in sorted((ROOT / "ros_ws" / "src").iterdir()))
    inject = subprocess.run([python(), str(ROOT / "tests" / "inject_stray.py"), *kinds], capture_output=True,
                            text=True, timeout=120, env=env)
    text, _ = run.communicate(timeout=240)
    assert inject.returncode == 0, inject.stderr
    sent = json.loads(inject.stdout.strip().splitlines()[-1])
    return out, run.returncode, text, sent


@pytest.fixture(scope="module")
def reference_5s():
    sc = load_scenario(SCENARIOS / "paper.yaml").with_duration(5.0)
    return sc, run_reference(sc)


@pytest.fixture(scope="module")
def stray_run(tmp_path_factory):
    """One 5 s lockstep run with every kind of stray traffic at once: a sample from the far future,
    one too far ahead, a forged topology, a flood of 5000 junk samples, and thousands of plausible
    samples for the steps agent_2 is about to take, with made-up tags."""
    return _inject_run(tmp_path_factory.mktemp("stray"), ["future", "ahead", "topology", "flood", "plausible"])


@pytest.mark.system
@pytest.mark.slow
def test_future_ahead_and_forged_topology_change_nothing(stray_run, reference_5s):
    out, rc, text, sent = stray_run
    assert rc == 0, text
    assert sent["future"] == sent["ahead"] == sent["topology"] == 1 and sent["agent_2_step_seen"] >= 300
    sc, ref = reference_5s
    assert _max_diff(collect_trajectories(sc, out), ref) == 0.0
    reports = _reports(out)
    # Every agent refused the forged topology; agent 2's out-neighbours refused the stray samples.
    assert all(r["forged_topologies"] == 1 for r in reports.values()), reports
    assert sum(r["dropped"] for r in reports.values()) >= 5 + 2
    logs = "".join((RunDir(out).log(f"agent_{i}")).read_text() for i in range(1, 6))
    assert "not the scenario's topology" in logs and "its frame_id carries no tag" in logs
    assert "lost messages" not in text
    assert "note: agent_1 refused" in text and "topology updates that are not the scenario's" in text


@pytest.mark.system
@pytest.mark.slow
def test_flood_of_junk_changes_nothing_and_the_bag_keeps_it(stray_run, reference_5s):
    out, rc, text, sent = stray_run
    assert rc == 0, text
    assert sent["flood"] == 5000
    sc, ref = reference_5s
    assert _max_diff(collect_trajectories(sc, out), ref) == 0.0
    assert sum(r["dropped"] for r in _reports(out).values()) > 1000
    # The bag holds agent 2's genuine samples and nothing else: the recorder refused the
    # stranger's, which carry no tag of the run's key, and counted them.
    with np.load(RunDir(out).agent_samples(2)) as sent_by_agent:
        genuine = {(int(k) * 1_000_000, tuple(q)) for k, q in zip(sent_by_agent["k"], sent_by_agent["q"])}
    with open(RunDir(out).bag / "bag_0.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        in_bag = {(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, tuple(m.position))
                  for _, _, _, m in reader.iter_decoded_messages(topics=["/el/agent_2/state"])}
    assert len(genuine) == 5001 and genuine == in_bag
    recorder = json.loads((RunDir(out).report("recorder")).read_text())
    assert recorder["unauthenticated"]["/el/agent_2/state"] > 1000


@pytest.mark.system
@pytest.mark.slow
def test_plausible_samples_of_a_writer_without_the_key_are_refused_and_the_run_is_the_reference(
        stray_run, reference_5s):
    """The stranger's samples for the very steps agent_2 takes next, close to its own: without
    the run's key their tags do not hold, every receiver refuses them, and nothing conflicts."""
    out, rc, text, sent = stray_run
    assert rc == 0, text
    assert sent["plausible"] >= 1000
    sc, ref = reference_5s
    assert _max_diff(collect_trajectories(sc, out), ref) == 0.0
    reports = _reports(out)
    assert all(r["conflicting_samples"] == 0 for r in reports.values()), reports
    # (the stranger's keep-last writer overwrites what a busy reader has not taken yet: not every
    # one it sent arrives)
    assert sum(r["unauthenticated"] for r in reports.values()) > 100


@pytest.mark.system
def test_switching_every_period_runs_and_equals_the_reference(tmp_path):
    for period in (0.001, 0.0015):
        path = tmp_path / f"fast{period}.yaml"
        # Not the paper's experiment: it claims nothing (a 0.6 s run cannot meet claim 1's 2 %).
        data = dict(PAPER, name="fast", switching={"period_s": period, "order": [1, 2, 3], "start_s": 0.0},
                    outages=[{"graph": "estimate", "start_s": 0.2, "end_s": 0.3}], expect_claims=[])
        path.write_text(yaml.safe_dump(data))
        sc = load_scenario(path).with_duration(0.6)
        out = tmp_path / f"run{period}"
        res = el("run", path, "--duration", 0.6, "--out", out, "--stall-timeout", 20, timeout=120)
        assert res.returncode == 0, res.stdout + res.stderr
        assert _max_diff(collect_trajectories(sc, out), run_reference(sc)) == 0.0


# -- the watchdog, the launcher's own faults, a full disk --

@pytest.mark.system
def test_stall_watchdog_fires_at_its_timeout(tmp_path):
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 20, "--out", out, "--stall-timeout", 4,
                   "--no-record")
    victim = None
    try:
        wait_for_simulated_time(out, 0.05)
        victim = node_pid(out, "agent_3")
        os.kill(victim, signal.SIGSTOP)
        t0 = time.monotonic()
        text, _ = run.communicate(timeout=60)
        waited = time.monotonic() - t0
    finally:
        if victim:
            with contextlib.suppress(ProcessLookupError):
                os.kill(victim, signal.SIGCONT)
        if run.poll() is None:
            run.kill()
    assert run.returncode == 1 and "no progress for 4 s" in text
    assert 4.0 <= waited < 4.0 + 15.0, waited
    assert node_processes(out) == []


@pytest.mark.system
def test_sigint_of_the_launcher_loses_no_message(tmp_path):
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 30, "--out", out)
    wait_for_simulated_time(out, 0.3)
    run.send_signal(signal.SIGINT)
    text, _ = run.communicate(timeout=60)
    assert run.returncode == 130, text
    assert "lost messages" not in text and "every published message is in it" in text
    recorded = json.loads((RunDir(out).report("recorder")).read_text())["recorded"]
    for path in (RunDir(out).reports).glob("*.json"):
        for topic, n in json.loads(path.read_text()).get("published", {}).items():
            if path.stem != "recorder" and n:
                assert recorded.get(topic) == n, (topic, n, recorded.get(topic))


def test_a_second_writer_is_an_error_of_the_run_and_refused_messages_a_note():
    conflicts, refused = stray_traffic({"agent_1": {"conflicting_samples": 2, "dropped": 3, "forged_topologies": 1},
                                        "agent_2": {"conflicting_samples": 0, "dropped": 0}})
    assert conflicts == ["agent_1 received 2 conflicting samples: a second writer published on one of its input "
                         "topics, and the first sample received was used"]
    assert refused == ["agent_1 refused 3 messages, 1 of them topology updates that are not the scenario's"]
    assert stray_traffic({"agent_1": {"dropped": 0}}) == ([], [])


def test_analysis_names_what_the_nodes_published_but_the_bag_lacks(tmp_path):
    """After a SIGKILL of the launcher nobody compared the counts: the analysis does."""
    sc = load_scenario(SCENARIOS / "paper.yaml").with_duration(0.2)
    write_reference_bag(sc, run_reference(sc), RunDir(tmp_path).bag)
    (RunDir(tmp_path).reports).mkdir()
    (RunDir(tmp_path).report("leader")).write_text(json.dumps({"published": {"/el/leader/state": 250}}))
    (RunDir(tmp_path).report("agent_1")).write_text(json.dumps({"published": {"/el/agent_1/state": 201}}))
    counts = {"/el/leader/state": 201, "/el/agent_1/state": 201}
    assert published_not_recorded(tmp_path, counts) == [
        "/el/leader/state: the nodes published 250 messages, the bag holds 201"]


@pytest.fixture
def small_disk(tmp_path):
    """A 64 MiB tmpfs of this test's own (root only), unmounted afterwards."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(mnt)], capture_output=True,
                         text=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {res.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


@pytest.mark.system
@pytest.mark.slow
def test_full_disk_is_one_clear_line_and_recover_refuses_then_retries(small_disk):
    out = small_disk / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 30, "--out", out)
    wait_for_simulated_time(out, 1.0)
    filler = small_disk / "filler"
    with open(filler, "wb") as fh:
        try:
            while True:
                fh.write(b"\0" * (1 << 20))
                fh.flush()
        except OSError:
            pass
    text, _ = run.communicate(timeout=120)
    assert run.returncode == 1
    lines = [ln for ln in text.splitlines() if ln.startswith("error:")]
    # Whichever node met the full disk first says so, naming the disk; the bag keeps what it wrote.
    assert lines and f"the disk of {out}" in lines[0] and " is full" in lines[0], text
    assert "Traceback" not in text
    assert node_processes(out) == []
    res = el("recover", out)
    assert res.returncode == 2 and "make room and run it again" in res.stderr, res.stderr
    assert not (out / "bag_recovered").exists() and not (out / "bag_recovered.partial").exists()
    filler.unlink()
    res = el("recover", out)
    assert res.returncode == 0, res.stderr
    n = int(res.stdout.split()[1])
    assert n > 1000 and (out / "bag_recovered" / "metadata.yaml").exists()


# -- realtime that cannot hold its rate; sockets of a single-host run --

@pytest.mark.system
def test_realtime_run_that_cannot_hold_1_khz_says_so(tmp_path):
    out = tmp_path / "run"
    res = el("run", SCENARIOS / "paper.yaml", "--mode", "realtime", "--duration", 2, "--out", out, "--no-record",
             timeout=120)
    assert RunDir(out).metrics.exists(), res.stdout + res.stderr
    doc = json.loads(RunDir(out).metrics.read_text())
    rates = {k: v["realtime"]["achieved_rate_hz"] for k, v in doc["realtime"].items()}
    lagging = [k for k, v in doc["realtime"].items()
               if v["realtime"]["achieved_rate_hz"] < 950 or v["realtime"]["late_steps_fraction"] > 0.05]
    assert doc["realtime_rate_held"] == (not lagging), rates
    for name in lagging:
        assert f"warning: the run did not hold its realtime rate: {name}: " in res.stderr, res.stderr
        assert any(p.startswith(f"{name}: ") and "Hz asked" in p for p in doc["realtime_rate_problems"])


@pytest.mark.system
def test_every_socket_of_a_single_host_run_is_bound_to_loopback(tmp_path):
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 30, "--out", out)
    try:
        wait_for_simulated_time(out, 0.2)
        pids = RunDir(out).read_run_info()["pids"]
        bindings = {name: udp_bindings(pid) for name, pid in pids.items()}
    finally:
        run.send_signal(signal.SIGINT)
        run.communicate(timeout=60)
    assert len(bindings) == 8
    every = [b for bs in bindings.values() for b in bs]
    assert every, bindings
    # Unicast sockets on 127.0.0.1; the discovery multicast group is joined on loopback only.
    assert all(b.startswith("127.0.0.1:") or b.startswith("239.255.0.1:") for b in every), bindings
    assert any(b.startswith("127.0.0.1:") for b in every)


@pytest.mark.system
def test_sigkill_of_the_launcher_leaves_a_complete_bag_that_analyze_checks(tmp_path):
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 30, "--out", out)
    wait_for_simulated_time(out, 0.3)
    launcher = next(int(ln.split()[0]) for ln in subprocess.run(
        ["pgrep", "-a", "-f", f"el_bringup.cli run .* --out {out}"], capture_output=True, text=True).stdout.splitlines())
    os.kill(launcher, signal.SIGKILL)
    run.communicate(timeout=30)
    deadline = time.monotonic() + 30
    while node_processes(out) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert node_processes(out) == []
    assert (RunDir(out).bag / "metadata.yaml").exists()
    res = el("analyze", out)
    assert res.returncode == 0, res.stderr
    doc = json.loads((out / "report" / "metrics.json").read_text())
    # The run was cut, so samples after the kill are missing; nothing published was lost.
    assert not [p for p in doc["problems"] if "the nodes published" in p], doc["problems"]
