"""One command for several real machines: `scripts/el run SCENARIO --deploy FILE` whose hosts name
`ssh: USER@ADDRESS`, tested against Debian's openssh-server. Every machine is emulated (a network
namespace with a private mount namespace, tests/sshd.py); the console that types the command is
a fourth one. The keys are the test's own, made for this test; every server listens only inside
its namespace, and every namespace goes at the end."""
import getpass
import json
import shutil
import stat
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from sshd import fetch_sshd, make_keys, ssh_config, start_sshd

from conftest import SCENARIOS
from el_analysis.recording import read_recording
from el_bringup.deployment.hosts import HostNetwork, unavailable_reason
from el_bringup.deployment.machines import private_mounts
from el_bringup.supervision.processes import DomainLease
from el_experiment.deployment import Deployment, Host
from el_experiment.reference import run_reference
from el_experiment.scenario import load_scenario
from sysutil import ROOT, namespaces_left, own_links, project_namespaces

WHY_NOT = unavailable_reason(impaired=False)
pytestmark = [pytest.mark.system, pytest.mark.slow,
              pytest.mark.skipif(WHY_NOT is not None, reason=f"no network namespaces here: {WHY_NOT}")]
PAPER = load_scenario(SCENARIOS / "paper.yaml")
NODES = {"m1": ["leader", "topology_manager", "recorder"], "m2": ["agent_1", "agent_2"],
         "m3": ["agent_3", "agent_4", "agent_5"]}


@pytest.fixture
def base():
    before, namespaces_before = set(own_links()), set(project_namespaces())
    path = Path(tempfile.mkdtemp(prefix="el-ssh-", dir="/var/tmp"))
    yield path
    shutil.rmtree(path, ignore_errors=True)
    assert namespaces_left(namespaces_before) == set()
    assert set(own_links()) - before == set()


def _listening(ns: str, address: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ss = subprocess.run(["ip", "netns", "exec", ns, "ss", "-ltnH"], capture_output=True, text=True).stdout
        if f"{address}:22 " in ss:
            return
        time.sleep(0.1)
    raise AssertionError(f"no sshd listening on {address}:22 in {ns}")


def _deployment(path: Path, base: Path, addresses: dict[str, str]) -> Path:
    user = getpass.getuser()
    hosts = {m: {"ssh": f"{user}@{addresses[m]}", "nodes": nodes, "path": str(ROOT), "out": str(base / m / "run"),
                 "interface": "eth0"} for m, nodes in NODES.items()}
    path.write_text(yaml.safe_dump({"name": "ssh_lab", "hosts": hosts}, sort_keys=False))
    return path


def test_one_command_starts_every_machine_over_ssh_and_the_recorders_bag_is_the_reference(base):
    sshd = fetch_sshd()
    if isinstance(sshd, str):
        pytest.skip(sshd)
    lease = DomainLease()
    machines = Deployment("ssh_lab", "<test>", tuple(Host(m, ("-",)) for m in ("console", *NODES)))
    try:
        with HostNetwork(machines, lease.domain_id, base / "net") as net:
            addresses = {m: net.hosts[m].address for m in NODES}
            user_key, host_key = make_keys(base / "keys")
            servers = [start_sshd(sshd, net.hosts[m].ns, addresses[m], base / "sshd" / m, base / "keys")
                       for m in NODES]
            try:
                for m in NODES:
                    _listening(net.hosts[m].ns, addresses[m])
                config = ssh_config(base / "ssh_config", user_key, base / "known_hosts", host_key,
                                    list(addresses.values()))
                dep = _deployment(base / "ssh_lab.yaml", base, addresses)
                command = (f"{private_mounts(base / 'console')}exec {ROOT / 'scripts' / 'el'} run paper --duration 2 "
                           f"--deploy {dep} --ssh-config {config} --out {base / 'console' / 'run'} "
                           f"--domain-id {lease.domain_id}")
                res = subprocess.run(["ip", "netns", "exec", net.hosts["console"].ns, "unshare", "-m", "sh", "-c",
                                      command], capture_output=True, text=True, timeout=400)
            finally:
                for s in servers:
                    s.terminate()
                    s.wait(timeout=30)
    finally:
        lease.release()
    text = res.stdout + res.stderr
    assert res.returncode == 0, text
    user = getpass.getuser()
    for m in NODES:
        assert f"host {m} ({user}@{addresses[m]}): exit code 0; its run directory there: {base / m / 'run'}" \
            in text, text
        assert f"[{m}] " in text, text   # each host's own output, named
    assert f"the bag: {user}@{addresses['m1']}:{base / 'm1' / 'run'}/bag" in text, text

    # The recorder's machine holds the bag, equal to the reference bit for bit.
    ref, bag = run_reference(PAPER.with_duration(2.0)), read_recording(base / "m1" / "run")
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert np.array_equal(getattr(bag.traj, name), getattr(ref, name)), name
    # Every machine got the run file (its owner's only) and ran its own nodes of that run.
    run_id = json.loads((base / "console" / "run" / "run-file.json").read_text())["run_id"]
    for m, nodes in NODES.items():
        run_file = base / m / "run" / "run-file.json"
        assert stat.S_IMODE(run_file.stat().st_mode) == 0o600
        assert json.loads((base / m / "run" / "run.json").read_text())["run_id"] == run_id
        assert {p.stem for p in (base / m / "run" / "reports").glob("*.json")} == set(nodes), m
        assert (base / "console" / "run" / "hosts" / f"{m}.log").read_text().strip(), m
