"""Which samples the bag holds without a gap: the recorder's account of its sample streams.

In lockstep the recorder reports the step up to which it holds every sample of every stream it
tracks (each agent's state and estimate, the leader's samples), and the leader paces the run on
that report. A stream's samples come in order from one writer, but not always from step 0: a
recorder started again takes each stream from where its predecessors' files end, and a writer's
history may then begin later (a writer that died with samples nobody had taken). A sample past
a gap is kept, but the stream's account moves over it only once the gap is filled, so the report
never claims a sample the bag does not have; :meth:`RecordedStreams.gaps` says which are missing.

Free of ROS.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping

AHEAD_KEPT = 1 << 16   # samples past a gap remembered per stream (a writer's history is far less)


class RecordedStreams:
    """Per stream, the last step up to which every sample is held (-1: none yet).

    Parameters
    ----------
    streams : iterable of str
        The streams (topics) to account for.
    held : mapping of str to int, optional
        Per stream, the last step its earlier files hold (a recorder started again); the stream
        goes on from the step after it.
    """

    def __init__(self, streams: Iterable[str], held: Mapping[str, int] | None = None) -> None:
        self.last = {s: int((held or {}).get(s, -1)) for s in streams}
        self._ahead: dict[str, set[int]] = {s: set() for s in self.last}

    def __contains__(self, stream: str) -> bool:
        return stream in self.last

    def add(self, stream: str, k: int) -> bool:
        """Sample ``k`` of ``stream`` is in the bag; True when the stream's account moved."""
        last = self.last[stream]
        if k <= last:
            return False
        if k > last + 1:
            ahead = self._ahead[stream]
            if len(ahead) < AHEAD_KEPT:
                ahead.add(k)
            return False
        ahead = self._ahead[stream]
        k += 1
        while k in ahead:
            ahead.discard(k)
            k += 1
        self.last[stream] = k - 1
        return True

    @property
    def complete_to(self) -> int:
        """The last step every stream holds in full (-1: none)."""
        return min(self.last.values()) if self.last else -1

    def gaps(self) -> dict[str, tuple[int, int]]:
        """Per stream with samples past a gap: (first missing step, last missing step)."""
        return {s: (self.last[s] + 1, min(a) - 1) for s, a in self._ahead.items() if a}
