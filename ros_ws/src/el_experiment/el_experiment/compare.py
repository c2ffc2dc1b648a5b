"""Laws side by side: ``scripts/el compare`` runs one scenario, with its faults, conditions and
seeds, once per controller, as a sweep whose first field is the scenario's ``controller`` block
(el_experiment.sweep), and tabulates each run (DIR/compare.csv).

A paper law (``sign``, ``continuous``) takes the scenario's own gains; any other takes its
defaults and the ``--law NAME.PARAM=VALUE`` given. The conditions are the other ``--set`` fields
(their product) and the seeds; every controller meets every condition.
"""
from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from el_core.control_laws import PAPER_LAWS, LawError, check_values, law_class
from el_experiment.law_fields import PAPER_KEYS
from el_experiment.scenario import Scenario, ScenarioError
from el_experiment.sweep import CLAIMS, SweptField, split_values
from el_experiment.yamlfile import yaml_value

RESULTS = "compare.csv"
MEASURES = ("err_q_tail_max", "err_q_tail_rms", "err_q_before_outage", "err_q_outage_max", "peak_torque_nm",
            "peak_over_rating", "saturated_share")
"""What each row of compare.csv holds of its run, beside the claims (el_experiment.sweep's columns)."""


def parse_law_settings(items: Sequence[str], source: str) -> dict[str, dict[str, Any]]:
    """``--law NAME.PARAM=VALUE`` items by law: {NAME: {PARAM: VALUE}}; ScenarioError for one
    that is not NAME.PARAM=VALUE."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        key, eq, text = item.partition("=")
        name, dot, param = key.strip().partition(".")
        if not (eq and dot and name and param and text.strip()):
            raise ScenarioError(source, f"--law {key.strip() or item}", f"{item!r} is not NAME.PARAM=VALUE")
        out.setdefault(name, {})[param] = yaml_value(text)
    return out


def parse_controllers(text: str, source: str) -> list[tuple[str, dict[str, Any]]]:
    """``--controllers A,B,{type: C, p: 1}``: each entry a law's name or a YAML mapping of its
    type and parameters (commas inside brackets stay in their entry), as (name, parameters)."""
    out = []
    for item in split_values(text):
        try:
            value = yaml_value(item) if item else None
        except ValueError as exc:
            raise ScenarioError(source, "--controllers", f"{item!r} is not a law's name nor a mapping: {exc}") from None
        if isinstance(value, dict) and isinstance(value.get("type"), str):
            out.append((value["type"], {k: v for k, v in value.items() if k != "type"}))
        elif isinstance(value, str) and value:
            out.append((value, {}))
        else:
            raise ScenarioError(source, "--controllers", f"{item!r}: give a law's name or {{type: NAME, PARAM: VALUE}}")
    if not out:
        raise ScenarioError(source, "--controllers", "name at least one law")
    return out


def controller_blocks(sc: Scenario, laws: Sequence[tuple[str, Mapping[str, Any]]],
                      settings: Mapping[str, Mapping[str, Any]]) -> tuple[dict[str, Any], ...]:
    """The scenario's ``controller`` block for each (law, parameters) of ``laws``: a paper law
    with the scenario's gains (and ``settings[NAME]`` and its own parameters over them), any
    other its defaults, settings and parameters, each checked; ScenarioError (field
    ``--controllers`` or ``--law``) naming what is wrong."""
    unused = set(settings) - {name for name, _ in laws}
    if unused:
        raise ScenarioError(sc.source, f"--law {sorted(unused)[0]}", "sets a law that --controllers does not name")
    blocks = []
    for name, own in laws:
        given = {**settings.get(name, {}), **own}
        try:
            law_class(name)
        except LawError as exc:
            raise ScenarioError(sc.source, "--controllers", str(exc)) from None
        if name in PAPER_LAWS:
            blocks.append(_paper_block(sc, name, given))
            continue
        try:
            check_values(name, given)
        except LawError as exc:
            raise ScenarioError(sc.source, f"--law {name}.{str(exc).partition(':')[0]}",
                                str(exc).partition(": ")[2]) from None
        blocks.append({"type": name, **given})
    return tuple(blocks)


def _paper_block(sc: Scenario, name: str, given: dict[str, Any]) -> dict[str, Any]:
    raw = sc.raw.get("controller") or {}
    if "type" in raw and raw["type"] not in PAPER_LAWS:
        raise ScenarioError(sc.source, "--controllers", f"{name} takes its gains from the scenario's controller "
                            f"block, which is {raw['type']}'s")
    block = {k: v for k, v in raw.items() if k in PAPER_KEYS}
    block.update(given)
    block["type"] = name
    if name == "sign":
        block["epsilon"] = None
    elif block.get("epsilon") is None:
        raise ScenarioError(sc.source, "--controllers", "continuous needs an epsilon: the scenario's "
                            "controller.epsilon, or --law continuous.epsilon=VALUE")
    return block


def label(block: Mapping[str, Any]) -> str:
    """A controller block as a row names it: its type, and the parameters given beside the defaults."""
    name = str(block.get("type"))
    if name in PAPER_LAWS:
        return name
    extra = ", ".join(f"{k} {v:g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else f"{k} {v}"
                      for k, v in block.items() if k != "type")
    return f"{name} ({extra})" if extra else name


def compare_rows(sweep_rows: Sequence[Mapping[str, Any]], fields: Sequence[SweptField]) -> list[dict[str, Any]]:
    """compare.csv's rows from the sweep's (DIR/sweep.csv as read by el_experiment.presets.read_rows):
    controller, condition (the values of the other fields that vary, and the seed; a field of one
    value is the same in every row), the measures and each claim's measured value, threshold,
    margin and verdict."""
    others = [f.path for f in fields[1:] if len(f.values) > 1]
    out = []
    for r in sweep_rows:
        condition = {p: r[p] for p in others}
        row: dict[str, Any] = {"controller": label(r["controller"]),
                               "condition": json.dumps({**condition, "seed": r["seed"]}),
                               "repetition": r["repetition"], "diverged": r.get("diverged")}
        row.update({m: r.get(m) for m in MEASURES})
        for k in CLAIMS:
            row.update({f"claim{k}_{w}": r.get(f"claim{k}_{w}") for w in ("measured", "threshold", "margin", "pass")})
        row["wall_s"] = r.get("wall_s")
        out.append(row)
    order = {label(v): n for n, v in enumerate(fields[0].values)}
    return sorted(out, key=lambda row: (row["condition"], order.get(row["controller"], len(order)),
                                        row["repetition"]))


def write_table(rows: Sequence[Mapping[str, Any]], out: Path) -> Path:
    """DIR/compare.csv: every row, a NaN as an empty cell."""
    path = out / RESULTS
    header = list(rows[0]) if rows else ["controller", "condition"]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, header)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()})
    return path
