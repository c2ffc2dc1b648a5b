"""The .venv's packages with progress (scripts/el runs this on first use, tqdm alone installed):
first every pinned package is fetched (one step per package of constraints.txt), then its wheels
are installed in batches (one step per megabyte), each phase as a bar on a terminal and a line every few
seconds otherwise, with the elapsed time and an estimate of the rest. A last plain pip install
of requirements.txt under constraints.txt then checks, and completes, what the batches did: the
.venv is exactly what pip alone would have made.

Imports only the standard library, tqdm and :mod:`el_bringup.progress`.
"""
from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from collections import deque
from pathlib import Path

from el_bringup.progress import Progress

BATCH_BYTES = 40 * 2**20


class SetupError(RuntimeError):
    """A pip step failed; the message holds its last lines."""


def _pip(args: list[str], progress: Progress | None = None, counts=("Collecting ", "Processing ")) -> None:
    """``python -m pip ARGS``; each output line starting with one of ``counts`` advances ``progress``."""
    proc = subprocess.Popen([sys.executable, "-m", "pip", *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    assert proc.stdout is not None
    tail: deque[str] = deque(maxlen=15)
    for line in proc.stdout:
        tail.append(line.rstrip())
        if progress is not None and line.startswith(counts) and progress.n < progress.total:
            progress.advance()
    if proc.wait() != 0:
        raise SetupError(f"pip {args[0]} failed (exit {proc.returncode}):\n" + "\n".join(tail))


def _normal(name: str) -> str:
    """A distribution's name as pip compares it (PEP 503)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def _batches(files: list[Path]) -> list[list[Path]]:
    out: list[list[Path]] = [[]]
    size = 0
    for f in sorted(files, key=lambda p: p.name.lower()):
        if size >= BATCH_BYTES:
            out.append([])
            size = 0
        out[-1].append(f)
        size += f.stat().st_size
    return [b for b in out if b]


def setup(root: Path) -> None:
    req, cons = root / "requirements.txt", root / "constraints.txt"
    pinned = [ln for ln in cons.read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    with tempfile.TemporaryDirectory(prefix="el-venv-", dir=Path(sys.prefix)) as tmp:
        fetched = Progress("scripts/el: .venv: fetch", len(pinned), "packages")
        _pip(["download", "--progress-bar", "off", "-d", tmp, "-r", str(req), "-c", str(cons)], fetched)
        fetched.close(complete=True)
        # The pinned wheels only: a source package builds in the last step, where pip reaches its
        # build tools, and an unpinned one (setuptools) is left to it, as plain pip would.
        names = {_normal(ln.split("==")[0]) for ln in pinned}
        files = sorted(f for f in Path(tmp).glob("*.whl") if _normal(f.name.split("-")[0]) in names)
        total_mb = sum(f.stat().st_size for f in files) / 2**20
        installed = Progress("scripts/el: .venv: install", total_mb, "MB")
        for batch in _batches(files):
            _pip(["install", "--no-index", "--no-deps", "--find-links", tmp, "--progress-bar", "off",
                  *map(str, batch)])
            installed.advance(sum(f.stat().st_size for f in batch) / 2**20)
        installed.close(complete=True)
    _pip(["install", "--quiet", "-r", str(req), "-c", str(cons)])


def main() -> int:
    try:
        setup(Path(sys.argv[1]))
    except SetupError as exc:
        print(f"scripts/el: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
