"""What each package's own tests check under ``colcon test`` (its test/ folder): that every
module of the package imports in the workspace it was built into, and that ruff, with the
project's rules, finds nothing in it. The suite's tests are in the clone's tests/ folder."""
from __future__ import annotations

import importlib
import pkgutil
import shutil
import subprocess
import sys
from pathlib import Path


def module_names(package: str) -> list[str]:
    """Every module of ``package``, itself first; ``__main__`` modules (they run when imported)
    left out."""
    root = importlib.import_module(package)
    names = [package]
    for info in pkgutil.walk_packages(root.__path__, f"{package}."):
        if not info.name.endswith(".__main__"):
            names.append(info.name)
    return names


def import_failures(package: str) -> list[str]:
    """``module: error`` for each module of ``package`` that does not import."""
    failures = []
    for name in module_names(package):
        try:
            importlib.import_module(name)
        except Exception as exc:   # every failure is the finding: a missing dependency, a bad import
            failures.append(f"{name}: {type(exc).__name__}: {exc}")
    return failures


def lint_findings(path: Path) -> list[str] | None:
    """ruff's findings in ``path`` (its configuration found from there upwards, as in the clone),
    one line each; None when ruff is not installed."""
    ruff = shutil.which("ruff") or (str(Path(sys.executable).parent / "ruff")
                                    if (Path(sys.executable).parent / "ruff").exists() else None)
    if ruff is None:
        return None
    res = subprocess.run([ruff, "check", "--output-format", "concise", "--quiet", str(path)],
                         capture_output=True, text=True, timeout=120)
    return [line for line in res.stdout.splitlines() if line.strip()]
