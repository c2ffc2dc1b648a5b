"""Several hosts on one machine. Nodes in network namespaces talk UDP over veth links
to a bridge; links are delayed, lossy or cut; lockstep stays exact, realtime degrades and says
so; every namespace goes at the end and the machine's own interfaces carry none of it."""
import json
import os
import shutil
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import ROOT, SCENARIOS
from el_bringup.deployment.hosts import HostNetwork, unavailable_reason
from el_bringup.launcher import collect_trajectories
from el_bringup.nodes import node_names
from el_bringup.supervision.processes import DomainLease
from el_experiment.deployment import DeploymentError, load_deployment, parse_deployment
from el_experiment.reference import run_reference
from el_experiment.run_dir import RunDir
from el_experiment.scenario import load_scenario
from sysutil import (
    RtpsSniffer,
    el,
    el_popen,
    namespaces_left,
    own_links,
    project_namespaces,
    python,
    wait_for_simulated_time,
)

DEPLOYMENTS = ROOT / "deployments"
WHY_NOT = unavailable_reason()
needs_hosts = pytest.mark.skipif(WHY_NOT is not None, reason=f"no network namespaces here: {WHY_NOT}")
PAPER = load_scenario(SCENARIOS / "paper.yaml")
NODES, AGENTS = node_names(PAPER, record=True)
# Realtime on several hosts runs at 200 Hz: the 2 cores do not hold 1 kHz over UDP (docs/benchmarks.md).
RT = load_scenario(SCENARIOS / "paper_200hz.yaml")


def _lease() -> DomainLease:
    return DomainLease()


def _max_diff(a, b) -> float:
    return max(float(np.max(np.abs(getattr(a, n) - getattr(b, n)))) for n in ("q", "dq", "effort", "r_hat", "v_hat"))


def _write(tmp: Path, name: str, data: dict) -> Path:
    p = tmp / f"{name}.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


@pytest.fixture(autouse=True)
def nothing_left_behind():
    """After every test: no namespace of the project, and no link of a run in the machine's own
    namespace (both ends of every veth live in the run's namespaces)."""
    before, namespaces_before = set(own_links()), set(project_namespaces())
    yield
    assert namespaces_left(namespaces_before) == set()
    assert set(own_links()) - before == set()


# -- the deployment file: every kind of bad input has its own message --

BAD = {
    "unknown node": ({"hosts": {"a": {"nodes": [*NODES, "agent_9"]}}}, "hosts.a.nodes[8]: unknown node 'agent_9'"),
    "node on two hosts": ({"hosts": {"a": {"nodes": NODES}, "b": {"nodes": ["agent_1"]}}},
                          "node agent_1 is on two hosts, a and b"),
    "node on no host": ({"hosts": {"a": {"nodes": NODES[:-1]}}}, "hosts: node agent_5 is on no host"),
    "negative delay": ({"hosts": {"a": {"nodes": NODES, "link": {"delay_ms": -1}}}},
                       "hosts.a.link.delay_ms: must be at least 0"),
    "loss above 100": ({"hosts": {"a": {"nodes": NODES, "link": {"loss_percent": 101}}}},
                       "hosts.a.link.loss_percent: must be at most 100"),
    "event past the end": ({"hosts": {"a": {"nodes": NODES}}, "events": [{"at_s": 41, "kill": "agent_1"}]},
                           "events[0].at_s: 41 s is past the run's end (40 s)"),
    "event on unknown host": ({"hosts": {"a": {"nodes": NODES}},
                               "events": [{"at_s": 1, "partition": "b", "for_s": 1}]},
                              "events[0].partition: unknown host 'b'"),
    "event on unknown node": ({"hosts": {"a": {"nodes": NODES}}, "events": [{"at_s": 1, "kill": "agent_7"}]},
                              "events[0].kill: unknown node 'agent_7'"),
    "restart": ({"hosts": {"a": {"nodes": NODES}}, "events": [{"at_s": 1, "restart": "agent_1"}]},
                "events[0].restart: there is no restart event"),
    "unknown key": ({"hosts": {"a": {"nodes": NODES, "link": {"delay": 5}}}}, "hosts.a.link.delay: unknown key"),
    "respawn of an unknown node": ({"hosts": {"a": {"nodes": NODES}}, "respawn": ["agent_8"]},
                                   "respawn: 'agent_8' is not a node of this run"),
    "bad discovery host": ({"hosts": {"a": {"nodes": NODES}}, "discovery": {"server": "z"}},
                           "discovery.server: unknown host 'z'"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_deployment_loader_names_file_field_and_reason(tmp_path, case):
    data, needle = BAD[case]
    path = _write(tmp_path, case.replace(" ", "_"), data)
    with pytest.raises(DeploymentError) as exc:
        load_deployment(path, NODES, AGENTS, PAPER.duration_s)
    assert str(exc.value).startswith(f"{path}: ") and needle in str(exc.value), str(exc.value)
    assert "\n" not in str(exc.value)


def test_shipped_deployments_load_and_spread_the_agents():
    three = load_deployment(DEPLOYMENTS / "three_hosts.yaml", NODES, AGENTS, 40.0)
    assert [h.name for h in three.hosts] == ["control", "arms_a", "arms_b"]
    lossy = load_deployment(DEPLOYMENTS / "lossy.yaml", NODES, AGENTS, 40.0)
    assert [h.nodes for h in lossy.hosts[1:]] == [(a,) for a in AGENTS]
    assert all(h.link.delay_ms == 5 and h.link.jitter_ms == 2 and h.link.loss_percent == 5 for h in lossy.hosts[1:])
    assert not lossy.hosts[0].link.impaired
    for path in sorted(DEPLOYMENTS.glob("*.yaml")):
        load_deployment(path, NODES, AGENTS, 40.0)
    two = parse_deployment({"hosts": {"c": {"nodes": NODES[:3]}}, "agent_hosts": {"count": 2}}, "x", NODES, AGENTS, 1)
    assert [h.nodes for h in two.hosts] == [tuple(NODES[:3]), ("agent_1", "agent_3", "agent_5"),
                                            ("agent_2", "agent_4")]


@pytest.mark.cli
def test_bad_deployment_is_one_line_from_the_command(tmp_path):
    path = _write(tmp_path, "bad", BAD["loss above 100"][0])
    res = el("run", "paper", "--deploy", path, "--out", tmp_path / "never")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "loss_percent: must be at most 100" in res.stderr
    assert not (tmp_path / "never").exists()


# -- the links themselves --

ECHO = "import socket,sys\ns=socket.socket(socket.AF_INET,socket.SOCK_DGRAM);s.bind((sys.argv[1],9999));s.settimeout(20)\n" \
       "print('up',flush=True)\nwhile True:\n d,a=s.recvfrom(64);s.sendto(d,a)\n"
PING = "import socket,sys,time\ns=socket.socket(socket.AF_INET,socket.SOCK_DGRAM);s.settimeout(2);r=[]\n" \
       "for i in range(30):\n t=time.perf_counter();s.sendto(b'x',(sys.argv[1],9999));s.recvfrom(64)\n" \
       " r.append(time.perf_counter()-t);time.sleep(0.01)\nr.sort();print(r[len(r)//2]*1e3)\n"


def _round_trip_ms(net: HostNetwork, a: str, b: str) -> float:
    echo = subprocess.Popen(["ip", "netns", "exec", net.hosts[b].ns, python(), "-c", ECHO, net.address(b)],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert echo.stdout.readline().strip() == "up"
        res = subprocess.run(["ip", "netns", "exec", net.hosts[a].ns, python(), "-c", PING, net.address(b)],
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stderr
        return float(res.stdout)
    finally:
        echo.kill()
        echo.wait()


@needs_hosts
@pytest.mark.system
def test_a_10_ms_link_adds_20_ms_to_the_round_trip_and_a_partition_cuts_it(tmp_path):
    data = {"hosts": {"a": {"nodes": NODES[:3]}, "b": {"nodes": AGENTS[:2]},
                      "c": {"nodes": AGENTS[2:], "link": {"delay_ms": 10}}}}
    dep = parse_deployment(data, "test", NODES, AGENTS, 1.0)
    lease = _lease()
    try:
        with HostNetwork(dep, lease.domain_id, tmp_path) as net:
            plain = _round_trip_ms(net, "a", "b")
            delayed = _round_trip_ms(net, "a", "c")
            assert 17.0 < delayed - plain < 26.0, (plain, delayed)
            net.partition("b", True)
            with pytest.raises(AssertionError):
                _round_trip_ms(net, "a", "b")   # the echo never answers: the host is cut off
            net.partition("b", False)
            assert _round_trip_ms(net, "a", "b") < 5.0
            counters = net.counters()
            assert counters["b"]["dropped"]["cut_in"] > 0
    finally:
        lease.release()


# -- whole runs --

def _reports(out: Path) -> dict:
    return {p.stem: json.loads(p.read_text()) for p in (RunDir(out).reports).glob("agent_*.json")}


@needs_hosts
@pytest.mark.system
@pytest.mark.slow
def test_lockstep_over_lossy_links_and_a_partition_equals_the_reference(tmp_path):
    """deployments/lossy.yaml (5 +- 2 ms, 5 % loss on every agent's link) plus a 1 s partition of
    agent 3's host in the middle and agent 2 killed and started again on its host (respawn): the
    run pauses, resumes, and every sample of every agent equals
    the in-process reference bit for bit; the bag holds every message; the traffic went over the
    links and none of it over the machine's own interfaces."""
    data = yaml.safe_load((DEPLOYMENTS / "lossy.yaml").read_text())
    data["events"] = [{"at_s": 0.6, "partition": "host3", "for_s": 1.0}, {"at_s": 1.1, "kill": "agent_2"}]
    data["respawn"] = ["agent_2"]   # killed by the deployment, started again on its host, resumed
    path = _write(tmp_path, "lossy_partition", data)
    lease = _lease()
    domain = lease.domain_id
    lease.release()
    sniffer = RtpsSniffer(domain)
    out = tmp_path / "run"
    res = el("run", "paper", "--duration", 1.5, "--deploy", path, "--out", out, "--domain-id", domain, timeout=400)
    leaked = sniffer.stop()
    assert res.returncode == 0, res.stdout + res.stderr
    assert "lost messages" not in res.stderr
    sc = PAPER.with_duration(1.5)
    assert _max_diff(collect_trajectories(sc, out), run_reference(sc)) == 0.0
    net = json.loads(RunDir(out).network.read_text())
    assert net["links_carried_rtps"]
    for name, h in net["hosts"].items():
        assert h["rtps"]["sent_packets"] > 1000 and h["rtps"]["received_packets"] > 1000, name
        if name != "control":
            assert h["dropped"]["lost_out"] > 0 and h["dropped"]["lost_in"] > 0, name
            assert 0.02 < h["dropped"]["lost_out"] / h["rtps"]["sent_packets"] < 0.09, (name, h)
    assert net["hosts"]["host3"]["dropped"]["cut_out"] + net["hosts"]["host3"]["dropped"]["cut_in"] > 0
    events = [json.loads(ln) for ln in RunDir(out).events.read_text().splitlines()]
    assert [(e["kind"], e["target"]) for e in events] == [("partition", "host3"), ("reconnect", "host3"),
                                                          ("kill", "agent_2"), ("died", "agent_2"),
                                                          ("restart", "agent_2")]
    assert "restart: agent_2 started again" in res.stdout
    assert events[1]["wall_s"] - events[0]["wall_s"] >= 1.0
    # Simulated time stood still while the partition held: the pause is in the timeline.
    timeline = json.loads(RunDir(out).timeline.read_text())
    paused = [w for t, w in timeline["wall_per_simulated_s"] if abs(t - events[0]["t_s"]) < 0.3]
    assert paused and max(paused) > 1.0 / 0.25 * 0.8, timeline["wall_per_simulated_s"]
    assert "host3" in res.stdout and "lost" in res.stdout
    assert leaked == 0, f"{leaked} RTPS packets of the run's domain on the machine's own interfaces"
    # The analysis reads the events from the bag (/el/events), tables them and the hosts' links,
    # and draws the pace of the run.
    ana = el("analyze", out, timeout=300)
    assert ana.returncode == 0, ana.stderr
    report = (out / "report" / "report.md").read_text()
    assert "## Events" in report and "| partition for 1 s (wall) | host3 |" in report and "| reconnect |" in report
    assert "## Hosts and links" in report and "every host sent and received RTPS on its own link" in report
    assert (out / "report" / "pace.png").stat().st_size > 10_000
    doc = json.loads((out / "report" / "metrics.json").read_text())
    assert [e["kind"] for e in doc["events"]] == ["partition", "reconnect", "kill", "died", "restart"]


@needs_hosts
@pytest.mark.system
def test_realtime_20_percent_loss_on_one_link_is_seen_by_its_out_neighbours(tmp_path):
    data = {"hosts": {"control": {"nodes": NODES[:3]}, "lossy": {"nodes": ["agent_2"], "link": {"loss_percent": 20}}},
            "agent_hosts": {"count": 2}}
    path = _write(tmp_path, "one_lossy", data)
    out = tmp_path / "run"
    res = el("run", "paper_200hz", "--mode", "realtime", "--duration", 3, "--deploy", path, "--out", out,
             timeout=200)
    # What is asserted is the loss and who sees it. Eight nodes on four hosts of a 2-core machine
    # do not always hold 200 Hz (33 Hz seen on a slow day): the run then says so and exits 1,
    # which is right, and its reports still tell who missed agent_2's data.
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    rate_only = res.returncode == 1 and errors and all("did not hold its realtime rate" in ln for ln in errors)
    assert res.returncode == 0 or rate_only, res.stdout + res.stderr
    reports = _reports(out)
    sc = PAPER
    listens_to_2 = {f"agent_{k}" for k in sc.agent_ids if 2 in sc.topology.possible_in_neighbours("sensing", k)
                    or 2 in sc.topology.possible_in_neighbours("estimate", k)}
    assert listens_to_2
    for name in listens_to_2:
        missing = reports[name]["realtime"]["missing_data_by_edge"]
        assert any(k.split()[1].startswith("2->") for k in missing), (name, missing)
    # The launcher reports the figures: each host's packets and what the loss dropped.
    net = json.loads(RunDir(out).network.read_text())
    lost = net["hosts"]["lossy"]["dropped"]
    assert 0.1 < (lost["lost_out"] / net["hosts"]["lossy"]["rtps"]["sent_packets"]) < 0.3
    assert "lossy" in res.stdout and "loss_percent 20" in res.stdout


@needs_hosts
@pytest.mark.system
def test_deployed_realtime_run_goes_on_when_an_agent_is_killed(tmp_path):
    data = {"hosts": {"control": {"nodes": NODES[:3]}}, "agent_hosts": {"count": "each"},
            "events": [{"at_s": 1.0, "kill": "agent_3"}]}
    path = _write(tmp_path, "kill", data)
    out = tmp_path / "run"
    res = el("run", "paper_200hz", "--mode", "realtime", "--duration", 3, "--deploy", path, "--out", out,
             timeout=200)
    assert res.returncode == 3, res.stdout + res.stderr
    assert "agent_3 died: killed by the deployment at t = 1." in res.stderr
    reports = _reports(out)
    assert "agent_3" not in reports
    for name in reports:
        with np.load(RunDir(out).samples / f"{name}.npz") as s:
            assert s["k"][-1] == RT.with_duration(3.0).n_steps, name
    # Its out-neighbours found its edges without data from the kill on.
    listeners = [f"agent_{k}" for k in PAPER.agent_ids if 3 in PAPER.topology.possible_in_neighbours("sensing", k)]
    assert any(any(e.split()[1].startswith("3->") for e in reports[n]["realtime"]["missing_data_by_edge"])
               for n in listeners)
    events = [json.loads(ln) for ln in RunDir(out).events.read_text().splitlines()]
    assert events[0]["kind"] == "kill" and events[0]["target"] == "agent_3"


@needs_hosts
@pytest.mark.system
def test_discovery_server_and_two_deployed_runs_at_once(tmp_path):
    """Two runs at the same time, one finding its nodes through a Fast DDS discovery server: no
    collision, both equal the reference."""
    sc = PAPER.with_duration(0.5)
    runs = [el_popen("run", "paper", "--duration", 0.5, "--deploy", DEPLOYMENTS / "discovery_server.yaml",
                     "--out", tmp_path / "server"),
            el_popen("run", "paper", "--duration", 0.5, "--hosts", 2, "--out", tmp_path / "hosts")]
    ref = run_reference(sc)
    texts = []
    for p, name in zip(runs, ("server", "hosts")):
        text, _ = p.communicate(timeout=200)
        texts.append(text)
        assert p.returncode == 0, text
        assert _max_diff(collect_trajectories(sc, tmp_path / name), ref) == 0.0
    assert "discovery server 10.231." in texts[0] and "multicast discovery" in texts[1]
    net = json.loads((tmp_path / "server" / "network.json").read_text())
    assert net["discovery"] == "server" and net["discovery_server"].endswith(":11811")
    assert net["links_carried_rtps"]


@needs_hosts
@pytest.mark.system
@pytest.mark.alone   # the killed run's namespaces, until the next run removes them, are what other tests check is never left
def test_namespaces_of_a_sigkilled_launcher_are_removed_by_the_next_run(tmp_path):
    out = tmp_path / "killed"
    # Two domains, told apart before either run: the next run must not take the killed run's
    # domain (free again once its launcher is gone), whose namespaces' names it would make anew.
    leases = [_lease(), _lease()]
    domain, next_domain = (lease.domain_id for lease in leases)
    for lease in leases:
        lease.release()
    p = el_popen("run", "paper", "--duration", 5, "--hosts", 2, "--out", out, "--domain-id", domain)
    wait_for_simulated_time(out, 0.05, timeout=60)
    # scripts/el execs the launcher: this pid is the launcher itself.
    p.send_signal(signal.SIGKILL)
    p.wait()
    left = [n for n in project_namespaces() if n.startswith(f"el-d{domain}-")]
    assert len(left) == 4, left      # bridge, control and two agent hosts, until someone cleans up
    # The next deployed run cleans up; a SIGINT of it still removes its own.
    nxt = tmp_path / "next"
    p = el_popen("run", "paper", "--duration", 5, "--hosts", 1, "--out", nxt, "--domain-id", next_domain)
    wait_for_simulated_time(nxt, 0.05, timeout=60)
    assert [n for n in project_namespaces() if n.startswith(f"el-d{domain}-")] == []
    p.send_signal(signal.SIGINT)
    text, _ = p.communicate(timeout=60)
    assert p.returncode == 130, text
    assert "removed 4 network namespaces of runs that are gone" in text


@pytest.mark.cli
@pytest.mark.skipif(shutil.which("setpriv") is None or os.geteuid() != 0, reason="needs root and setpriv to drop it")
def test_without_cap_net_admin_a_deployed_run_says_so_in_one_line(tmp_path):
    drop = ["setpriv", "--bounding-set=-net_admin,-sys_admin", "--inh-caps=-net_admin,-sys_admin"]
    res = subprocess.run([*drop, str(ROOT / "scripts" / "el"), "run", "paper", "--hosts", "2", "--duration", "0.2",
                          "--out", str(tmp_path / "never")], capture_output=True, text=True, timeout=120)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 1 and len(lines) == 1, res.stderr
    assert lines[0].startswith("error: cannot make a network namespace here") and "CAP_NET_ADMIN" in lines[0]
    assert not (tmp_path / "never").exists()


@needs_hosts
@pytest.mark.system
def test_netsweep_writes_its_table_and_figure(tmp_path):
    out = tmp_path / "sweep"
    res = el("netsweep", "paper_200hz", "--delay-ms", "5", "--loss", "20", "--duration", "1.5", "--out", out,
             timeout=400)
    assert res.returncode == 0, res.stdout + res.stderr
    doc = json.loads((out / "netsweep.json").read_text())     # strict JSON: no NaN
    rows = doc["rows"]
    assert [(r["delay_ms"], r["loss_percent"]) for r in rows] == [(None, None), (5.0, 20.0)]
    assert all(r["error"] is None and r["tail_rms_err_q"] is not None for r in rows)
    # Two lossy, delayed links between every pair of agents: more steps without fresh data.
    assert rows[1]["missing_data_steps"] > rows[0]["missing_data_steps"]
    assert len((out / "netsweep.csv").read_text().splitlines()) == 3
    assert (out / "netsweep.png").stat().st_size > 10_000
    baseline, cell = (Path(r["run_dir"]) for r in rows)   # every run's folder kept, named in its row
    assert (cell / "network.json").exists() and (baseline / "metrics.json").exists()
    assert not (baseline / "network.json").exists()       # the single-host run has no links
