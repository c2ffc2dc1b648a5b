"""Progress of long work, as tqdm draws it: a bar on a terminal, and otherwise (a log, a CI job) one
line every LINE_EVERY_S with the same text. Both show how far the work is, the elapsed time and an
estimate of the rest."""
from __future__ import annotations

import math
import os
import sys
import time
from typing import TextIO

from tqdm import tqdm

LINE_EVERY_S = 5.0


class Progress:
    """``update_to(n)`` as the work reaches ``n`` of ``total`` ``unit``; ``close()`` at the end.

    Parameters
    ----------
    what
        What is being done, the line's prefix.
    total
        How much there is to do, in ``unit`` (simulated seconds, runs, steps, figures).
    enabled
        False: nothing is drawn (``--quiet`` and library callers).
    """

    def __init__(self, what: str, total: float, unit: str, enabled: bool = True,
                 stream: TextIO | None = None) -> None:
        self.what, self.total, self.unit = what, total, unit
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and _terminal_columns(self.stream) > 0
        self.t0 = time.monotonic()
        self.n = 0.0
        self._printed = -LINE_EVERY_S
        self._bar: tqdm | None = None

    def _drawn(self) -> tqdm | None:
        """The terminal's bar, drawn with the first update (not before: what is said before the
        work starts stays above it)."""
        if self._bar is None and self.tty and self.enabled:
            self._bar = tqdm(total=self.total, desc=self.what, unit=self.unit, file=self.stream, dynamic_ncols=True,
                             leave=True, bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.4g}/{total:.4g} {unit} "
                                                    "[{elapsed}<{remaining}]")
        return self._bar

    def update_to(self, n: float) -> None:
        if not self.enabled or not math.isfinite(n):
            return
        bar = self._drawn()
        if bar is not None:
            bar.update(n - self.n)
            self.n = n
            return
        self.n = n
        now = time.monotonic() - self.t0
        if now - self._printed >= LINE_EVERY_S:
            self._printed = now
            self._line()

    def line(self) -> str:
        """The progress as one line of text: done, elapsed and the estimate of the rest."""
        elapsed = time.monotonic() - self.t0
        return tqdm.format_meter(self.n, self.total, elapsed, prefix=self.what, unit=self.unit,
                                 bar_format="{desc}: {percentage:3.0f}% {n:.4g}/{total:.4g} {unit} "
                                            "[{elapsed}<{remaining}]")

    def _line(self) -> None:
        print(self.line(), file=self.stream, flush=True)

    def advance(self, by: float = 1) -> None:
        self.update_to(self.n + by)

    def write(self, text: str) -> None:
        """A line of output that does not break the bar."""
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def close(self, complete: bool = False) -> None:
        """The last state: the bar left on the terminal, or a last line (once; again, nothing);
        ``complete``: the work is all done, whatever the last update said."""
        if not self.enabled:
            return
        if complete:
            bar = self._drawn()
            if bar is not None:
                bar.update(self.total - self.n)
            self.n = self.total
        self.enabled = False
        if self._bar is not None:
            self._bar.close()
        elif self.n > 0:
            self._line()


def _terminal_columns(stream: TextIO) -> int:
    """The width of the terminal ``stream`` is, 0 when it is none (or one of no width, where a
    bar would draw nothing)."""
    try:
        return os.get_terminal_size(stream.fileno()).columns if stream.isatty() else 0
    except (OSError, ValueError, AttributeError):
        return 0
