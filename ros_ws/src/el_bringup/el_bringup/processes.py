"""Node processes: a private ROS domain, the environment each node gets, start, watch, stop.

Knows nothing of scenarios: :mod:`el_bringup.launcher` decides what runs, this module runs it.
"""
from __future__ import annotations

import ctypes
import fcntl
import os
import random
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Iterable, Optional, Sequence

import yaml

from el_bringup.nodes import NodeSpec

DOMAIN_LOCK_DIR = Path("/tmp/el-ros-domains")
MAX_DOMAIN_ID = 101
# Domain 0 is every ROS 2 install's default: a run never picks it by itself.
SAFE_DOMAINS = range(1, MAX_DOMAIN_ID + 1)
PR_SET_PDEATHSIG = 1


class LaunchError(RuntimeError):
    """The run could not be started or a node failed."""


class DomainLease:
    """Holds an exclusive lock on a ROS_DOMAIN_ID for this process's lifetime, so concurrent runs
    and tests never share a domain. ``domain_id=None`` picks a free one at random."""

    def __init__(self, domain_id: Optional[int] = None) -> None:
        if domain_id is not None and not 0 <= domain_id <= MAX_DOMAIN_ID:
            raise LaunchError(f"ROS_DOMAIN_ID must be in 0..{MAX_DOMAIN_ID}, got {domain_id}")
        DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
        candidates = [domain_id] if domain_id is not None else random.sample(list(SAFE_DOMAINS), len(SAFE_DOMAINS))
        for d in candidates:
            fh = open(DOMAIN_LOCK_DIR / f"{d}.lock", "w")
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                fh.close()
                continue
            self.domain_id, self._fh = d, fh
            return
        raise LaunchError(f"no free ROS_DOMAIN_ID among {candidates[:5]}... (locks in {DOMAIN_LOCK_DIR})")

    def release(self) -> None:
        if self._fh:
            self._fh.close()
            self._fh = None


def ros_env(domain_id: int, fastdds_profile: Path) -> dict:
    """The environment of every node: its domain and its Fast DDS profile.

    The profile decides what the nodes reach (config/fastdds.xml: loopback and shared memory
    only; fastdds_network.xml: every interface). The discovery range stays at its default,
    SUBNET: LOCALHOST would make the rmw open sockets on every interface again (measured). A
    user's own FASTRTPS_DEFAULT_PROFILES_FILE wins.
    """
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(fastdds_profile))
    env["PYTHONUNBUFFERED"] = "1"
    return env


FASTDDS_NS = "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"


def profile_without_shared_memory(profile: Path, dest: Path) -> Path:
    """``profile`` with its shared-memory transports taken out of every participant, written
    to ``dest``; ``profile`` itself when it has none.

    For a node started again after it died: Fast DDS gives the new process the shared-memory
    port of the dead one, clears it as a zombie, and the nodes that had it open go on writing into
    the cleared segment, so the new node never hears them (eProsima/Fast-DDS#5053, #4728; seen
    here as a restarted leader that waited for ever for the agents' samples). Over UDP loopback
    the new node announces no shared-memory locator and every peer reaches it by UDP.
    """
    ET.register_namespace("", FASTDDS_NS)
    tree = ET.parse(profile)
    q = lambda tag: f"{{{FASTDDS_NS}}}{tag}"  # noqa: E731
    shm = {d.findtext(q("transport_id")) for d in tree.iter(q("transport_descriptor"))
           if (d.findtext(q("type")) or "").strip() == "SHM"}
    changed = False
    for transports in tree.iter(q("userTransports")):
        for tid in list(transports):
            if tid.text in shm:
                transports.remove(tid)
                changed = True
    if not changed:
        return profile
    tree.write(dest, encoding="UTF-8", xml_declaration=True)
    return dest


def write_params(spec: NodeSpec, out: Path) -> Path:
    """DIR/params/<node>.yaml in the ROS 2 params-file format (re-runnable by hand)."""
    path = out / "params" / f"{spec.name}.yaml"
    path.write_text(yaml.safe_dump({spec.name: {"ros__parameters": spec.params}}, sort_keys=True))
    return path


def die_with_parent() -> None:
    """In the child: get SIGTERM if the launcher dies, even by SIGKILL, so no node is left behind."""
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


class NodeProcesses:
    """Starts the node processes of one run, watches them, and stops every one of them."""

    def __init__(self, out: Path, env: dict) -> None:
        self.out, self.env = out, env
        self.children: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}

    def start(self, spec: NodeSpec, prefix: Sequence[str] = (), env: Optional[dict] = None,
              append_log: bool = False) -> None:
        """Start the node; ``prefix`` runs it elsewhere (``ip netns exec HOST``), ``env``
        replaces the run's environment for this node; ``append_log``: a restart, whose log
        goes on after the earlier process's."""
        params = write_params(spec, self.out)
        log = self.out / "logs" / f"{spec.name}.log"
        self.logs[spec.name] = log
        with open(log, "a" if append_log else "w") as fh:
            if append_log:
                fh.write(f"--- started again by the launcher at {time.strftime('%H:%M:%S')} ---\n")
                fh.flush()
            cmd = [*prefix, sys.executable, "-m", spec.module, "--ros-args", "-r", f"__node:={spec.name}",
                   "--params-file", str(params)]
            # Own session: a terminal's Ctrl-C reaches the launcher only, which then stops the children in order.
            self.children[spec.name] = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env or self.env,
                                                        start_new_session=True, preexec_fn=die_with_parent)

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            return "\n".join(self.logs[name].read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return "(no log)"

    def error_line(self, name: str) -> Optional[str]:
        """The first line of the node's log that states an error ("error: ..."), if any."""
        try:
            text = self.logs[name].read_text(errors="replace")
        except OSError:
            return None
        return next((ln for ln in text.splitlines() if ln.startswith("error: ")), None)

    def failed(self, but: Iterable[str] = ()) -> Optional[str]:
        """The first node that exited with a non-zero code, if any (not counting ``but``)."""
        but = set(but)
        for name, p in self.children.items():
            if name in but:
                continue
            rc = p.poll()
            if rc is not None and rc != 0:
                return name
        return None

    def all_done(self, but: Iterable[str] = ()) -> bool:
        but = set(but)
        return all(p.poll() is not None for n, p in self.children.items() if n not in but)

    def running(self, but: Iterable[str] = ()) -> list[str]:
        but = set(but)
        return [n for n, p in self.children.items() if p.poll() is None and n not in but]

    def kill(self, name: str) -> None:
        """SIGKILL one node (a fault injected on purpose)."""
        p = self.children[name]
        if p.poll() is None:
            p.kill()
            p.wait()

    def stop(self, names: Optional[Iterable[str]] = None, timeouts: tuple[float, float] = (5.0, 3.0)) -> None:
        """SIGINT, then SIGTERM, then SIGKILL, each after its timeout; waits for every child."""
        targets = [self.children[n] for n in (names or self.children)]
        for sig, timeout in ((signal.SIGINT, timeouts[0]), (signal.SIGTERM, timeouts[1]), (signal.SIGKILL, 5.0)):
            alive = [p for p in targets if p.poll() is None]
            if not alive:
                return
            for p in alive:
                try:
                    p.send_signal(sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)
