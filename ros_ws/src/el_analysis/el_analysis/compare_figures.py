"""``scripts/el compare``'s figure: per measure (the error before and during the outage and in
the last 5 s, the peak torque over the ratings) a panel of bars, one group per condition and one
bar per controller (the mean over repetitions), hatched where a claim the scenario expects
failed or the run diverged (DIR/compare.png, .pdf and .svg, 300 dpi)."""
from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from el_analysis.study_figures import ERR_Q, readable_log, save_figure

PANELS = (("err_q_before_outage", "the second before the outage [rad]", True),
          ("err_q_outage_max", "outage ball [rad]", True), ("err_q_tail_max", f"tail {ERR_Q} [rad]", True),
          ("peak_over_rating", r"peak $|\tau|$ / rating", True), ("peak_torque_nm", r"peak $|\tau|$ [N m]", True))


def _mean(rows: Sequence[Mapping[str, Any]], key: str) -> float:
    values = [r[key] for r in rows if isinstance(r.get(key), float) and math.isfinite(r[key])]
    return float(np.mean(values)) if values else math.nan


def compare_figure(rows: Sequence[Mapping[str, Any]], path: Path, scenario: str, expected: Sequence[int]) -> list[Path]:
    """Draw ``rows`` (el_experiment.compare.compare_rows) to ``path`` and its PDF and SVG."""
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    conditions = list(dict.fromkeys(r["condition"] for r in rows))
    panels = [p for p in PANELS if any(isinstance(r.get(p[0]), float) and math.isfinite(r[p[0]]) for r in rows)]
    panels = [p for p in panels if p[0] != "peak_torque_nm" or not any(q[0] == "peak_over_rating" for q in panels)]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.8), squeeze=False)
    width = 0.8 / max(len(controllers), 1)
    x = np.arange(len(conditions))
    for ax, (key, title, log) in zip(axes[0], panels):
        for n, name in enumerate(controllers):
            cells = [[r for r in rows if r["controller"] == name and r["condition"] == c] for c in conditions]
            heights = [_mean(cell, key) for cell in cells]
            failed = [any(r.get("diverged") or any(r.get(f"claim{k}_pass") is False for k in expected) for r in cell)
                      for cell in cells]
            bars = ax.bar(x + (n - (len(controllers) - 1) / 2) * width, heights, width, label=name, color=f"C{n}")
            for bar, bad in zip(bars, failed):
                if bad:
                    bar.set_hatch("//")
        ax.set_xticks(x, [_short(c) for c in conditions], fontsize=7)
        ax.set_title(title, fontsize=10)
        if log:
            ax.set_yscale("log")
            readable_log(ax)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"{scenario}: controllers side by side (hatched: an expected claim failed)", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def _short(condition: str) -> str:
    """A condition as a tick label: each field as its first and last names and its value, one a
    line (``agents[3] mass_kg = 2``); the seed where it is not 0."""
    lines = []
    for path, value in json.loads(condition).items():
        if path == "seed":
            if value:
                lines.append(f"seed {value}")
            continue
        names = path.split(".")
        shown = names[0] if len(names) == 1 else f"{names[0]} {names[-1]}"
        lines.append(f"{shown} = {json.dumps(value)[:24]}")
    return "\n".join(lines) or "as is"
