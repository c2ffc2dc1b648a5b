"""Reading the project's YAML files (scenarios, deployments) with bounded time and memory.

Refused before any object is built: a file over its size limit, a file that is not UTF-8 text,
an alias (a YAML alias can repeat a subtree exponentially: 2 kB took 5.5 GB), nesting deeper than
MAX_YAML_DEPTH. Numbers follow YAML 1.2, so 1e-4 is a float. Each refusal is one line, built by
the caller's ``fail(reason)`` so that it names the caller's file.
"""
from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

MAX_YAML_DEPTH = 32
Fail = Callable[[str], ValueError]


_SafeLoader = yaml.CSafeLoader if yaml.__with_libyaml__ else yaml.SafeLoader


# The base is chosen at import: libyaml's C loader where PyYAML was built with it.
class _Yaml12Loader(_SafeLoader):  # type: ignore[valid-type, misc]
    """PyYAML's safe loader with YAML 1.2 numbers: 1e-4 and 1.0e9 are floats (YAML 1.1 wants a
    dot and a signed exponent, so users' ordinary numbers came back as strings)."""


_Yaml12Loader.yaml_implicit_resolvers = {
    key: [(tag, rx) for tag, rx in resolvers if tag != "tag:yaml.org,2002:float"]
    for key, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_Yaml12Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?
                |[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))
# Integers keep their resolver; a plain 12 must stay an int, so the float pattern is tried after it.


def yaml_value(text: str) -> Any:
    """One value written on a command line (``--set PATH=VALUE``), read as the files are: YAML 1.2
    numbers, no aliases in a value this short to matter. Raises yaml.YAMLError."""
    return yaml.load(text, Loader=_Yaml12Loader)


def _one_line(exc: yaml.YAMLError) -> str:
    mark = getattr(exc, "problem_mark", None)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    return f"{getattr(exc, 'problem', None) or exc}{where}".replace("\n", " ")


def read_text(path: Path, max_bytes: int, fail: Fail) -> str:
    """The file's text, read no further than ``max_bytes`` + 1 bytes."""
    try:
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise fail(f"cannot be read: {exc.strerror or exc}") from None
    if len(raw) > max_bytes:
        raise fail(f"is larger than {max_bytes} bytes; it should be a short text file")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise fail(f"is not UTF-8 text (byte {exc.start} is 0x{raw[exc.start]:02x})") from None


def parse_yaml(text: str, max_chars: int, fail: Fail) -> Any:
    """The YAML document in ``text``, refused (``fail``) when too long, aliased or too deep."""
    if len(text) > max_chars:
        raise fail(f"is {len(text)} characters long; the limit is {max_chars}")
    if "\0" in text:
        raise fail("contains a NUL character: not a text file")
    try:
        depth = 0
        for event in yaml.parse(text, Loader=_Yaml12Loader):
            if isinstance(event, yaml.AliasEvent):
                raise fail(f"uses the YAML alias *{event.anchor}; the project's files allow no anchors or aliases")
            if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
                depth += 1
                if depth > MAX_YAML_DEPTH:
                    raise fail(f"nests deeper than {MAX_YAML_DEPTH} levels")
            elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
                depth -= 1
        return yaml.load(text, Loader=_Yaml12Loader)
    except yaml.YAMLError as exc:
        raise fail(f"is not valid YAML: {_one_line(exc)}") from None
