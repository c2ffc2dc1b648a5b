"""The repository's own linter and type checker, as configured in ruff.toml and mypy.ini: the
whole tree lints clean, and the ROS-free packages type-check clean."""
import subprocess
import sys

from conftest import ROOT
from test_architecture import ROS_FREE


def test_ruff_finds_nothing():
    res = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "."], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


def test_mypy_finds_nothing_in_the_ros_free_packages():
    args = [a for pkg in ROS_FREE for a in ("-p", pkg)]
    res = subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", "/dev/null", *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
