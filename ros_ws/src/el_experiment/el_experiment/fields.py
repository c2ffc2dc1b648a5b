"""One way to read the project's files (scenarios, deployments): typed reads from a parsed YAML
document, each naming the file, the field (a dotted path) and the reason when it fails."""
from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from el_core.params import RANGES


class FileError(ValueError):
    """A project file is malformed; the message is ``SOURCE: FIELD: REASON`` on one line."""

    def __init__(self, source: str, field: str, reason: str) -> None:
        super().__init__(f"{source}: {field}: {reason}")
        self.source, self.field, self.reason = source, field, reason


class Fields:
    """Typed reads from the parsed YAML of ``source``; a failure raises ``error(source, field, reason)``."""

    def __init__(self, source: str, error: type[FileError] = FileError) -> None:
        self.source, self.error = source, error

    def fail(self, field: str, reason: str) -> FileError:
        return self.error(self.source, field, reason)

    def mapping(self, value: Any, field: str, allowed: Iterable[str], required: Iterable[str] = ()) -> dict:
        """A mapping whose keys are among ``allowed`` and include ``required``."""
        allowed = set(allowed)
        if not isinstance(value, dict):
            raise self.fail(field, f"must be a mapping, got {type(value).__name__}")
        unknown = sorted(set(map(str, value)) - allowed)
        if unknown:
            raise self.fail(f"{field}.{unknown[0]}" if field else unknown[0],
                            f"unknown key (allowed: {', '.join(sorted(allowed))})")
        missing = sorted(set(required) - set(value))
        if missing:
            raise self.fail(f"{field}.{missing[0]}" if field else missing[0], "required key is missing")
        return value

    def number(self, value: Any, field: str, positive: bool = False, nonneg: bool = False) -> float:
        """A finite number (bools are not numbers), optionally positive or non-negative."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(field, f"must be a number, got {value!r}")
        x = float(value)
        if not math.isfinite(x):
            raise self.fail(field, f"must be finite, got {value!r}")
        if positive and x <= 0:
            raise self.fail(field, f"must be positive, got {value!r}")
        if nonneg and x < 0:
            raise self.fail(field, f"must not be negative, got {value!r}")
        return x

    def bounded(self, value: Any, field: str, low: float, high: float, low_open: bool = False) -> float:
        """A number in [low, high] (or (low, high]); infinite bounds allowed, NaN never."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value:
            raise self.fail(field, f"must be a number, got {value!r}")
        x = float(value)
        if x < low or (low_open and x == low):
            raise self.fail(field, f"must be {'greater than' if low_open else 'at least'} {low:g}, got {value!r}")
        if x > high:
            raise self.fail(field, f"must be at most {high:g}, got {value!r}")
        return x

    def ranged(self, value: Any, field: str, key: str) -> float:
        """A number within the shared range ``el_core.params.RANGES[key]``."""
        x = self.number(value, field)
        why = RANGES[key].reason(x)
        if why is not None:
            raise self.fail(field, why)
        return x

    def vector(self, value: Any, field: str, length: int) -> tuple[float, ...]:
        """``length`` finite numbers, one per joint."""
        if not isinstance(value, (list, tuple)):
            raise self.fail(field, f"must be a list of {length} numbers, got {value!r}")
        if len(value) != length:
            raise self.fail(field, f"must have {length} entries (one per joint), got {len(value)}")
        return tuple(self.number(v, f"{field}[{k}]") for k, v in enumerate(value))

    def ranged_vector(self, value: Any, field: str, key: str, length: int = 2) -> tuple[float, ...]:
        return tuple(self.ranged(v, f"{field}[{k}]", key) for k, v in enumerate(self.vector(value, field, length)))

    def integer(self, value: Any, field: str, minimum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(field, f"must be an integer, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.fail(field, f"must be at least {minimum}, got {value}")
        return value

    def names(self, value: Any, field: str, what: str) -> list[str]:
        """A list of strings (``what`` says what they name, for the message)."""
        if not isinstance(value, list) or not all(isinstance(n, str) for n in value):
            raise self.fail(field, f"must be a list of {what}, got {value!r}")
        return value
