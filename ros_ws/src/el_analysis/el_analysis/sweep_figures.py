"""A sweep's figures: for each swept field, the tail error against the field's value, one line
per combination of the other fields; with several seeds per point, the mean over them with its
95 % interval (DIR/sweep_summary.csv); o where every claim held in every run, x where one failed
(DIR/sweep_<field>.png, .pdf and .svg, 300 dpi)."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from el_analysis.study_figures import readable_log, save_figure


def _read(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _numeric(text: str) -> bool:
    v = json.loads(text)
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _float(text: str) -> float:
    return float(text) if text else math.nan


def _points(out: Path) -> tuple[list[dict], bool]:
    """One entry per point: its field values, ``y`` (the tail error, or its mean over seeds),
    ``ci`` (the interval's half-width, 0 for one run) and ``held``."""
    summary = out / "sweep_summary.csv"
    rows = _read(summary) if summary.exists() else []
    if rows and any(int(r["runs"]) > 1 for r in rows):
        return [{**r, "y": _float(r["err_q_tail_max_mean"]), "ci": _float(r["err_q_tail_max_ci95"]),
                 "held": any(r[k] for k in r if k.endswith("_held_share"))
                 and all(r[k] in ("", "1.0") for k in r if k.endswith("_held_share"))} for r in rows], True
    rows = _read(out / "sweep.csv")
    return [{**r, "y": _float(r["err_q_tail_max"]), "ci": 0.0,
             "held": any(r[k] for k in r if k.endswith("_pass"))
             and all(r[k] in ("", "True") for k in r if k.endswith("_pass"))} for r in rows], False


def sweep_figures(out: Path, paths: list[str], search: bool = False) -> list[Path]:
    """The figures of the sweep in ``out``, one per numeric swept field; for a search, every
    trial a point (no lines: the other fields take a new value in each)."""
    points, seeded = _points(out)
    written: list[Path] = []
    for path in paths:
        if not all(_numeric(p[path]) for p in points):
            continue
        others = [] if search else [p for p in paths if p != path]
        groups: dict[str, list[dict]] = {}
        for p in points:
            groups.setdefault(", ".join(f"{o} = {json.loads(p[o])}" for o in others), []).append(p)
        fig, ax = plt.subplots(figsize=(6.0, 4.0))
        for label, members in sorted(groups.items()):
            members.sort(key=lambda p: float(json.loads(p[path])))
            x = [float(json.loads(p[path])) for p in members]
            y = [p["y"] for p in members]
            ci = [0.0 if not math.isfinite(p["ci"]) else p["ci"] for p in members]
            bars = ax.errorbar(x, y, yerr=ci if seeded else None, fmt="none" if search else "-", capsize=3,
                               label=label or None)
            colour = bars.lines[0].get_color() if bars.lines[0] is not None else "tab:blue"
            for held, marker in ((True, "o"), (False, "x")):
                ax.plot([a for a, p in zip(x, members) if p["held"] == held],
                        [b for b, p in zip(y, members) if p["held"] == held], marker, color=colour, ls="none")
        ax.set_xlabel(path)
        what = r"tail $\max_t \|q(t) - q_0(t)\|_2$ [rad]"
        ax.set_ylabel(("mean " + what + ", 95 % interval") if seeded else what, fontsize=8)
        finite = [p["y"] for p in points if math.isfinite(p["y"]) and p["y"] > 0]
        if finite and max(finite) / min(finite) > 10:   # log only over more than a decade
            ax.set_yscale("log")
        ax.set_title(f"{path}: o every claim held, x one failed", fontsize=9)
        if any(groups):
            ax.legend(fontsize=7)
        readable_log(ax)
        stem = "sweep_" + path.replace("[", "_").replace("]", "").replace(".", "_")
        written += save_figure(fig, out / f"{stem}.png")
    return written
