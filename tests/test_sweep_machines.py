"""A sweep on a Dask cluster spread over emulated machines: a scheduler on one, a `scripts/el
worker` on each of two others, each machine its own network namespace on a bridge, its own mount
namespace (a private /tmp and /dev/shm) and its own host name. The table equals a local sweep's
numbers exactly, and each row names the machine whose worker ran it. Every namespace goes."""
import contextlib
import csv
import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import pytest

from conftest import SCENARIOS
from el_bringup.deployment.hosts import HostNetwork, unavailable_reason
from el_bringup.deployment.machines import private_mounts
from el_bringup.supervision.processes import DomainLease
from el_experiment.deployment import Deployment, Host
from el_experiment.sweep import grid, parse_field, sweep
from sysutil import ROOT, namespaces_left, own_links, project_namespaces, python

WHY_NOT = unavailable_reason(impaired=False)
pytestmark = [pytest.mark.system, pytest.mark.slow,
              pytest.mark.skipif(WHY_NOT is not None, reason=f"no network namespaces here: {WHY_NOT}")]
PAPER = str(SCENARIOS / "paper.yaml")
SETS = ("controller.beta=20,30", "controller.eta=10,16")
PORT = 8786


def _on(net: HostNetwork, host: str, home: Path, command: str, **kw) -> subprocess.Popen:
    """``command`` on machine ``host``: its namespace, its own /tmp, /dev/shm and host name."""
    home.mkdir(parents=True, exist_ok=True)
    return subprocess.Popen(["ip", "netns", "exec", net.hosts[host].ns, "unshare", "-m", "-u", "sh", "-c",
                             f"hostname {host} && {private_mounts(home)}{command}"], start_new_session=True, **kw)


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _numbers(rows):
    return sorted(tuple((k, v) for k, v in r.items() if k not in ("wall_s", "machine")) for r in rows)


def test_a_sweep_over_workers_on_two_machines_equals_the_local_one_and_names_each_machine(tmp_path):
    before, namespaces_before = set(own_links()), set(project_namespaces())
    base = Path(tempfile.mkdtemp(prefix="el-dask-machines-", dir="/var/tmp"))   # outside every machine's /tmp
    lease = DomainLease()
    domain = lease.domain_id
    lease.release()
    procs: list[subprocess.Popen] = []
    dep = Deployment("dask", "<emulated>", (Host("head", ("scheduler",)), Host("w1", ("worker",)),
                                            Host("w2", ("worker",))))
    try:
        with HostNetwork(dep, domain, base) as net:
            address = f"tcp://{net.address('head')}:{PORT}"
            quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
            procs.append(_on(net, "head", base / "head", f"exec {ROOT / 'scripts' / 'el'} scheduler --host "
                             f"{net.address('head')} --port {PORT}", **quiet))
            for host in ("w1", "w2"):
                procs.append(_on(net, host, base / host, f"exec {ROOT / 'scripts' / 'el'} worker {address} "
                                 "--nworkers 1", **quiet))
            waited = _on(net, "head", base / "head", f"exec {python()} -c \"from distributed import Client; "
                         f"Client('{address}', timeout='60s').wait_for_workers(2, timeout=180)\"")
            assert waited.wait(timeout=240) == 0
            sets = " ".join(f"--set {s}" for s in SETS)
            client = _on(net, "head", base / "head", f"exec {ROOT / 'scripts' / 'el'} sweep "
                         f"{SCENARIOS / 'paper.yaml'} {sets} --duration 0.6 --scheduler {address} "
                         f"--out {base / 'remote'}", stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            said, _ = client.communicate(timeout=600)
            assert client.returncode == 0, said
    finally:
        for proc in procs:   # each in a session of its own: a worker's nanny and its process go together
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    try:
        fields = [parse_field(s, PAPER) for s in SETS]
        list(sweep(PAPER, fields, grid(fields, False, PAPER), tmp_path / "local", 0.6, jobs=2))
        table = _rows(base / "remote" / "sweep.csv")
        assert len(table) == 4 and _numbers(table) == _numbers(_rows(tmp_path / "local" / "sweep.csv"))
        assert {r["machine"] for r in table} == {"w1", "w2"}
    finally:
        shutil.rmtree(base, ignore_errors=True)
    assert namespaces_left(namespaces_before) == set()
    assert set(own_links()) - before == set()
