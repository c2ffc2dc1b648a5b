"""A sweep's search instead of a grid (``scripts/el sweep --search N``): optuna's TPE sampler
picks each field's value within its range, a trial is one reference run as a Dask task, the
objective is minimised, and the margins of the expected claims a run measures are the
constraints (a trial is feasible where every one is at least zero; a run cut before a claim's
window constrains nothing by it). Every trial goes in DIR/sweep.csv as a row.

A field of a search is ``PATH=LOW..HIGH`` (a float between them), ``PATH=LOW..HIGH:log``
(sampled on a log scale) or ``PATH=V1,V2,...`` (one of the values).
"""
from __future__ import annotations

import csv
import json
import math
import re
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from el_experiment.scenario import ScenarioError
from el_experiment.sweep import CLAIMS, RESULTS, columns, dask_client, run_task, task_scenario
from el_experiment.yamlfile import yaml_value

OBJECTIVES = {"tail_error": "err_q_tail_max", "tail_rms": "err_q_tail_rms", "outage_ball": "err_q_outage_max"}
_RANGE = re.compile(r"^\s*([-+0-9.eE]+)\s*\.\.\s*([-+0-9.eE]+)\s*(:log)?\s*$")


@dataclass(frozen=True)
class SearchField:
    """One field of a search: a float range (``log``: sampled on a log scale) or choices."""

    path: str
    low: float = math.nan
    high: float = math.nan
    log: bool = False
    choices: tuple[Any, ...] = ()

    def suggest(self, trial: Any) -> Any:
        if self.choices:
            return trial.suggest_categorical(self.path, list(self.choices))
        return trial.suggest_float(self.path, self.low, self.high, log=self.log)


def parse_search_field(item: str, source: str) -> SearchField:
    """``PATH=LOW..HIGH[:log]`` or ``PATH=V1,V2,...``; ScenarioError (field ``--set PATH``)."""
    path, eq, text = item.partition("=")
    path = path.strip()
    field = f"--set {path or item}"
    if not eq or not path or not text.strip():
        raise ScenarioError(source, field, f"{item!r} is not PATH=LOW..HIGH[:log] or PATH=V1,V2,...")
    m = _RANGE.match(text)
    if m is None:
        try:
            return SearchField(path, choices=tuple(yaml_value(v) for v in text.split(",")))
        except yaml.YAMLError as exc:
            raise ScenarioError(source, field, f"{text!r}: {str(exc).splitlines()[0]}") from None
    try:
        low, high = float(m.group(1)), float(m.group(2))
    except ValueError:
        raise ScenarioError(source, field, f"{text!r} is not LOW..HIGH with numbers") from None
    log = m.group(3) is not None
    if not (math.isfinite(low) and math.isfinite(high) and low < high) or (log and low <= 0):
        raise ScenarioError(source, field, f"{text!r}: needs LOW < HIGH, finite" + (", LOW > 0 on a log scale"
                                                                                   if log else ""))
    return SearchField(path, low, high, log)


def _value(row: dict, name: str) -> float:
    v = row.get(name)
    return float(v) if isinstance(v, (int, float)) and v is not None and math.isfinite(v) else math.nan


def _tell(study: Any, trial: Any, values: dict, result: dict, key: str, expect: Sequence[int]) -> dict:
    """Give the sampler a trial's outcome (its objective, and as constraints the margins of the
    expected claims the run measured: feasible where each is >= 0); the trial's row."""
    import optuna

    margins = {k: _value(result, f"claim{k}_margin") for k in expect
               if k in CLAIMS and result.get(f"claim{k}_pass") is not None}   # checked: its window was run
    constraints = [-m for m in margins.values() if math.isfinite(m)]
    for k, m in margins.items():
        if math.isfinite(m):
            trial.set_constraint(f"claim{k}", -m)   # feasible at <= 0: a margin >= 0
    goal = _value(result, key)
    if math.isfinite(goal):
        study.tell(trial, goal)
    else:
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
    return {"point": json.dumps({**values, "trial": trial.number}), **{p: json.dumps(v) for p, v in values.items()},
            "seed": 0, "repetition": 0, **result, "trial": trial.number, "objective": goal,
            "feasible": all(c <= 0 for c in constraints)}


def search(source: str, fields: Sequence[SearchField], trials: int, out: Path, duration: float | None, jobs: int,
           scheduler: str | None = None, objective: str = "tail_error", expect: Sequence[int] = (1, 2, 3),
           seed: int = 0) -> Iterator[dict]:
    """``trials`` trials, ``jobs`` at a time, each a row appended to DIR/sweep.csv (and yielded);
    the sampler is seeded, so a search is repeatable."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    key = OBJECTIVES[objective]
    sampler = optuna.samplers.TPESampler(seed=seed)   # it reads the trials' constraints (Trial.set_constraint)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    out.mkdir(parents=True, exist_ok=True)
    path, header = out / RESULTS, [*columns(fields), "trial", "objective", "feasible"]  # type: ignore[arg-type]
    scenario, tag = task_scenario(source), uuid.uuid4().hex[:12]
    with dask_client(scheduler, jobs) as client, open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, header)
        writer.writeheader()
        done = 0
        while done < trials:
            batch = [study.ask() for _ in range(min(max(1, jobs), trials - done))]
            values = [{fl.path: fl.suggest(t) for fl in fields} for t in batch]
            futures = [client.submit(run_task, scenario, [f"{p}={json.dumps(v)}" for p, v in vals.items()], duration,
                                     key=f"el-search-{tag}-{done + n}", pure=False) for n, vals in enumerate(values)]
            for trial, vals, fut in zip(batch, values, futures):
                row = _tell(study, trial, vals, fut.result(), key, expect)
                writer.writerow(row)
                f.flush()
                yield row
            done += len(batch)
