"""ros_ws as a colcon workspace: colcon orders the packages by their package.xml, builds them, and
the installed ``el`` works from outside the source tree (scenarios and Fast DDS profile found
through the ament index, not through the clone), and ``colcon test`` runs each package's own tests."""
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from conftest import ROOT

SRC = ROOT / "ros_ws" / "src"
COLCON = Path(sys.executable).parent / "colcon"

# One worker builds the workspace once for every test of the module.
pytestmark = [pytest.mark.cli, pytest.mark.slow, pytest.mark.xdist_group("colcon_workspace")]


def _colcon(*args, cwd):
    return subprocess.run([str(COLCON), "--log-base", "log", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp("colcon")
    res = _colcon("build", "--base-paths", str(SRC), "--build-base", "build", "--install-base", "install", cwd=ws)
    assert res.returncode == 0, res.stdout + res.stderr
    return ws


def _installed_env(ws: Path) -> dict:
    """The environment of a shell that sourced install/setup.bash, with no trace of the clone."""
    env = {k: v for k, v in os.environ.items() if k not in ("EL_ROOT", "PYTHONPATH", "AMENT_PREFIX_PATH")}
    out = subprocess.run(["bash", "-c", f". {ws / 'install' / 'setup.bash'} && env -0"], env=env,
                         capture_output=True, timeout=60, check=True).stdout
    return dict(item.split("=", 1) for item in out.decode().split("\0") if "=" in item)


def test_colcon_orders_packages_by_their_declared_dependencies(tmp_path):
    res = _colcon("list", "--base-paths", str(SRC), "--topological-order", "--names-only", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    order = res.stdout.split()
    assert sorted(order) == sorted(p.name for p in SRC.iterdir() if (p / "package.xml").exists())
    for pkg in order:
        root = ET.parse(SRC / pkg / "package.xml").getroot()
        for dep in (e.text for e in root.iter("exec_depend")):
            if dep in order:
                assert order.index(dep) < order.index(pkg), f"{pkg} is built before its dependency {dep}"
    assert order[-1] == "el_bringup" and order.index("el_experiment") < order.index("el_analysis")


def test_colcon_test_runs_each_packages_own_tests(workspace):
    packages = sorted(p.name for p in SRC.iterdir() if (p / "package.xml").exists())
    res = _colcon("test", "--base-paths", str(SRC), "--build-base", "build", "--install-base", "install",
                  cwd=workspace)
    assert res.returncode == 0, res.stdout + res.stderr
    res = _colcon("test-result", "--test-result-base", "build", "--all", cwd=workspace)
    assert res.returncode == 0, res.stdout
    for pkg in packages:
        # Each module imported and ruff's check: neither skipped (ruff is in the environment).
        assert f"build/{pkg}/pytest.xml: 2 tests, 0 errors, 0 failures, 0 skipped" in res.stdout, res.stdout


def test_installed_el_finds_its_scenarios_without_the_clone(workspace, tmp_path):
    env = _installed_env(workspace)
    el = workspace / "install" / "el_bringup" / "lib" / "el_bringup" / "el"
    res = subprocess.run([str(el), "check", "paper"], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    installed = workspace / "install" / "el_bringup" / "share" / "el_bringup" / "scenarios" / "paper.yaml"
    assert res.stdout.startswith(f"{installed}: OK: scenario 'paper', 5 agents")
    assert (installed.parent.parent / "config" / "fastdds.xml").exists()


@pytest.mark.system
def test_installed_el_runs_a_short_lockstep_run(workspace, tmp_path):
    env = _installed_env(workspace)
    el = workspace / "install" / "el_bringup" / "lib" / "el_bringup" / "el"
    res = subprocess.run([str(el), "run", "paper", "--duration", "0.2", "--out", "r"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "claim" in res.stdout and (tmp_path / "r" / "metrics.json").exists()
    # The nodes ran from the installed workspace, not from the clone.
    log = (tmp_path / "r" / "params" / "agent_1.yaml").read_text()
    assert str(ROOT / "scenarios") not in log
