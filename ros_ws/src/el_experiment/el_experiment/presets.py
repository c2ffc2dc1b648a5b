"""The studies as presets of the sweep: each is one or more sweep tables of scenario fields
(:class:`el_experiment.sweep.SweepTable`, all run at once on one Dask cluster) and what it reads
from their rows.

- ``gains``: each gain across the boundary ``scripts/el gains`` certifies, the others the
  scenario's, at one physics step per gain that resolves its stiffest value (el_experiment.gain_study);
- ``exact``: the tracking floor at physics steps 0.1, 0.05 and 0.025 ms and its fitted order
  (el_experiment.exactness);
- ``delay``: claims 1 and 2 against whole periods of delay on every received sample, for
  h = 1 and 5 ms, with and without compensation (el_experiment.delay_study);
- ``floor``: the floor as it is, with G_B straight from the leader and with the observer bypassed,
  at each physics step (el_experiment.floor_study);
- ``netsweep``: realtime runs over link delay by loss, every agent on its own host
  (``link.*`` fields, el_experiment.sweep.LINK_KEYS), and the single-host run.

A preset's tables lie in DIR/<table>/sweep.csv; a preset started again over its DIR runs only
the rows they lack. Its conclusions are rebuilt from the tables, whichever run made them.
"""
from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from el_experiment.delay_study import DELAYS_MS, PERIODS_S, DelayRow
from el_experiment.exactness import Refinement, verdict_of
from el_experiment.floor_study import PHYSICS_STEPS_S, VARIANTS, FloorRow, star_estimate
from el_experiment.gain_study import GAINS, GainRow, boundaries, resolving_step, sweep_values
from el_experiment.scenario import Scenario, ScenarioError
from el_experiment.sweep import CLAIMS, RESULTS, TAILS, SweepTable, SweptField, grid

PRESETS = ("gains", "exact", "delay", "floor", "netsweep")
GAIN_PATHS = {"beta": "controller.beta", "eta": "controller.eta", "mu": "controller.mu",
              "omega1": "observer.omega1", "omega2": "observer.omega2"}
NETSWEEP_DELAYS_MS = (0.0, 2.0, 5.0, 10.0, 20.0)
NETSWEEP_LOSSES = (0.0, 1.0, 5.0, 10.0, 20.0)


@dataclass(frozen=True)
class Preset:
    """A study as sweep tables: its name, the runs' mode, the tables, and what reading their
    rows needs (``boundaries``: the gains' certified boundaries)."""

    name: str
    mode: str
    scenario: Scenario
    tables: tuple[SweepTable, ...]
    boundaries: dict[str, float] = field(default_factory=dict)


def _table(out: Path, name: str, fields: Sequence[SweptField], source: str,
           points: Sequence[tuple] | None = None) -> SweepTable:
    fields = tuple(fields)
    return SweepTable(out / name, fields, tuple(points if points is not None else grid(fields, False, source)))


def gains_preset(sc: Scenario, out: Path, fixed: Sequence[SweptField] = (), names: Sequence[str] = GAINS,
                 values: dict[str, Sequence[float]] | None = None) -> Preset:
    """One table per gain of ``names``: its values (:func:`sweep_values`, or ``values[gain]``)
    at the physics step that resolves them all; ``fixed``: single-valued fields of every run."""
    unknown = [g for g in names if g not in GAINS]
    if unknown:
        raise ScenarioError(sc.source, "--gains", f"unknown gain(s) {', '.join(unknown)}; known: {', '.join(GAINS)}")
    bounds = boundaries(sc)
    tables = []
    for g in names:
        swept = tuple((values or {}).get(g) or sweep_values(sc, g, bounds[g]))
        step = resolving_step(sc, g, swept)
        fields = (*fixed, SweptField(GAIN_PATHS[g], swept), SweptField("physics_step_s", (step,)))
        tables.append(_table(out, f"gains_{g}", fields, sc.source))
    return Preset("gains", "reference", sc, tuple(tables), bounds)


def exact_preset(sc: Scenario, out: Path, fixed: Sequence[SweptField] = ()) -> Preset:
    """The scenario at each physics step of PHYSICS_STEPS_S."""
    fields = (*fixed, SweptField("physics_step_s", PHYSICS_STEPS_S))
    return Preset("exact", "reference", sc, (_table(out, "exact", fields, sc.source),))


def delay_preset(sc: Scenario, out: Path, fixed: Sequence[SweptField] = ()) -> Preset:
    """Every (period, delay in whole periods, compensation) of the delay study's grid."""
    points = []
    for period in PERIODS_S:
        for steps in sorted({round(d / 1e3 / period) for d in DELAYS_MS}):
            points += [(period, steps, comp) for comp in (False, True) if steps or not comp]
    base = grid(fixed, False, sc.source)[0] if fixed else ()
    fields = (*fixed, SweptField("communication_period_s", PERIODS_S),
              SweptField("delay.steps", tuple(sorted({p[1] for p in points}))),
              SweptField("delay.compensate", (False, True)))
    return Preset("delay", "reference", sc, (_table(out, "delay", fields, sc.source,
                                                    [(*base, *p) for p in points]),))


def floor_preset(sc: Scenario, out: Path, fixed: Sequence[SweptField] = ()) -> Preset:
    """One table per variant of the floor study, each at every physics step."""
    steps = SweptField("physics_step_s", PHYSICS_STEPS_S)
    variants = ((), (SweptField("graphs.estimate", (star_estimate(sc),)),), (SweptField("observer.bypass", (True,)),))
    tables = [_table(out, f"floor_{name}", (*fixed, *extra, steps), sc.source)
              for name, extra in zip(("as_is", "star", "bypassed"), variants)]
    return Preset("floor", "reference", sc, tuple(tables))


def netsweep_preset(sc: Scenario, out: Path, fixed: Sequence[SweptField] = (),
                    delays_ms: Sequence[float] = NETSWEEP_DELAYS_MS, losses: Sequence[float] = NETSWEEP_LOSSES,
                    compensations: Sequence[bool] = (False,)) -> Preset:
    """Realtime runs at every (delay, loss, compensation) with every agent on its own host, and
    the single-host run (null link) first."""
    base = grid(fixed, False, sc.source)[0] if fixed else ()
    points = [(*base, None, None, False)] + [(*base, d, loss, c) for d in delays_ms for loss in losses
                                             for c in compensations]
    fields = (*fixed, SweptField("link.delay_ms", tuple(delays_ms)), SweptField("link.loss_percent", tuple(losses)),
              SweptField("delay.compensate", tuple(compensations)))
    return Preset("netsweep", "realtime", sc, (_table(out, "netsweep", fields, sc.source, points),))


def read_rows(table: SweepTable) -> list[dict[str, Any]]:
    """DIR/sweep.csv's rows, typed: the fields' values from JSON, verdicts True/False/None,
    numbers as floats (NaN where empty), seed and repetition as integers."""
    path = table.out / RESULTS
    if not path.exists():
        return []
    paths = {f.path for f in table.fields}
    with open(path, newline="") as f:
        return [{k: _typed(k, v, paths) for k, v in row.items()} for row in csv.DictReader(f)]


_VERDICTS = {"True": True, "False": False, "": None}


def _typed(key: str, text: str, paths: set[str]) -> Any:
    if key in paths:
        return json.loads(text)
    if key in ("point", "machine", "run_dir"):
        return text
    if key in ("seed", "repetition"):
        return int(text)
    if key.endswith("_pass") or key in ("diverged", "rate_held"):
        return _VERDICTS.get(text, text)
    return float(text) if text != "" else math.nan


def _claims(row: dict, ids: Sequence[int] = (1, 2, 3)) -> dict[int, bool | None]:
    return {k: row.get(f"claim{k}_pass") for k in ids}


def _error(row: dict, key: str) -> float:
    return math.inf if row.get("diverged") else row[key]


def gain_rows(preset: Preset) -> list[GainRow]:
    """The gain study's rows, by gain (in the preset's order) and value."""
    rows = []
    for table in preset.tables:
        gain = next(g for g, p in GAIN_PATHS.items() if p == table.fields[-2].path)
        bound = preset.boundaries[gain]
        for r in read_rows(table):
            value = float(r[GAIN_PATHS[gain]])
            rows.append(GainRow(gain, value, bound, bool(value > bound) if math.isfinite(bound) else False,
                                _error(r, "err_q_tail_max"), _error(r, "err_rhat_tail_max"),
                                _error(r, "err_q_outage_max"), _claims(r), r["wall_s"], r["physics_step_s"],
                                bool(r.get("diverged"))))
    order = [t.out.name.removeprefix("gains_") for t in preset.tables]
    return sorted(rows, key=lambda r: (order.index(r.gain), r.value))


def refinement_of(preset: Preset) -> Refinement:
    """The exactness verdict from the preset's rows (physics step coarsest first)."""
    rows = sorted(read_rows(preset.tables[0]), key=lambda r: -r["physics_step_s"])
    return verdict_of(preset.scenario.name, [r["physics_step_s"] for r in rows],
                      [_error(r, "err_q_tail_rms") for r in rows], [r["wall_s"] for r in rows])


def delay_rows(preset: Preset) -> list[DelayRow]:
    """The delay study's rows, by period, compensation and delay."""
    rows = []
    for r in read_rows(preset.tables[0]):
        period, steps = r["communication_period_s"], int(r["delay.steps"])
        rows.append(DelayRow(period, steps, steps * period, bool(r["delay.compensate"]), _error(r, "err_q_tail_max"),
                             _error(r, "err_q_outage_max"), _claims(r), r["wall_s"]))
    return sorted(rows, key=lambda r: (r.period_s, r.compensate, r.delay_steps))


def floor_rows(preset: Preset) -> list[FloorRow]:
    """The floor study's rows, by variant and physics step (coarsest first)."""
    rows = []
    for variant, table in zip(VARIANTS, preset.tables):
        for r in sorted(read_rows(table), key=lambda r: -r["physics_step_s"]):
            rows.append(FloorRow(variant, r["physics_step_s"], _error(r, "err_q_tail_rms"),
                                 _error(r, "err_q_tail_max"), r["wall_s"]))
    return rows


def netsweep_rows(preset: Preset) -> list[dict[str, Any]]:
    """The network sweep's rows (el_bringup's netsweep figure): the single-host run first."""
    expected = [k for k in CLAIMS if k in preset.scenario.expect_claims]
    rows = []
    for r in read_rows(preset.tables[0]):
        held = [r[f"claim{k}_pass"] for k in expected if r[f"claim{k}_pass"] is not None]
        code = r.get("exit_code")
        # A run that wrote no metrics (it did not start, or was cut) is a row of its exit code alone.
        failed = all(math.isnan(r[k]) for k in TAILS)
        rows.append({"delay_ms": r["link.delay_ms"], "loss_percent": r["link.loss_percent"],
                     "compensated": bool(r["delay.compensate"]), "tail_rms_err_q": _finite(r["err_q_tail_rms"]),
                     "outage_max_err_q": _finite(r["err_q_outage_max"]),
                     "observer_reconvergence_s": _finite(r["observer_reconvergence_s"]),
                     "claims_held": sum(held), "claims_checked": len(held),
                     "missing_data_steps": _count(r["missing_data_steps"]),
                     "real_time_factor": _finite(r["real_time_factor"]), "rate_held": r["rate_held"],
                     "error": f"no result, exit {code:g}" if failed else None, "run_dir": r["run_dir"]})
    return sorted(rows, key=lambda r: (r["delay_ms"] is not None, r["delay_ms"] or 0.0, r["loss_percent"] or 0.0,
                                       r["compensated"]))


def _count(x: float) -> int | None:
    return None if math.isnan(x) else int(x)


def _finite(x: float) -> float | None:
    return x if isinstance(x, float) and math.isfinite(x) else None
