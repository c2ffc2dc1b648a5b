import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
for pkg in sorted((ROOT / "ros_ws" / "src").iterdir()):
    if str(pkg) not in sys.path:
        sys.path.insert(0, str(pkg))
SCENARIOS = ROOT / "scenarios"
# The specification, beside a clone in the developers' workspace only: tests may read it where it
# exists, none may need it.
SHARED = ROOT.parent / "shared"

from sysutil import el  # noqa: E402  (needs the package paths above)


def pytest_collection_modifyitems(config, items):
    # A test on the shared lockstep run starts processes, whatever its module says.
    for item in items:
        if "lockstep_run" in getattr(item, "fixturenames", ()) and item.get_closest_marker("system") is None:
            item.add_marker(pytest.mark.system)


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def paper_path() -> Path:
    return SCENARIOS / "paper.yaml"


@pytest.fixture(scope="session")
def lockstep_run(tmp_path_factory):
    """One recorded 3 s lockstep run of paper.yaml through the launcher, shared by the system tests."""
    out = tmp_path_factory.mktemp("lockstep") / "run"
    res = el("run", SCENARIOS / "paper.yaml", "--duration", 3.0, "--out", out)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "lost messages" not in res.stderr, res.stderr
    return out
