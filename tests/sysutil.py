"""Helpers for whole-system tests: real processes on a private ROS domain."""
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager, suppress
from pathlib import Path

from el_bringup.deployment.hosts import NAMESPACE, domain_in_use
from el_experiment.run_dir import RunDir

ROOT = Path(__file__).resolve().parents[1]


def el(*args, timeout=300, **kw) -> subprocess.CompletedProcess:
    """scripts/el in a subprocess (the venv is already there when tests run)."""
    return subprocess.run([str(ROOT / "scripts" / "el"), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, **kw)


def el_popen(*args, **kw) -> subprocess.Popen:
    return subprocess.Popen([str(ROOT / "scripts" / "el"), *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **kw)


def node_processes(run_dir: Path) -> list[str]:
    """Processes still alive whose command line names this run's params files, as "pid cmdline".

    Read from /proc rather than ps, whose output is cut to the terminal width when piped."""
    marker = str(RunDir(run_dir).params)
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = next((ln for ln in (RunDir(proc).status).read_text().splitlines() if ln.startswith("State:")), "")
        except OSError:
            continue
        # A zombie has exited; it only waits for its parent to reap it.
        if marker in cmdline and "zombie" not in state:
            found.append(f"{proc.name} {cmdline}")
    return found


def node_pid(run_dir: Path, name: str):
    """The pid of the run's node ``name`` from DIR/run.json (the launcher writes it once the node
    started), or None. Nodes forked by the fork server share its command line, so /proc cannot
    tell them apart."""
    try:
        return json.loads((Path(run_dir) / "run.json").read_text())["pids"].get(name)
    except (OSError, ValueError, KeyError):
        return None


def pause_leader(run_dir: Path) -> int | None:
    """SIGSTOP the run's leader (in lockstep the whole run then waits); its pid, or None if it is
    gone. Read each time: a leader the launcher started again has a new pid."""
    pid = RunDir(run_dir).read_run_info()["pids"].get("leader")
    try:
        os.kill(pid, signal.SIGSTOP)
    except (ProcessLookupError, TypeError):
        return None
    return pid


def resume(pid: int | None) -> None:
    """SIGCONT a process :func:`pause_leader` stopped, if it is still there."""
    if pid is not None:
        with suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)


def wait_for_simulated_time(run_dir: Path, t: float, timeout: float = 60.0) -> None:
    """Until the slowest agent's progress file says simulated time passed ``t`` [s]: start-up is
    over and the run is moving."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        times = []
        for p in (RunDir(run_dir).samples).glob("agent_*.progress"):
            try:
                times.append(float(p.read_text()))
            except (OSError, ValueError):
                times = []
                break
        if times and min(times) > t:
            return
        time.sleep(0.1)
    # What each node said last: a stall is then diagnosed from the test's output alone.
    tails = "".join(f"\n--- {log.name}:\n" + "\n".join(log.read_text(errors="replace").splitlines()[-4:])
                    for log in sorted((RunDir(run_dir).logs).glob("*.log")))
    raise AssertionError(f"{run_dir}: simulated time did not pass {t} s within {timeout:g} s{tails}")


def probe_env(domain_id: int) -> dict:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return env


def free_port() -> int:
    """A TCP port nothing listens on at the moment, on loopback."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def python() -> str:
    return sys.executable


def udp_bindings(pid: int) -> list[str]:
    """Local "address:port" of every UDP socket the process holds, from /proc/<pid>/fd and
    /proc/net/udp{,6} (IPv4 addresses are little-endian hex there)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table, v6 in (("/proc/net/udp", False), ("/proc/net/udp6", True)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            if cols[9] not in inodes:
                continue
            addr, port = cols[1].split(":")
            host = "[" + addr + "]" if v6 else ".".join(str(int(addr[i:i + 2], 16)) for i in (6, 4, 2, 0))
            out.append(f"{host}:{int(port, 16)}")
    return out


class RtpsSniffer:
    """Counts, on every interface of the namespace the test runs in (the machine's own), the
    UDP packets that carry RTPS on the ports of one ROS domain (7400 + 250 * domain + 0..249).

    An AF_PACKET socket sees every packet in and out of every interface of its namespace, loopback
    included; a thread reads it until :meth:`stop`."""

    def __init__(self, domain_id: int) -> None:
        import socket
        import threading
        self.low = 7400 + 250 * domain_id
        self.count = 0
        self._sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(0x0003))
        self._sock.settimeout(0.2)
        self._stop = False
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        import struct
        while not self._stop:
            try:
                frame = self._sock.recv(65535)
            except TimeoutError:
                continue
            # Ethernet (loopback too) 14 bytes, then IPv4 with protocol 17 (UDP).
            if len(frame) < 42 or frame[12:14] != b"\x08\x00" or frame[23] != 17:
                continue
            ihl = (frame[14] & 0x0F) * 4
            udp = 14 + ihl
            sport, dport = struct.unpack_from("!HH", frame, udp)
            if frame[udp + 8:udp + 12] == b"RTPS" and (self.low <= dport < self.low + 250 or
                                                       self.low <= sport < self.low + 250):
                self.count += 1

    def stop(self) -> int:
        self._stop = True
        self._thread.join()
        self._sock.close()
        return self.count


def project_namespaces() -> list[str]:
    """The project's network namespaces on the machine (ip netns list)."""
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [ln.split()[0] for ln in out.splitlines() if ln.startswith("el-d")]


def namespaces_left(before: set) -> set:
    """The project's namespaces made since ``before`` whose run is over: those of a run still going
    (its domain leased, el_bringup.deployment.hosts.domain_in_use) are another test's, running beside."""
    return {n for n in set(project_namespaces()) - before
            if not domain_in_use(int(NAMESPACE.match(n).group(1)))}


def own_links() -> list[str]:
    """Interfaces of the machine's own namespace."""
    out = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout
    return [ln.split(":")[1].strip().split("@")[0] for ln in out.splitlines()]


def documented_topic_table() -> dict:
    """The topic table of docs/protocol.md: topic (with {i} for <i>) -> type, publisher, rate, qos."""
    rows = {}
    for line in (ROOT / "docs" / "protocol.md").read_text().splitlines():
        m = re.match(r"\|\s*`([^`]+)`\s*\|\s*`([^`]+)`\s*\|([^|]*)\|([^|]*)\|([^|]*)\|", line)
        if m and m.group(1).startswith("/"):
            rows[m.group(1).replace("<i>", "{i}")] = {"type": m.group(2), "publisher": m.group(3).strip(),
                                                       "rate": m.group(4).strip(), "qos": m.group(5).strip()}
    return rows


def lockstep_topics(agents: int = 5) -> dict:
    """The documented topics a single-host lockstep run has (not the realtime-only, not the deployed-only)."""
    expected = {}
    for name, row in documented_topic_table().items():
        if "realtime only" in row["rate"] or "deployed runs" in row["publisher"] or "effort limits" in row["rate"]:
            continue
        for i in (range(1, agents + 1) if "{i}" in name else (None,)):
            expected[name.format(i=i) if i else name] = row
    return expected


@contextmanager
def cpu_hog(count: int = 1):
    """``count`` processes that keep a core busy each, at the test's priority, for the block."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        yield hogs
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def simulated_time(run_dir: Path) -> float | None:
    """The slowest agent's progress [s] from its progress file; None before every agent wrote one."""
    times = []
    for p in (RunDir(run_dir).samples).glob("agent_*.progress"):
        try:
            times.append(float(p.read_text()))
        except (OSError, ValueError):
            return None
    return min(times) if times else None


def kill_node(run_dir: Path, name: str) -> int:
    """SIGKILL the run's node ``name`` (its pid from DIR/run.json, read afresh); its pid."""
    pid = node_pid(run_dir, name)
    assert pid, f"{name} has no pid in {run_dir}/run.json"
    os.kill(pid, signal.SIGKILL)
    return pid


def recorded_span_s(mcap_file: Path, topic: str) -> float:
    """The log-time span [s] of ``topic``'s messages in the chunks an MCAP file being written
    holds so far (read as a stream up to where the writer is; 0 before there are two)."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader
    channels, times = set(), []
    try:
        with open(mcap_file, "rb") as fh:
            for record in StreamReader(fh, skip_magic=False).records:
                if isinstance(record, Channel) and record.topic == topic:
                    channels.add(record.id)
                elif isinstance(record, Message) and record.channel_id in channels:
                    times.append(record.log_time)
    except (OSError, McapError, EOFError, ValueError):
        pass   # the end the writer has not reached yet
    return (max(times) - min(times)) / 1e9 if len(times) > 1 else 0.0


def wait_for_recorded_span(mcap_file: Path, topic: str, seconds: float, timeout: float = 60.0) -> None:
    """Until the MCAP file being recorded holds ``seconds`` [s] of ``topic`` in written chunks."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if recorded_span_s(mcap_file, topic) >= seconds:
            return
        time.sleep(0.1)
    raise AssertionError(f"{mcap_file} held less than {seconds:g} s of {topic} within {timeout:g} s")
