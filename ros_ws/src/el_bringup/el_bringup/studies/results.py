"""A study's files: NAME.csv (one row per run), NAME.json (the rows and what they were run on)
and NAME.png, .pdf and .svg (the study's figure), written the same way for every study.

The JSON is strict (el_experiment.metrics.strict_json: a NaN or an infinite number, as a claim
whose window was never reached, is null), so that jq and other readers take it.
"""
from __future__ import annotations

import csv
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from el_experiment.metrics import strict_json

Row = Any
# A CSV column: its header and how to read it from one row.
Column = tuple[str, Callable[[Row], Any]]


def _claim(k: int) -> Callable[[Row], Any]:
    def get(row: Row) -> Any:
        return row.claims.get(k)
    return get


def claim_columns() -> list[Column]:
    """claim1..claim3: True, False or empty (not checked), from a row's ``claims`` dict."""
    return [(f"claim{k}", _claim(k)) for k in (1, 2, 3)]


@dataclass(frozen=True)
class StudyFiles:
    """The files of one study: ``folder/name.csv``, ``.json`` and ``.png``."""

    folder: Path
    name: str

    def path(self, suffix: str) -> Path:
        return self.folder / f"{self.name}{suffix}"

    def write(self, columns: Sequence[Column], rows: Sequence[Row], doc: dict, draw: Callable[[Path], None] | None
              ) -> list[Path]:
        """Write the table of ``rows``, ``doc`` as JSON and the figure ``draw`` makes; the paths written."""
        self.folder.mkdir(parents=True, exist_ok=True)
        with open(self.path(".csv"), "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow([header for header, _ in columns])
            writer.writerows([get(r) for _, get in columns] for r in rows)
        self.path(".json").write_text(json.dumps(strict_json(doc), indent=2, allow_nan=False, default=str) + "\n")
        written = [self.path(".csv"), self.path(".json")]
        if draw is not None:   # the figure as PNG, PDF and SVG (el_analysis.study_figures)
            draw(self.path(".png"))
            written += [self.path(suffix) for suffix in (".png", ".pdf", ".svg")]
        return written
