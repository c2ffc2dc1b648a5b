"""A sweep's figures: for each swept field, the tail error of every run against the field's
value, one line per combination of the other fields, the runs whose claims all held marked
(DIR/sweep_<field>.png, .pdf and .svg, 300 dpi)."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from el_analysis.study_figures import readable_log, save_figure


def _rows(out: Path) -> list[dict]:
    with open(out / "sweep.csv", newline="") as f:
        return list(csv.DictReader(f))


def _held(row: dict) -> bool:
    verdicts = [row[k] for k in row if k.endswith("_pass") and row[k] != ""]
    return bool(verdicts) and all(v == "True" for v in verdicts)


def _numeric(text: str) -> bool:
    v = json.loads(text)
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _value(text: str) -> float:
    return float(json.loads(text))


def sweep_figures(out: Path, paths: list[str]) -> list[Path]:
    """The figures of the sweep in ``out`` (its DIR/sweep.csv), one per numeric swept field."""
    rows, written = _rows(out), []
    for path in paths:
        others = [p for p in paths if p != path]
        groups: dict[str, list[dict]] = {}
        for row in rows:
            groups.setdefault(", ".join(f"{p} = {json.loads(row[p])}" for p in others), []).append(row)
        if not all(_numeric(r[path]) for r in rows):
            continue
        fig, ax = plt.subplots(figsize=(6.0, 4.0))
        for label, members in sorted(groups.items()):
            members.sort(key=lambda r: _value(r[path]))
            x = [_value(r[path]) for r in members]
            y = [float(r["err_q_tail_max"]) if r["err_q_tail_max"] else float("nan") for r in members]
            line, = ax.plot(x, y, "-", label=label or None)
            ax.plot([a for a, r in zip(x, members) if _held(r)], [b for b, r in zip(y, members) if _held(r)], "o",
                    color=line.get_color())
            ax.plot([a for a, r in zip(x, members) if not _held(r)], [b for b, r in zip(y, members) if not _held(r)],
                    "x", color=line.get_color())
        ax.set_xlabel(path)
        ax.set_ylabel(r"tail $\max_t \|q(t) - q_0(t)\|_2$ [rad]")
        finite = [float(r["err_q_tail_max"]) for r in rows if r["err_q_tail_max"]]
        if finite and min(finite) > 0 and max(finite) / min(finite) > 10:   # log only over more than a decade
            ax.set_yscale("log")
        ax.set_title(f"{path}: o every claim held, x one failed", fontsize=9)
        if any(groups):
            ax.legend(fontsize=7)
        readable_log(ax)
        stem = "sweep_" + path.replace("[", "_").replace("]", "").replace(".", "_")
        written += save_figure(fig, out / f"{stem}.png")
    return written
