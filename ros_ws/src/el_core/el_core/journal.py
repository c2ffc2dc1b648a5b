"""An agent's journal: every sample it publishes, appended to a file before it is sent, so that
an agent that dies (SIGKILL, a crash) and is started again resumes from its last sample. Free
of ROS.

Why a file and not the agent's own topics: a transient-local history lives in its writer and
dies with the process, and the DDS of these wheels has no persistence service. The file is
written with one ``write`` per sample (12 + 40 p bytes: k, then q, dq, effort, r_hat, v_hat as
float64, then the CRC-32 of those bytes; 12 + 48 p bytes for an agent with effort limits, whose
records end with the commanded torque), which the page cache keeps across the death of the
process. The last record, cut short or torn by the death, is dropped on reading; any other record
whose checksum does not hold makes the journal invalid (JournalError), so a damaged file is never
resumed from. A plugin law with a state of its own (an adaptive law's estimate) adds it to each
record, after the sample's fields. Live gain changes go to a sibling ``.gains.jsonl``, one JSON object a line.
"""
from __future__ import annotations

import collections
import json
import os
import struct
import zlib
from pathlib import Path

import numpy as np

from el_core.follower import AgentSample

SAMPLE_FIELDS = ("q", "dq", "effort", "r_hat", "v_hat")
LIMITED_FIELDS = (*SAMPLE_FIELDS, "commanded")   # an agent with effort limits
READ_BLOCK_RECORDS = 1 << 14   # records read and checked at a time when a journal is opened again


def _fields(limited: bool) -> tuple[str, ...]:
    return LIMITED_FIELDS if limited else SAMPLE_FIELDS


def _record(dof: int, limited: bool = False, law_state: int = 0) -> struct.Struct:
    """One sample of an agent with ``dof`` joints (and a law state of ``law_state`` numbers),
    without its checksum."""
    return struct.Struct(f"<q{len(_fields(limited)) * dof + law_state}d")


_CRC = struct.Struct("<I")


class JournalError(ValueError):
    """A journal that cannot be the agent's own past (not contiguous from step 0, another agent's)."""


class SampleJournal:
    """Append-only samples of agent ``agent_id`` (``dof`` joints) at ``path``.

    :attr:`past_count` is the number of samples a previous run of the process left (0 for a first
    start) and :attr:`past` the last ``keep`` of them (all when ``keep`` is None): a resumed agent
    needs only its last few, and a long run's journal would not fit in memory as objects.
    """

    def __init__(self, path: Path, agent_id: int, dof: int = 2, keep: int | None = None,
                 limited: bool = False, law_state: int = 0) -> None:
        self.path = Path(path)
        self.limited, self.law_state = limited, law_state
        self._record = _record(dof, limited, law_state)
        self.dof = dof
        self.gains_path = self.path.with_suffix(".gains.jsonl")
        self.agent_id = agent_id
        self.keep = keep
        self.past_count = 0
        self.past: list[AgentSample] = self._read()
        self.past_gain_changes: list[dict] = self._read_gains()
        # A record cut by the death of the process goes; every whole one stays, the resume point
        # too: the agent sends it once more (it may not have gone out), and :meth:`append` takes
        # only steps after the last one held, so a process that dies before it sends anything
        # loses nothing of the journal.
        self._last_k = self.past[-1].k if self.past else -1
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT, 0o644)
        os.ftruncate(self._fd, self.past_count * (self._record.size + _CRC.size))
        os.lseek(self._fd, 0, os.SEEK_END)

    def _read(self) -> list[AgentSample]:
        """Every record checked, a block at a time (a long run's journal does not fit in memory
        as one read: memory stays a block and the last ``keep`` samples)."""
        if not self.path.exists():
            return []
        fh = open(self.path, "rb")  # noqa: SIM115 - closed by the with block below, past the early return
        out: collections.deque[AgentSample] = collections.deque(maxlen=self.keep)
        body, p = self._record.size, self.dof
        size = body + _CRC.size
        with fh:
            total = os.fstat(fh.fileno()).st_size
            count = total // size
            last_k, n = -1, 0
            while n < count:
                data = fh.read(size * min(READ_BLOCK_RECORDS, count - n))
                for at in range(0, len(data), size):
                    if _CRC.unpack_from(data, at + body)[0] != zlib.crc32(data[at:at + body]):
                        if n == count - 1 and total == count * size:
                            break   # the last record, torn by the death of the process
                        raise JournalError(f"{self.path}: record {n} of {count} fails its checksum: "
                                           "the file is damaged")
                    k, *x = self._record.unpack_from(data, at)
                    # Lockstep journals hold k = 0, 1, 2, ...; a realtime agent that rejoined skips steps.
                    if k < 0 or k <= last_k or (n == 0 and k != 0):
                        raise JournalError(f"{self.path}: record {n} is step {k}: not this agent's journal of one run")
                    last_k = k
                    self.past_count += 1
                    n += 1
                    if self.keep is None or count - n <= self.keep:
                        fields = [tuple(x[j * p:(j + 1) * p]) for j in range(len(_fields(self.limited)))]
                        if self.law_state:
                            fields += [()] * (not self.limited) + [tuple(x[len(x) - self.law_state:])]
                        out.append(AgentSample(self.agent_id, k, *fields))
                else:
                    continue
                break
        return list(out)

    def _read_gains(self) -> list[dict]:
        try:
            lines = self.gains_path.read_text().splitlines()
        except FileNotFoundError:
            return []
        out = []
        for line in lines:
            try:
                out.append(json.loads(line))
            except ValueError:
                break   # the last line, cut by the death of the process
        return out

    def append(self, s: AgentSample) -> None:
        """Sample ``s``, written before it goes out; a step the journal holds already (the resume
        point, sent once more) is not written again."""
        if s.k <= self._last_k:
            return
        record = self._record.pack(s.k, *s.q, *s.dq, *s.effort, *s.r_hat, *s.v_hat,
                                   *(s.commanded if self.limited else ()), *s.law_state)
        os.write(self._fd, record + _CRC.pack(zlib.crc32(record)))
        self._last_k = s.k

    def append_gain_change(self, change: dict) -> None:
        with open(self.gains_path, "a") as fh:
            fh.write(json.dumps(change) + "\n")

    def resume_point(self) -> AgentSample | None:
        """The last sample written before, None for a first start."""
        return self.past[-1] if self.past else None

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def journal_arrays(path: Path, dof: int, limited: bool = False, law_state: int = 0) -> dict[str, np.ndarray]:
    """Every sample of a journal its agent has finished writing, as arrays: ``k`` (n,) and
    ``q``, ``dq``, ``effort``, ``r_hat``, ``v_hat`` (and ``commanded`` when ``limited``) (n, dof),
    as the agent's DIR/samples npz holds them (a law's state is left out). Read at once with
    numpy, not record by record (a long run has millions)."""
    names = _fields(limited)
    fields = [("k", "<i8"), ("x", "<f8", (len(names) * dof,)), ("law", "<f8", (law_state,)), ("crc", "<u4")]
    records = np.fromfile(path, dtype=np.dtype(fields, align=False))
    x = records["x"].reshape(-1, len(names), dof)
    return {"k": records["k"].astype(np.int64),
            **{name: np.ascontiguousarray(x[:, j, :]) for j, name in enumerate(names)}}


_STEP = struct.Struct("<q")


class StepLog:
    """The steps a node published, in order: one int64 appended before each new step goes out.

    The leader's journal: its samples are a formula of their step, so the steps are all a
    started-again leader needs to send its dead writer's history again, and to count what it
    published (a realtime leader skips the ticks it missed, so the count is not the last step).

    :attr:`past_count` is the number of steps an earlier process left and :attr:`past` the last
    ``keep`` of them, in order; only the file's tail is read. A write cut by the death of the
    process (less than 8 bytes) is dropped.

    Parameters
    ----------
    path : Path
        The file; created if missing.
    keep : int
        How many of the last steps :attr:`past` holds.

    Raises
    ------
    JournalError
        The tail does not rise step by step from 0 or more (not one node's log of one run).
    """

    def __init__(self, path: Path, keep: int) -> None:
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        size = os.fstat(self._fd).st_size
        self.past_count = size // _STEP.size
        os.ftruncate(self._fd, self.past_count * _STEP.size)
        n = min(max(keep, 0), self.past_count)
        data = os.pread(self._fd, n * _STEP.size, (self.past_count - n) * _STEP.size)
        self.past = [k for (k,) in _STEP.iter_unpack(data)]
        if any(b <= a for a, b in zip(self.past, self.past[1:])) or (self.past and self.past[0] < 0):
            os.close(self._fd)
            raise JournalError(f"{self.path}: its steps do not rise from 0: not one node's log of one run")
        os.lseek(self._fd, 0, os.SEEK_END)

    @property
    def last(self) -> int | None:
        """The last step an earlier process logged, None for a first start."""
        return self.past[-1] if self.past else None

    def append(self, k: int) -> None:
        os.write(self._fd, _STEP.pack(k))

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
