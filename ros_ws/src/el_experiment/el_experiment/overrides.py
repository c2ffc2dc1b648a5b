"""``--set PATH=VALUE``: a scenario field changed from the command line, by its dotted path
(``controller.beta``, ``agents[3].model.payload.mass_kg``, ``delay.steps``, ``plant.engine``).

The value is read as YAML (``1.5``, ``[0.1, 0.2]``, ``null``, ``mujoco``); the scenario loader
then checks the changed scenario as it checks a file, with its one-line errors. A path may end
in a key the mapping does not have yet (the loader says whether it may be there), and may pass
through mappings that do not exist yet; a list index must exist.
"""
from __future__ import annotations

import copy
import re
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from el_experiment.scenario import Scenario, ScenarioError, parse_scenario, read_scenario_data
from el_experiment.yamlfile import yaml_value

_STEP = re.compile(r"\.?([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")
MAX_SETS = 64


def parse_path(path: str) -> list[str | int]:
    """``a.b[2].c`` as ["a", "b", 2, "c"]; ValueError naming what is wrong."""
    steps: list[str | int] = []
    at = 0
    while at < len(path):
        m = _STEP.match(path, at)
        if m is None or (at == 0 and path.startswith(".")) or (m.group(1) and at > 0 and path[at] != "."):
            raise ValueError(f"{path!r} is not a field path (names joined by '.', list entries as [i])")
        steps.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        at = m.end()
    if not steps or not isinstance(steps[0], str):
        raise ValueError(f"{path!r} is not a field path (it starts with a name)")
    return steps


def _assign(data: dict, steps: list[str | int], value: Any, path: str) -> None:
    node: Any = data
    for k, step in enumerate(steps[:-1]):
        where = _shown(steps[:k + 1])
        if isinstance(step, int):
            if not isinstance(node, list) or step >= len(node):
                size = f"a list of {len(node)}" if isinstance(node, list) else "not a list"
                raise ValueError(f"{where}: no entry {step} ({_shown(steps[:k]) or 'it'} is {size})")
            node = node[step]
            continue
        if not isinstance(node, dict):
            raise ValueError(f"{where}: {_shown(steps[:k])} is not a mapping")
        nxt = steps[k + 1]
        node = node.setdefault(step, [] if isinstance(nxt, int) else {})
    last = steps[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise ValueError(f"{path}: no entry {last} in {_shown(steps[:-1])}")
        node[last] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ValueError(f"{path}: {_shown(steps[:-1])} is not a mapping")


def _shown(steps: Sequence[str | int]) -> str:
    out = ""
    for s in steps:
        out += f"[{s}]" if isinstance(s, int) else (f".{s}" if out else s)
    return out


def apply_sets(data: Any, sets: Sequence[str], source: str) -> dict:
    """A copy of the scenario mapping ``data`` with every ``PATH=VALUE`` of ``sets`` applied, in
    order; ScenarioError (field ``--set PATH``) for a malformed one."""
    if not isinstance(data, dict):
        raise ScenarioError(source, "(file)", "is not a mapping of scenario keys")
    if len(sets) > MAX_SETS:
        raise ScenarioError(source, "--set", f"{len(sets)} of them; at most {MAX_SETS}")
    out = copy.deepcopy(data)
    for item in sets:
        path, eq, text = item.partition("=")
        path = path.strip()
        field = f"--set {path or item}"
        if not eq or not path:
            raise ScenarioError(source, field, f"{item!r} is not PATH=VALUE")
        try:
            value = yaml_value(text) if text.strip() else None
        except yaml.YAMLError as exc:
            raise ScenarioError(source, field, f"{text!r} is not a YAML value: {str(exc).splitlines()[0]}") from None
        try:
            _assign(out, parse_path(path), value, path)
        except ValueError as exc:
            raise ScenarioError(source, field, str(exc)) from None
    return out


def load_scenario_with(path: str | Path, sets: Sequence[str] = ()) -> Scenario:
    """:func:`el_experiment.scenario.load_scenario` with ``sets`` applied before the checks."""
    path = Path(path)
    data = read_scenario_data(path)
    if not sets:
        return parse_scenario(data, str(path), default_name=path.stem)
    sc = parse_scenario(apply_sets(data, sets, str(path)), str(path), default_name=path.stem)
    return replace(sc, overrides=tuple(sets))
