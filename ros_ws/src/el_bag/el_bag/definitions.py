"""Full message definitions and type hashes from the installed interface packages (no rclpy).

rosbag2 stores, per schema, the type's .msg text followed by every type it depends on,
transitively, each after a two-line delimiter (80 '=' and 'MSG: <name>'). This module produces
the same text from the .msg files the ROS wheels install under ``<prefix>/share/<pkg>/msg/``:

- dependencies of a definition are the non-primitive field types found at the start of a line
  (``pkg/Type`` as written, or ``Type`` meaning the same package), in sorted order;
- the walk is depth first from the root; a type already written anywhere is not repeated;
- each dependency is ``"\\n" + "=" * 80 + "\\nMSG: " + name + "\\n" + its own full text``, with
  ``name`` spelled as the referencing field spells it (``std_msgs/Header``).
"""
from __future__ import annotations

import json
import os
import re
import sys
from collections.abc import Iterable
from pathlib import Path

PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                        "int32", "uint32", "int64", "uint64", "string"})
# A field's type at the start of a line, optionally with an array suffix, then whitespace.
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_NAME = re.compile(r"^([a-zA-Z][a-zA-Z0-9_]*)/(?:([a-zA-Z][a-zA-Z0-9_]*)/)?([a-zA-Z][a-zA-Z0-9_]*)$")
DELIMITER = "=" * 80


class DefinitionNotFound(LookupError):
    """No .msg file for a type in any share directory searched."""


def share_dirs() -> list[Path]:
    """Where interface packages are installed: AMENT_PREFIX_PATH entries, then this Python's prefix."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / "share" for p in prefixes]


def _split(type_name: str) -> tuple[str, str, str]:
    m = _NAME.match(type_name)
    if not m:
        raise ValueError(f"type name {type_name!r} is not 'pkg/Type' or 'pkg/msg/Type'")
    return m.group(1), m.group(2) or "msg", m.group(3)


def _msg_file(type_name: str, dirs: Iterable[Path]) -> Path:
    pkg, sub, name = _split(type_name)
    for d in dirs:
        path = d / pkg / sub / f"{name}.msg"
        if path.is_file():
            return path
    raise DefinitionNotFound(f"no {pkg}/{sub}/{name}.msg under {[str(d) for d in dirs]}")


def dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types named in one .msg text, sorted."""
    found = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in PRIMITIVES:
            continue
        found.add(t if "/" in t else f"{package}/{t}")
    return sorted(found)


def full_definition(type_name: str, dirs: list[Path] | None = None) -> str:
    """The ros2msg schema text of ``type_name`` (e.g. 'sensor_msgs/msg/JointState')."""
    dirs = dirs or share_dirs()
    # Keyed by the name as spelled, as rosbag2 does: 'std_msgs/Header' once, whoever refers to it.
    seen: set[str] = set()

    def walk(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"definition of {type_name} nests too deep")
        text = _msg_file(name, dirs).read_text(encoding="utf-8")
        out = text
        for dep in dependencies(text, _split(name)[0]):
            if dep in seen:
                continue
            seen.add(dep)
            out += f"\n{DELIMITER}\nMSG: {dep}\n" + walk(dep, depth - 1)
        return out

    return walk(type_name, 50)


def type_hash(type_name: str, dirs: list[Path] | None = None) -> str:
    """The RIHS01 type hash the interface package ships in ``<Type>.json``, or '' if there is none."""
    pkg, sub, name = _split(type_name)
    for d in dirs or share_dirs():
        path = d / pkg / sub / f"{name}.json"
        if path.is_file():
            doc = json.loads(path.read_text())
            for entry in doc.get("type_hashes", []):
                if entry.get("type_name") == f"{pkg}/{sub}/{name}":
                    return entry.get("hash_string", "")
    return ""
