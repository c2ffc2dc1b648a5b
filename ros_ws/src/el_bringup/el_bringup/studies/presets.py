"""The studies, run as presets of the sweep (el_experiment.presets): every run a Dask task on a
local cluster or a running one, the tables in DIR/<table>/sweep.csv and .parquet, and the
study's own files beside them (StudyFiles: its table in the study's terms, JSON and figure).

``run_preset`` runs whatever rows the tables lack (a study started again over its DIR goes on
where it stopped), then rebuilds the study's conclusions from every row.
"""
from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict
from operator import itemgetter
from pathlib import Path

from el_analysis.report import draw_delay_study, draw_floor_study, draw_gain_study, draw_netsweep
from el_bringup.progress import Progress
from el_bringup.studies.results import Column, StudyFiles, claim_columns
from el_bringup.studies.sweep_runs import sweep_task
from el_experiment import presets
from el_experiment.delay_study import largest_delay
from el_experiment.metrics import strict_json
from el_experiment.presets import Preset
from el_experiment.sweep import RESULTS, check_points, dask_client, done_points, point_key, sweep_tables, write_parquet

Say = Callable[[str], None]

GAIN_COLUMNS: list[Column] = [
    ("gain", lambda r: r.gain), ("value", lambda r: r.value), ("boundary", lambda r: r.boundary),
    ("certified", lambda r: r.certified), ("physics_step_s", lambda r: r.physics_step_s),
    ("diverged", lambda r: r.diverged), ("tail_err_q_rad", lambda r: r.tail_err_q),
    ("tail_err_rhat_rad", lambda r: r.tail_err_rhat), ("outage_ball_rad", lambda r: r.outage_ball),
    *claim_columns(), ("wall_s", lambda r: r.wall_s)]
DELAY_COLUMNS: list[Column] = [
    ("period_s", lambda r: r.period_s), ("delay_steps", lambda r: r.delay_steps), ("delay_s", lambda r: r.delay_s),
    ("compensate", lambda r: r.compensate), ("tail_err_q_rad", lambda r: r.tail_err_q),
    ("outage_ball_rad", lambda r: r.outage_ball), *claim_columns(), ("wall_s", lambda r: r.wall_s)]
FLOOR_COLUMNS: list[Column] = [("variant", lambda r: r.variant), ("physics_step_s", lambda r: r.physics_step_s),
                               ("rms_err_q_rad", lambda r: r.rms_err_q), ("max_err_q_rad", lambda r: r.max_err_q),
                               ("wall_s", lambda r: r.wall_s)]
NETSWEEP_COLUMNS = ("delay_ms", "loss_percent", "compensated", "tail_rms_err_q", "outage_max_err_q",
                    "observer_reconvergence_s", "claims_held", "claims_checked", "missing_data_steps",
                    "real_time_factor", "rate_held", "error")


def _line(preset: Preset, table, row: dict) -> str:
    values = ", ".join(f"{f.path} = {row[f.path]}" for f in table.fields)
    if row.get("diverged"):
        return f"  {table.out.name}: {values}: diverged"
    claims = " ".join(f"{k}:{'-' if row.get(f'claim{k}_pass') is None else 'yes' if row[f'claim{k}_pass'] else 'NO'}"
                      for k in preset.scenario.expect_claims)
    return (f"  {table.out.name}: {values}: tail {shown(row.get('err_q_tail_max'))} rad, outage ball "
            f"{shown(row.get('err_q_outage_max'))} rad; claims {claims} ({row['wall_s']:.1f} s on {row['machine']})")


def shown(x, digits: int = 4) -> str:
    """A measured number for a line of output: ``digits`` significant, "-" where there is none."""
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}g}"


def _remaining(preset: Preset) -> int:
    count = 0
    for table in preset.tables:
        done = done_points(table.out / RESULTS)
        count += sum(point_key(table.fields, p) not in done for p in table.points)
    return count


def run_preset(preset: Preset, source: str, out: Path, duration: float | None, jobs: int,
               scheduler: str | None = None, say: Say = print) -> list:
    """Run the rows the preset's tables lack (Dask: a local cluster of ``jobs`` processes, or the
    scheduler's), write each table's Parquet, then the study's files; returns the study's rows
    (a Refinement for ``exact``). ScenarioError before the first run for a point that is not
    one; SweepError for a run that fails (the rows before it stay)."""
    for table in preset.tables:
        check_points(source, table.fields, table.points, duration, preset.mode)
    todo = _remaining(preset)
    where = f"the Dask cluster at {scheduler}" if scheduler else f"{jobs} local processes"
    say(f"study {preset.name} of {preset.scenario.name}: {todo} {preset.mode} runs on {where} -> {out}")
    bar = Progress(f"{preset.name} of {preset.scenario.name}", todo, "runs", enabled=say is print, stream=sys.stdout)
    write = bar.write if say is print else say
    try:
        for table, row in sweep_tables(source, preset.tables, duration, sweep_task(preset.mode, out / "runs"),
                                       dask_client(scheduler, jobs)):
            write(_line(preset, table, row))
            bar.advance()
    finally:
        bar.close(complete=True)
    for table in preset.tables:
        write_parquet(table.out)
    return CONCLUDE[preset.name](preset, out, say)


def _finish(files: StudyFiles, columns: Sequence[Column], rows: list, doc: dict, draw, say: Say) -> None:
    written = files.write(columns, rows, {**doc, "rows": [r if isinstance(r, dict) else asdict(r) for r in rows]},
                          draw)
    say("  -> " + ", ".join([str(written[0]), *(p.name for p in written[1:])]))


def _gains(preset: Preset, out: Path, say: Say) -> list:
    rows = presets.gain_rows(preset)
    doc = {"scenario": preset.scenario.name, "duration_s": preset.scenario.duration_s,
           "boundaries": preset.boundaries}
    _finish(StudyFiles(out, "gains_study"), GAIN_COLUMNS, rows, doc,
            lambda p: draw_gain_study(rows, p, preset.scenario.name), say)
    return rows


def _exact(preset: Preset, out: Path, say: Say):
    res = presets.refinement_of(preset)
    for step, floor_q, wall in zip(res.steps_s, res.floors, res.walls_s):
        say(f"  physics step {step * 1e3:6.3f} ms: tail RMS ||q - q0|| {floor_q:.5f} rad ({wall:.1f} s)")
    say(f"  {res.verdict()}")
    path = StudyFiles(out, "exact").path(".json")
    path.write_text(json.dumps(strict_json({**asdict(res), "verdict": res.verdict()}), indent=2) + "\n")
    say(f"  -> {path}")
    return res


def _delay(preset: Preset, out: Path, say: Say) -> list:
    rows = presets.delay_rows(preset)
    largest = []
    for period in sorted({r.period_s for r in rows}):
        for comp in (False, True):
            best = largest_delay(rows, period, comp)
            largest.append({"period_s": period, "compensate": comp, "largest_delay_s": best})
            say(f"  h = {period * 1e3:g} ms{', compensated' if comp else ''}: claims 1 and 2 hold up to a delay of "
                + (f"{best * 1e3:g} ms" if math.isfinite(best) else "none (not even without delay)"))
    _finish(StudyFiles(out, "delay_study"), DELAY_COLUMNS, rows, {"scenario": preset.scenario.name,
                                                                  "largest": largest},
            lambda p: draw_delay_study(rows, p, preset.scenario.name), say)
    return rows


def _floor(preset: Preset, out: Path, say: Say) -> list:
    rows = presets.floor_rows(preset)
    sc = preset.scenario
    doc = {"scenario": sc.name, "duration_s": sc.duration_s, "window_s": [max(0.0, sc.duration_s - 5.0), sc.duration_s]}
    _finish(StudyFiles(out, "floor"), FLOOR_COLUMNS, rows, doc, lambda p: draw_floor_study(rows, p), say)
    return rows


def _netsweep(preset: Preset, out: Path, say: Say) -> list:
    rows = presets.netsweep_rows(preset)
    sc = preset.scenario
    doc = {"scenario": sc.name, "duration_s": sc.duration_s, "communication_period_s": sc.period_s}
    _finish(StudyFiles(out, "netsweep"), [(c, itemgetter(c)) for c in NETSWEEP_COLUMNS], rows, doc,
            lambda p: draw_netsweep(rows, p, sc.name), say)
    return rows


CONCLUDE = {"gains": _gains, "exact": _exact, "delay": _delay, "floor": _floor, "netsweep": _netsweep}
