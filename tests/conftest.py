import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
for pkg in sorted((ROOT / "ros_ws" / "src").iterdir()):
    if str(pkg) not in sys.path:
        sys.path.insert(0, str(pkg))
SCENARIOS = ROOT / "scenarios"


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def paper_path() -> Path:
    return SCENARIOS / "paper.yaml"
