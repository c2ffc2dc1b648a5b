"""The repository's own linter and type checker, as configured in ruff.toml and mypy.ini: the
whole tree lints clean, and every package type-checks clean."""
import subprocess
import sys

from conftest import ROOT
from test_architecture import PACKAGES


def test_ruff_finds_nothing():
    res = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "."], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


def test_mypy_finds_nothing_in_any_package():
    args = [a for pkg in PACKAGES for a in ("-p", pkg)]
    res = subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", "/dev/null", *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
