"""The Debian packages some commands need: asked for only once the command line is good, named in
one line with the reason, and refused whole with EL_NO_SYSTEM_PACKAGES=1. The machine seen here
has none of them: its PATH holds only what scripts/el itself runs."""
import os
import shutil
import subprocess

import pytest

from conftest import ROOT

pytestmark = pytest.mark.cli


@pytest.fixture
def bare_path(tmp_path):
    """A PATH with the four tools scripts/el needs before Python, and no chromium, nft or iptables."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("cat", "cksum", "cut", "dirname"):
        (bin_dir / tool).symlink_to(shutil.which(tool))
    return str(bin_dir)


def _el(path: str, *args: str, **env: str) -> subprocess.CompletedProcess:
    full = {k: v for k, v in os.environ.items() if k != "EL_NO_SYSTEM_PACKAGES"} | {"PATH": path} | env
    return subprocess.run(["/bin/bash", str(ROOT / "scripts" / "el"), *args], capture_output=True, text=True,
                          env=full, timeout=120, cwd=ROOT)


@pytest.mark.parametrize("args", [("test", "--help"), ("netsweep", "--help"), ("run", "paper", "--deploy"),
                                  ("bench", "deploy", "--duration", "x")])
def test_help_and_a_bad_command_line_install_nothing(bare_path, args):
    res = _el(bare_path, *args)
    assert "scripts/el:" not in res.stderr, res.stderr
    assert res.returncode == (0 if "--help" in args else 2), res.stderr


def test_no_system_packages_refuses_in_one_line_and_the_command_goes_on(bare_path):
    res = _el(bare_path, "test", "--collect-only", "-q", "tests/test_scenario.py", EL_NO_SYSTEM_PACKAGES="1")
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("scripts/el:")]
    assert len(lines) == 1, res.stderr
    assert "chromium nftables iptables missing, not installed (EL_NO_SYSTEM_PACKAGES=1)" in lines[0]
    assert "renders report.html" in lines[0] and "deployed runs" in lines[0]
    assert res.returncode == 0 and "tests collected" in res.stdout, res.stdout + res.stderr
