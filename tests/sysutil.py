"""Helpers for whole-system tests: real processes on a private ROS domain."""
import os
import subprocess
import sys
import time
from pathlib import Path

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
    marker = str(run_dir / "params")
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = next((ln for ln in (proc / "status").read_text().splitlines() if ln.startswith("State:")), "")
        except OSError:
            continue
        # A zombie has exited; it only waits for its parent to reap it.
        if marker in cmdline and "zombie" not in state:
            found.append(f"{proc.name} {cmdline}")
    return found


def wait_for_simulated_time(run_dir: Path, t: float, timeout: float = 60.0) -> None:
    """Until the slowest agent's progress file says simulated time passed ``t`` [s]: start-up is
    over and the run is moving."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        times = []
        for p in (run_dir / "samples").glob("agent_*.progress"):
            try:
                times.append(float(p.read_text()))
            except (OSError, ValueError):
                times = []
                break
        if times and min(times) > t:
            return
        time.sleep(0.1)
    raise AssertionError(f"{run_dir}: simulated time did not pass {t} s within {timeout:g} s")


def probe_env(domain_id: int) -> dict:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return env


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
            if v6:
                host = "[" + addr + "]"
            else:
                host = ".".join(str(int(addr[i:i + 2], 16)) for i in (6, 4, 2, 0))
            out.append(f"{host}:{int(port, 16)}")
    return out
