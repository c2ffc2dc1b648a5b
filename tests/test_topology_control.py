"""Live topology control: an operator starts and ends a G_B outage through the
topology manager's services while a lockstep run goes; the change is announced, recorded and
shaded like a scheduled one, and the same requests give the same run again."""
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from conftest import SCENARIOS
from el_analysis.recording import outage_spans, read_recording
from el_bringup.ctl import ctl_command
from el_bringup.launcher import collect_trajectories
from el_core.announcer import Announcer, RequestRefused, parse_request
from el_experiment.reference import run_reference
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario
from sysutil import ROOT, el, el_popen, python, wait_for_simulated_time

PAPER = load_scenario(SCENARIOS / "paper.yaml")
DURATION = 4.0


def test_a_request_takes_effect_at_the_first_step_not_announced_and_bad_ones_are_refused():
    a = Announcer(PAPER.topology, 3_000_000_000, 1_000_000, 80_000_000)
    assert [(s.from_ns, s.until_ns) for s in a.announce(0)] == [(0, 80_000_000)]
    assert a.announce(30_000_000) == []                        # half the horizon left: nothing yet
    assert [(s.from_ns, s.until_ns) for s in a.announce(40_000_000)] == [(0, 120_000_000)]
    r = a.request("outage", 41_000_000, family="estimate", on=True)
    assert r.at_ns == 120_000_000 and parse_request(r.text()) == r
    seg = a.announce(80_000_000)
    assert [(s.from_ns, s.until_ns, s.estimate_outage, s.estimate) for s in seg] == [(120_000_000, 160_000_000, True, ())]
    for kind, kw, why in (("outage", dict(family="estimate", on=True), "in an outage already"),
                          ("outage", dict(family="sensing", on=False), "no outage of G_A"),
                          ("switch", dict(graph=7), "graph 7 does not exist"),
                          ("hold", dict(on=False), "no graph is held")):
        with pytest.raises(RequestRefused, match=why):
            a.request(kind, 80_000_000, **kw)
    # The replayed schedule is the one announced: the reference run uses the same edges.
    assert a.plan.estimate_edges(130_000_000) == () and a.plan.estimate_edges(110_000_000)


def _ctl(out, *words):
    return el("ctl", out, "topology", *words, timeout=60)


@pytest.mark.system
def test_an_outage_started_and_ended_by_service_is_announced_recorded_shaded_and_repeatable(tmp_path):
    out = tmp_path / "run"
    # --open-control: sealed requests and a stranger's anonymous service calls are both taken.
    # The probe pauses the leader while it asks; the stall watchdog is not what is tested here.
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", DURATION, "--out", out, "--open-control",
                   "--stall-timeout", 600)
    leader = probe = None
    try:
        # From one process (tests/topology_probe.py), each request at its simulated time. A new
        # DDS participant takes seconds to find the manager on a busy machine: the leader is
        # paused (the lockstep run waits) until the probe has found it, and while it asks.
        wait_for_simulated_time(out, 0.3, timeout=120)
        info = RunDir(out).read_run_info()
        _, env = ctl_command(info)
        env["PYTHONPATH"] = os.pathsep.join(sys.path)
        leader = info["pids"]["leader"]
        os.kill(leader, signal.SIGSTOP)
        probe = subprocess.Popen([python(), str(ROOT / "tests" / "topology_probe.py"), str(out), "--paused", str(leader),
                                  "0.5:outage,estimate,on", "+0.6:anonymous/outage,estimate,off",
                                  "+0.1:outage,sensing,off", "+0.1:anonymous/switch,9", "+0.1:switch,7"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        probe_out, _probe_err = probe.communicate(timeout=200)
    finally:
        if probe is not None and probe.poll() is None:   # it timed out: it must not outlive its test
            probe.kill()
            probe.wait(timeout=30)
        if leader is not None:
            os.kill(leader, signal.SIGCONT)
        text, _ = run.communicate(timeout=300)
    assert run.returncode == 0, text
    start, end, no_outage, refused, sealed_refused = json.loads(probe_out.strip().splitlines()[-1])
    assert not refused["ok"] and "graph 9 does not exist (it offers switch_to_1, switch_to_2, switch_to_3)" \
        in refused["error"], refused
    assert not sealed_refused["ok"] and "graph 7 does not exist: the scenario has graphs 1..3" \
        in sealed_refused["error"], sealed_refused
    usage = _ctl(out, "switch", "two")   # refused before any DDS participant is made
    assert usage.returncode == 2 and "expected topology outage sensing|estimate on|off" in usage.stderr, usage.stderr
    assert start["ok"] and "G_B outage starts at t = " in start["answer"], start
    assert end["ok"] and "G_B outage ends at t = " in end["answer"], end
    assert not no_outage["ok"] and "no outage of G_A is in force" in no_outage["error"], no_outage
    requests = json.loads((RunDir(out).report("topology_manager")).read_text())["requests"]
    assert [r["what"] for r in requests] == ["G_B outage starts", "G_B outage ends"]
    t_on, t_off = requests[0]["t_s"], requests[1]["t_s"]
    assert t_on > 0.5 and t_on + 0.6 < t_off < DURATION

    # The run is the reference run with the same requests at the same steps, bit for bit, and
    # not the plain one.
    sc = PAPER.with_duration(DURATION)
    got = collect_trajectories(sc, out)
    replay = run_reference(sc, topology_requests=[parse_request(r["request"]) for r in requests])
    assert np.array_equal(got.q, replay.q) and np.array_equal(got.v_hat, replay.v_hat)
    assert not np.array_equal(got.v_hat, run_reference(sc).v_hat)

    # Announced and recorded: the bag's topology has the operator's outage, the figures shade it.
    rec = read_recording(out)
    assert outage_spans(rec) == [(pytest.approx(t_on), pytest.approx(t_off), "operator")]
    res = el("analyze", out, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    report = (out / "report" / "report.md").read_text()
    section = report.split("## Operator's topology changes")[1].split("\n## ")[0]
    rows = [r.split(" | ") for r in section.splitlines() if r.startswith("| ") and r[2].isdigit()]
    assert rows[0][0] == f"| {t_on:.4g}" and rows[-1][1] == f"{t_off:.4g}", section
    assert all(r[4] == "outage |" for r in rows), section
    doc = json.loads((out / "report" / "metrics.json").read_text())
    assert next((u["from_s"], u["estimate_outage"]) for u in doc["operator_topology"]) == (pytest.approx(t_on), True)

    # The same requests at the same times: the same run again.
    again = el("run", SCENARIOS / "paper.yaml", "--duration", DURATION, "--out", tmp_path / "again",
               "--replay-requests", out, "--no-record", timeout=300)
    assert again.returncode == 0, again.stdout + again.stderr
    second = collect_trajectories(sc, tmp_path / "again")
    assert np.array_equal(second.q, got.q) and np.array_equal(second.v_hat, got.v_hat)
