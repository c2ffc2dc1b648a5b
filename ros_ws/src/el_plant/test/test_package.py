"""colcon test: every module of el_plant imports in this workspace, and ruff finds nothing in it."""
from pathlib import Path

import pytest

from el_core.package_checks import import_failures, lint_findings

PACKAGE = "el_plant"


def test_every_module_imports():
    assert import_failures(PACKAGE) == []


def test_ruff_finds_nothing_in_the_package():
    findings = lint_findings(Path(__file__).resolve().parents[1] / PACKAGE)
    if findings is None:
        pytest.skip("ruff is not installed")
    assert findings == []
