"""Helpers for whole-system tests: real processes on a private ROS domain."""
import os
import subprocess
import sys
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
    """Processes still alive whose command line names this run's params files."""
    out = subprocess.run(["ps", "-eo", "pid=,args="], capture_output=True, text=True).stdout
    return [line for line in out.splitlines() if str(run_dir / "params") in line]


def probe_env(domain_id: int) -> dict:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return env


def python() -> str:
    return sys.executable
