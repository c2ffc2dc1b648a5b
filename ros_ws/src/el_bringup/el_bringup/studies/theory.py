"""The theory's studies, each a set of reference runs (el_experiment) and its files: where the
tracking floor comes from (floor), each gain across its certified boundary (gains), the floor
against the physics step (exact), the largest delay claims 1 and 2 take (delay).

Every study takes a ``say`` for its lines (one per run, then its summary) and writes its table,
JSON and figure through :class:`~el_bringup.studies.results.StudyFiles`.
"""
from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from el_analysis.report import draw_delay_study, draw_floor_study, draw_gain_study
from el_bringup.progress import Progress
from el_bringup.studies.results import Column, StudyFiles, claim_columns
from el_experiment.delay_study import delay_study, largest_delay
from el_experiment.exactness import refinement
from el_experiment.floor_study import PHYSICS_STEPS_S, floor_study
from el_experiment.floor_study import VARIANTS as FLOOR_VARIANTS
from el_experiment.gain_study import gain_study
from el_experiment.metrics import strict_json
from el_experiment.scenario import Scenario

Say = Callable[[str], None]


class _Bar:
    """A progress bar whose total is known with the first finished run; its lines go above it."""

    def __init__(self, title: str, total: int | None = None):
        self.title = title
        self.bar = Progress(title, total, "runs", stream=sys.stdout) if total else None

    def row(self, line: str, total: int) -> None:
        if self.bar is None:
            self.bar = Progress(self.title, total, "runs", stream=sys.stdout)
        self.bar.write(line)
        self.bar.advance()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close(complete=True)


def _finish(files: StudyFiles, columns: Sequence[Column], rows: list, doc: dict, draw, say: Say) -> list[Path]:
    written = files.write(columns, rows, {**doc, "rows": [asdict(r) for r in rows]}, draw)
    say("  -> " + ", ".join([str(written[0]), *(p.name for p in written[1:])]))
    return written


FLOOR_COLUMNS: list[Column] = [("variant", lambda r: r.variant), ("physics_step_s", lambda r: r.physics_step_s),
                               ("rms_err_q_rad", lambda r: r.rms_err_q), ("max_err_q_rad", lambda r: r.max_err_q),
                               ("wall_s", lambda r: r.wall_s)]


def floor(sc: Scenario, out: Path, say: Say = print) -> list:
    """Where the tracking floor comes from: the floor study's variants at each physics step."""
    say(f"floor study of {sc.name}, {sc.duration_s:g} s runs, error over the last 5 s -> {out}")
    bar = _Bar(f"floor study of {sc.name}", len(FLOOR_VARIANTS) * len(PHYSICS_STEPS_S))
    rows = floor_study(sc, progress=lambda r: bar.row(
        f"  {r.variant:40s} physics {r.physics_step_s * 1e3:6.3f} ms: RMS {r.rms_err_q:.4f} rad, "
        f"max {r.max_err_q:.4f} rad ({r.wall_s:.1f} s)", 0))
    bar.close()
    doc = {"scenario": sc.name, "duration_s": sc.duration_s, "window_s": [max(0.0, sc.duration_s - 5.0), sc.duration_s]}
    _finish(StudyFiles(out, "floor"), FLOOR_COLUMNS, rows, doc, lambda p: draw_floor_study(rows, p), say)
    return rows


def exact(sc: Scenario, out: Path, say: Say = print) -> Any:
    """The tracking floor against the physics step, its fitted order and the verdict (exact.json)."""
    say(f"exactness by refinement of {sc.name}: {sc.duration_s:g} s reference runs at physics steps "
        f"{', '.join(f'{s * 1e3:g}' for s in PHYSICS_STEPS_S)} ms -> {out}")
    res = refinement(sc)
    for step, floor_q, wall in zip(res.steps_s, res.floors, res.walls_s):
        say(f"  physics step {step * 1e3:6.3f} ms: tail RMS ||q - q0|| {floor_q:.5f} rad ({wall:.1f} s)")
    say(f"  {res.verdict()}")
    out.mkdir(parents=True, exist_ok=True)
    path = StudyFiles(out, "exact").path(".json")
    path.write_text(json.dumps(strict_json({**asdict(res), "verdict": res.verdict()}), indent=2) + "\n")
    say(f"  -> {path}")
    return res


DELAY_COLUMNS: list[Column] = [
    ("period_s", lambda r: r.period_s), ("delay_steps", lambda r: r.delay_steps), ("delay_s", lambda r: r.delay_s),
    ("compensate", lambda r: r.compensate), ("tail_err_q_rad", lambda r: r.tail_err_q),
    ("outage_ball_rad", lambda r: r.outage_ball), *claim_columns(), ("wall_s", lambda r: r.wall_s)]


def _delay_line(r) -> str:
    return (f"  h = {r.period_s * 1e3:g} ms, delay {r.delay_s * 1e3:5.1f} ms"
            f"{' compensated' if r.compensate else '            '}: tail {r.tail_err_q:.4f} rad, outage "
            f"ball {r.outage_ball:.3f} rad, claims 1 and 2 {'hold' if r.holds_1_and_2 else 'FAIL'}")


def delay(sc: Scenario, out: Path, say: Say = print) -> list:
    """Claims 1 and 2 against a delay on every received sample, for h = 1 and 5 ms, with and
    without compensation; the largest delay each takes. Raises DelayStudyError."""
    say(f"delay study of {sc.name}, {sc.duration_s:g} s reference runs, two at a time -> {out}")
    bar = _Bar(f"delay study of {sc.name}")
    try:
        rows = delay_study(sc, progress=lambda r, total: bar.row(_delay_line(r), total))
    finally:
        bar.close()
    largest = []
    for period in sorted({r.period_s for r in rows}):
        for comp in (False, True):
            best = largest_delay(rows, period, comp)
            largest.append({"period_s": period, "compensate": comp, "largest_delay_s": best})
            say(f"  h = {period * 1e3:g} ms{', compensated' if comp else ''}: claims 1 and 2 hold up to a delay of "
                + (f"{best * 1e3:g} ms" if math.isfinite(best) else "none (not even without delay)"))
    doc = {"scenario": sc.name, "largest": largest}
    _finish(StudyFiles(out, "delay_study"), DELAY_COLUMNS, rows, doc,
            lambda p: draw_delay_study(rows, p, sc.name), say)
    return rows


GAIN_COLUMNS: list[Column] = [
    ("gain", lambda r: r.gain), ("value", lambda r: r.value), ("boundary", lambda r: r.boundary),
    ("certified", lambda r: r.certified), ("physics_step_s", lambda r: r.physics_step_s),
    ("diverged", lambda r: r.diverged), ("tail_err_q_rad", lambda r: r.tail_err_q),
    ("tail_err_rhat_rad", lambda r: r.tail_err_rhat), ("outage_ball_rad", lambda r: r.outage_ball),
    *claim_columns(), ("wall_s", lambda r: r.wall_s)]


def _gain_line(r) -> str:
    held = " ".join(f"{k}:{'-' if v is None else 'yes' if v else 'NO'}" for k, v in sorted(r.claims.items()))
    result = ("diverged" if r.diverged else f"tail {r.tail_err_q:.4f} rad, observer {r.tail_err_rhat:.4f} rad, "
              f"outage ball {r.outage_ball:.3f} rad")
    return (f"  {r.gain:>6} = {r.value:<8.4g} ({'certified' if r.certified else 'not certified'}, physics "
            f"{r.physics_step_s * 1e6:g} us): {result}; claims {held}")


def gains(sc: Scenario, names: Sequence[str], out: Path, say: Say = print) -> list:
    """Each gain of ``names`` across the boundary `scripts/el gains` certifies, confirmed by runs."""
    say(f"gain study of {sc.name}, {sc.duration_s:g} s reference runs, two at a time -> {out}")
    bar = _Bar(f"gain study of {sc.name}")
    try:
        rows = gain_study(sc, names, progress=lambda r, total: bar.row(_gain_line(r), total))
    finally:
        bar.close()
    doc = {"scenario": sc.name, "duration_s": sc.duration_s}
    _finish(StudyFiles(out, "gains_study"), GAIN_COLUMNS, rows, doc, lambda p: draw_gain_study(rows, p, sc.name), say)
    return rows
