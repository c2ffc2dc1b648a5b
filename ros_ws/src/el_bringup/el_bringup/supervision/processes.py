"""Node processes: a private ROS domain, the environment each node gets, start, watch, stop.

Knows nothing of scenarios: :mod:`el_bringup.launcher` decides what runs, this module runs it.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import random
import re
import select
import signal
import socket
import struct
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import IO

import yaml

from el_bringup.launch_basics import DOMAIN_LOCK_DIR, LaunchError, become_child_subreaper, die_with_parent
from el_bringup.nodes import NodeSpec
from el_experiment.run_dir import RunDir
from el_msgs_shim.conventions import TEARDOWN_SIGNAL
from el_msgs_shim.runtime import TEARDOWN_ALARM_S

ERROR_PREFIX = "error: "  # how every node and command states the error it ends with
MAX_DOMAIN_ID = 101
# Domain 0 is every ROS 2 install's default: a run never picks it by itself.
SAFE_DOMAINS = range(1, MAX_DOMAIN_ID + 1)
# The fork server's imports take about 0.5 s alone; with 50 agents' start-up they share the CPU.
FORKSERVER_REPLY_S = 60.0


class DomainLease:
    """Holds an exclusive lock on a ROS_DOMAIN_ID for this process's lifetime, so concurrent runs
    and tests never share a domain. ``domain_id=None`` picks a free one at random."""

    def __init__(self, domain_id: int | None = None) -> None:
        if domain_id is not None and not 0 <= domain_id <= MAX_DOMAIN_ID:
            raise LaunchError(f"ROS_DOMAIN_ID must be in 0..{MAX_DOMAIN_ID}, got {domain_id}")
        DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
        self._fh: IO[str] | None = None
        candidates = [domain_id] if domain_id is not None else random.sample(list(SAFE_DOMAINS), len(SAFE_DOMAINS))
        for d in candidates:
            fh = open(DOMAIN_LOCK_DIR / f"{d}.lock", "w")  # noqa: SIM115 - the lease is the open, locked file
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


FASTDDS_DEFAULT_LEASE_S = 20.0   # Fast DDS's leaseDuration when a profile sets none


def lease_of(profile: Path) -> float:
    """The participants' discovery lease [s] that ``profile`` sets (its first leaseDuration), or
    Fast DDS's default."""
    q = lambda tag: f"{{{FASTDDS_NS}}}{tag}"  # noqa: E731
    lease = ET.parse(profile).find(f".//{q('leaseDuration')}")
    if lease is None:
        return FASTDDS_DEFAULT_LEASE_S
    return float(lease.findtext(q("sec")) or 0) + float(lease.findtext(q("nanosec")) or 0) * 1e-9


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


def interface_address(name: str) -> str:
    """The IPv4 address of this machine's network interface ``name``; LaunchError naming the
    interfaces there are when it has none."""
    known = [n for _, n in socket.if_nameindex()]
    if name not in known:
        raise LaunchError(f"--interface {name}: no such network interface here (there are: {', '.join(known)})")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            packed = fcntl.ioctl(s.fileno(), 0x8915, struct.pack("256s", name.encode()[:15]))  # SIOCGIFADDR
        except OSError:
            raise LaunchError(f"--interface {name}: the interface has no IPv4 address") from None
    return socket.inet_ntoa(packed[20:24])


def profile_on_interfaces(profile: Path, addresses: Sequence[str], dest: Path) -> Path:
    """``profile`` with its UDPv4 transports allowed only on ``addresses`` (Fast DDS's interface
    allowlist), written to ``dest``: a machine with several networks keeps the run on one."""
    ET.register_namespace("", FASTDDS_NS)
    tree = ET.parse(profile)
    q = lambda tag: f"{{{FASTDDS_NS}}}{tag}"  # noqa: E731
    for d in tree.iter(q("transport_descriptor")):
        if (d.findtext(q("type")) or "").strip() != "UDPv4":
            continue
        for old in d.findall(q("interfaceWhiteList")):
            d.remove(old)
        allow = ET.SubElement(d, q("interfaceWhiteList"))
        for address in addresses:
            ET.SubElement(allow, q("address")).text = address
    tree.write(dest, encoding="UTF-8", xml_declaration=True)
    return dest


SHARED_MEMORY_DIR = Path("/dev/shm")
_SEGMENT = re.compile(r"fastrtps_[0-9a-f]{16}(_el)?")
_PORT = re.compile(r"(?:sem\.)?fastrtps_port(\d+)(?:_el|_mutex)?")
DEAD_SEGMENT_AGE_S = 60.0
# RTPS's port numbers (the shared-memory transport names its ports by them): PB + DG * domain.
PORT_BASE, DOMAIN_GAIN = 7400, 250


def _in_use(shm_dir: Path) -> set[str]:
    """Names of the files in ``shm_dir`` that a live process has mapped or open."""
    prefix = str(shm_dir).rstrip("/") + "/"
    names: set[str] = set()
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for line in (proc / "maps").read_text().splitlines():
                at = line.find(prefix)
                if at >= 0:
                    names.add(line[at + len(prefix):].split(" ")[0])
            for fd in (proc / "fd").iterdir():
                target = os.readlink(fd)
                if target.startswith(prefix):
                    names.add(target[len(prefix):].split(" ")[0])
        except OSError:
            continue   # gone meanwhile, or not ours to read
    return names


def remove_stale_shared_memory(domain_id: int, shm_dir: Path = SHARED_MEMORY_DIR,
                               min_age_s: float = DEAD_SEGMENT_AGE_S) -> tuple[int, int]:
    """Remove what dead Fast DDS processes left in shared memory; returns (files removed,
    bytes freed). For the launcher of a run on ``domain_id``, before its nodes start.

    A process that is SIGKILLed, or leaves without its DDS teardown, leaves its segment
    (``fastrtps_<id>``, ``fastrtps_<id>_el``) and its listening ports (``fastrtps_port<N>``,
    ``sem.fastrtps_port<N>_mutex``, ``fastrtps_port<N>_el``) behind, and nothing removes them
    (``fastdds shm clean`` would; it is not in the wheels). With some hundreds of such ports
    left, 20-agent runs do not start (one agent's readers are never discovered by the others);
    without them they start in 4-9 s (docs/benchmarks.md). Removed: the ports of ``domain_id`` (the caller holds that
    domain's lease, so no run of ours is using them) and segments older than ``min_age_s``
    (a participant being created may not have locked its segment yet), in both cases only if no
    live process has the file mapped or open, and a segment only if its lock is free.
    """
    try:
        entries = list(shm_dir.iterdir())
    except OSError:
        return 0, 0
    used = _in_use(shm_dir)
    lo, hi = PORT_BASE + DOMAIN_GAIN * domain_id, PORT_BASE + DOMAIN_GAIN * (domain_id + 1)
    now = time.time()
    removed = freed = 0
    for path in entries:
        name = path.name
        port = _PORT.fullmatch(name)
        if port:
            stale = lo <= int(port.group(1)) < hi and name not in used
        elif _SEGMENT.fullmatch(name):
            stale = name not in used and _lock_free(path.with_name(name.removesuffix("_el") + "_el"))
            try:
                stale = stale and now - path.stat().st_mtime >= min_age_s
            except OSError:
                stale = False
        else:
            continue
        if not stale:
            continue
        try:
            size = path.stat().st_size
            path.unlink()
        except OSError:
            continue
        removed, freed = removed + 1, freed + size
    return removed, freed


def _lock_free(lock: Path) -> bool:
    """True when no process holds the flock a live participant keeps on its segment's lock file
    (or there is no such file)."""
    try:
        with open(lock, "rb") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
    except FileNotFoundError:
        return True
    except OSError:
        return False


def write_params(spec: NodeSpec, out: Path) -> Path:
    """DIR/params/<node>.yaml in the ROS 2 params-file format (re-runnable by hand)."""
    path = RunDir(out).params_file(spec.name)
    path.write_text(yaml.safe_dump({spec.ros_name or spec.name: {"ros__parameters": spec.params}}, sort_keys=True))
    return path


class ForkedNode:
    """A node forked by the fork server and re-parented to this process: the part of
    :class:`subprocess.Popen` the launcher uses (pid, poll, wait, send_signal, kill, returncode)."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:
                # Not (or no longer) ours to wait for: gone, its code unknown.
                self.returncode = 255
                return self.returncode
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout or 0.0)
            time.sleep(0.01)
        assert self.returncode is not None   # poll() set it
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class ForkServer:
    """The run's :mod:`el_bringup.supervision.forkserver`: started once, forks each node on request."""

    def __init__(self, out: Path, env: dict, modules: Sequence[str]) -> None:
        become_child_subreaper()
        self.log = RunDir(out).log("forkserver")
        env = dict(env, OPENBLAS_NUM_THREADS=env.get("OPENBLAS_NUM_THREADS", "1"))
        with open(self.log, "w") as err:
            argv = [sys.executable, "-m", "el_bringup.supervision.forkserver", str(RunDir(out).params), *modules]
            self.proc = subprocess.Popen(argv,
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err, env=env, text=True,
                                         start_new_session=True, preexec_fn=die_with_parent)
        assert self.proc.stdin is not None and self.proc.stdout is not None   # both are pipes
        self.stdin, self.stdout = self.proc.stdin, self.proc.stdout
        self._ready = False

    def _reply(self) -> dict:
        # One line per request and nothing in between, so the pipe's buffer is empty here.
        ready, _, _ = select.select([self.stdout], [], [], FORKSERVER_REPLY_S)
        if not ready:
            self.proc.kill()
            self.proc.wait()
            raise LaunchError(f"the fork server did not answer within {FORKSERVER_REPLY_S:g} s; {self.log}")
        line = self.stdout.readline()
        if not line:
            self.proc.wait()
            tail = self.log.read_text(errors="replace").strip().splitlines()[-5:]
            raise LaunchError(f"the fork server exited ({self.proc.returncode}) before it started the nodes; "
                              f"{self.log}: " + (" | ".join(tail) or "(empty)"))
        return json.loads(line)

    def spawn(self, spec: NodeSpec, argv: list[str], env: dict, log: Path) -> ForkedNode:
        if not self._ready:
            self._ready = bool(self._reply().get("ready"))
        self.stdin.write(json.dumps({"name": spec.name, "module": spec.module, "argv": argv, "env": env,
                                          "log": str(log), "parent": os.getpid()}) + "\n")
        self.stdin.flush()
        reply = self._reply()
        if "pid" not in reply:
            raise LaunchError(f"the fork server could not start {spec.name}: {reply.get('error')}")
        return ForkedNode(int(reply["pid"]))

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.stdin.close()
                self.proc.wait(timeout=5.0)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()


class NodeProcesses:
    """Starts the node processes of one run, watches them, and stops every one of them.

    With ``forkserver`` (the default for nodes on this host), nodes are forked from a
    :class:`ForkServer` that imported their modules once, instead of each starting Python and
    importing them itself (``bench startup`` measures both)."""

    def __init__(self, out: Path, env: dict, forkserver: bool = False, modules: Sequence[str] = ()) -> None:
        self.out, self.env = out, env
        self.children: dict[str, subprocess.Popen | ForkedNode] = {}
        self.logs: dict[str, Path] = {}
        self.started_at: dict[str, float] = {}   # node -> wall time its process was started [s]
        self.server: ForkServer | None = ForkServer(out, env, modules) if forkserver else None

    def start(self, spec: NodeSpec, prefix: Sequence[str] = (), env: dict | None = None,
              append_log: bool = False) -> None:
        """Start the node; ``prefix`` runs it elsewhere (``ip netns exec HOST``), ``env``
        replaces the run's environment for this node; ``append_log``: a restart, whose log
        goes on after the earlier process's. A node with a prefix, and a restarted one, is
        started with a fresh interpreter, the others by the fork server if there is one."""
        params = write_params(spec, self.out)
        log = RunDir(self.out).log(spec.name)
        self.logs[spec.name] = log
        self.started_at[spec.name] = time.time()
        argv = ["--ros-args", "-r", f"__node:={spec.ros_name or spec.name}", "--params-file", str(params)]
        with open(log, "a" if append_log else "w") as fh:
            if append_log:
                fh.write(f"--- started again by the launcher at {time.strftime('%H:%M:%S')} ---\n")
                fh.flush()
            if self.server is not None and not prefix and not append_log:
                self.children[spec.name] = self.server.spawn(spec, argv, env or self.env, log)
                return
            cmd = [*prefix, sys.executable, "-m", spec.module, *argv]
            # Own session: a terminal's Ctrl-C reaches the launcher only, which then stops the children in order.
            self.children[spec.name] = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env or self.env,
                                                        start_new_session=True, preexec_fn=die_with_parent)

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            return "\n".join(self.logs[name].read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return "(no log)"

    def error_line(self, name: str) -> str | None:
        """What the first line of the node's log that states an error ("error: WHAT") says, if any."""
        try:
            text = self.logs[name].read_text(errors="replace")
        except OSError:
            return None
        return next((ln[len(ERROR_PREFIX):] for ln in text.splitlines() if ln.startswith(ERROR_PREFIX)), None)

    def failed(self, but: Iterable[str] = ()) -> str | None:
        """The first node that exited with a non-zero code, if any (not counting ``but``)."""
        but = set(but)
        for name, p in self.children.items():
            if name in but:
                continue
            rc = p.poll()
            if rc is not None and rc != 0:
                return name
        return None

    def wrote_report(self, name: str) -> bool:
        """Whether the node's process wrote its report (DIR/reports/NAME.json), its last act
        before teardown (an earlier process's report does not count)."""
        try:
            return RunDir(self.out).report(name).stat().st_mtime >= self.started_at.get(name, 0.0) - 1.0
        except OSError:
            return False

    def left_by_teardown_signal(self) -> set[str]:
        """The nodes that wrote their report and then ended by TEARDOWN_SIGNAL: their DDS teardown
        hung (el_msgs_shim.runtime). Their work was done and written: not a failure."""
        return {name for name, p in self.children.items()
                if p.poll() == -TEARDOWN_SIGNAL and self.wrote_report(name)}

    def _let_reported_leave(self, targets: list[str]) -> None:
        """A node that wrote its report is tearing down and leaves by itself within its own
        bound (el_msgs_shim.runtime.TEARDOWN_ALARM_S): no signal is sent to it before then. One
        sent in its teardown lands after Python has given the default action back to SIGINT, and
        ends it by that signal instead of its exit code."""
        reported = [self.children[n] for n in targets if self.children[n].poll() is None and self.wrote_report(n)]
        deadline = time.monotonic() + TEARDOWN_ALARM_S + 1.0
        while reported and time.monotonic() < deadline:
            reported = [p for p in reported if p.poll() is None]
            time.sleep(0.05)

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

    def stop(self, names: Iterable[str] | None = None, timeouts: tuple[float, float] = (5.0, 3.0)) -> None:
        """SIGINT, then SIGTERM, then SIGKILL, each after its timeout; waits for every child."""
        self._let_reported_leave(list(names or self.children))
        targets = [self.children[n] for n in (names or self.children)]
        for sig, timeout in ((signal.SIGINT, timeouts[0]), (signal.SIGTERM, timeouts[1]), (signal.SIGKILL, 5.0)):
            alive = [p for p in targets if p.poll() is None]
            if not alive:
                return
            for p in alive:
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(sig)
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)

    def close(self, timeouts: tuple[float, float] = (5.0, 3.0)) -> None:
        """Stop every node (:meth:`stop`, with ``timeouts``), then the fork server."""
        self.stop(timeouts=timeouts)
        if self.server is not None:
            self.server.close()
