"""Machines emulated on this one: what `scripts/el bench machines` and the tests run a split run on.

Each machine is a network namespace on a bridge (el_bringup.deployment.hosts, the project's prefix, a private
subnet, nothing in the machine's own namespace) with a private mount namespace of its own: its own
/tmp and /dev/shm, so the link is all the machines share, as real ones would. Each runs its own
launcher, ``scripts/el run --run-file FILE --nodes NAMES``, from its own copy of the run file, in
its own directory (outside /tmp, which it cannot see from outside).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from el_bringup.deployment.hosts import HostNetwork
from el_bringup.project import locate
from el_experiment.deployment import Deployment, Host


@dataclass
class Machine:
    """One emulated machine: its name, namespace, directory and launcher process."""

    name: str
    namespace: str
    home: Path
    proc: subprocess.Popen | None   # None: a console, with no launcher
    command: str = ""                  # its launcher's shell command, run again by relaunch()
    env: dict[str, str] | None = None

    def launch(self, append: bool = False) -> None:
        """Start its launcher (again, after a reboot: a fresh mount namespace, so a fresh /tmp and
        /dev/shm, the same run file and directory), its output in HOME/launcher.log."""
        with open(self.home / "launcher.log", "a" if append else "w") as log:
            self.proc = subprocess.Popen(["ip", "netns", "exec", self.namespace, "unshare", "-m", "sh", "-c",
                                          self.command], stdout=log, stderr=subprocess.STDOUT, env=self.env)

    def shell(self, command: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
        """``command`` run on this machine (its namespaces, its own /tmp and /dev/shm)."""
        return subprocess.run(["ip", "netns", "exec", self.namespace, "unshare", "-m", "sh", "-c",
                               private_mounts(self.home) + command], capture_output=True, text=True, timeout=timeout)

    @property
    def run(self) -> Path:
        """Its launcher's run directory."""
        return self.home / "run"

    def output(self) -> str:
        """What its launcher printed."""
        return (self.home / "launcher.log").read_text()


def private_mounts(home: Path) -> str:
    """The shell commands that give a machine its own /tmp and /dev/shm (in a mount namespace of
    its own, ``unshare -m``), each followed by ``&&``. A project that lives under /tmp (a CI's
    clean clone) is bound back at its own path inside the new /tmp."""
    root = locate().source_tree
    if root is not None and Path("/tmp") in root.resolve().parents:
        outer = home / ".outer-tmp"
        keep = (f"mkdir -p {outer} && mount --rbind /tmp {outer} && mount -t tmpfs tmpfs /tmp && "
                f"mkdir -p {root.resolve()} && mount --rbind {outer / root.resolve().relative_to('/tmp')} "
                f"{root.resolve()} && ")
    else:
        keep = "mount -t tmpfs tmpfs /tmp && "
    return f"mount --make-rprivate / && {keep}mount -t tmpfs tmpfs /dev/shm && "


def _inner(home: Path, nodes: str, extra: Sequence[str]) -> str:
    """The machine's shell: its own /tmp and /dev/shm, then its launcher."""
    root = locate().source_tree
    script = (root / "scripts" / "el") if root else Path("el")
    return (f"{private_mounts(home)}exec {script} run --run-file {home / 'lab.run'} --nodes {nodes} "
            f"--out {home / 'run'} --interface eth0 " + " ".join(extra))


@contextmanager
def emulated_machines(domain: int, base: Path, nodes: dict[str, str], run_files: dict[str, Path],
                      extra: Sequence[str] = (), env: dict[str, dict[str, str]] | None = None
                      ) -> Iterator[list[Machine]]:
    """Start a launcher on each machine (name -> its comma-separated nodes; none for a machine
    that only has the run file, a console), each with its own copy of its run file in
    ``base/NAME`` and the environment variables ``env[NAME]`` (a test's injected clock offset,
    el_core.clock); yield the machines; at the end interrupt what still runs and remove every
    namespace."""
    dep = Deployment("machines", "<emulated>", tuple(Host(m, tuple(n.split(","))) for m, n in nodes.items()))
    started: list[Machine] = []
    with HostNetwork(dep, domain, base) as net:
        try:
            for name, these in nodes.items():
                home = base / name
                home.mkdir(parents=True, exist_ok=True)
                shutil.copy(run_files[name], home / "lab.run")
                os.chmod(home / "lab.run", 0o600)
                if not these:
                    started.append(Machine(name, net.hosts[name].ns, home, None))
                    continue
                machine = Machine(name, net.hosts[name].ns, home, None, _inner(home, these, extra),
                                  {**os.environ, **(env or {}).get(name, {})})
                machine.launch()
                started.append(machine)
            yield started
        finally:
            launched = [m.proc for m in started if m.proc is not None]   # a relaunched one: its last launcher
            for proc in launched:
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
            for proc in launched:
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
