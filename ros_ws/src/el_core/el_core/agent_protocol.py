"""The agent node's protocol state, free of ROS: when it may send its first sample, what it holds
before the run's epoch is known, which drawings wait for the leader's pose, and when a step that
does not come makes it subscribe again or say what it waits for.

The node (el_agent.agent_node) feeds these objects what it sees (matched endpoints, messages,
the wall clock) and does what they return; every decision is here, and tested without DDS.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")
S = TypeVar("S")   # an agent's sample (el_core.follower.AgentSample): anything with a step ``k``


@dataclass(frozen=True)
class StartState:
    """What decides an agent's start, as the node sees it now.

    Parameters
    ----------
    mode
        ``"lockstep"`` or ``"realtime"``.
    steps
        The run's steps.
    period_ns
        The communication period [ns].
    resumed_from
        The step an agent started again resumes from (its journal's last sample), else None.
    epoch_ns
        Realtime: the wall-clock time of t = 0 [ns] once known, else 0 or less.
    """

    mode: str
    steps: int
    period_ns: int
    resumed_from: int | None
    epoch_ns: int

    def rejoined_after_the_end(self, wall_ns: int) -> bool:
        """Started again with nothing left to step: its journal holds the last step (a repair
        after the end), or, in realtime, the run's time is over at ``wall_ns``. What it sends
        again in realtime is stamped on the wall clock, so there the epoch comes first."""
        if self.resumed_from is None:
            return False
        if self.mode == "lockstep":
            return self.resumed_from >= self.steps
        return self.epoch_ns > 0 and (self.resumed_from >= self.steps
                                      or wall_ns > self.epoch_ns + self.steps * self.period_ns)

    def rejoined_after_epoch(self) -> bool:
        """A realtime agent started again once the run's epoch was set."""
        return self.resumed_from is not None and self.mode == "realtime" and self.epoch_ns > 0

    def state_readers(self, expected: int) -> int:
        """The readers of its state to wait for before its first sample, of ``expected`` at a
        fresh start: one started again after /el/start no longer has the leader's, which reads
        only sample 0 of each agent, for the start barrier."""
        return expected - (1 if self.rejoined_after_epoch() else 0)

    def may_start(self, wall_ns: int, topology_seen: bool, endpoints_matched: Callable[[], bool]) -> bool:
        """Whether the first sample may go: every endpoint it needs is there, so that nothing it
        sends is lost. Started again with nothing left to step it needs none: the others have
        left, and its finish waits for the recorder to read what it sends again."""
        if self.rejoined_after_the_end(wall_ns):
            return True
        if not topology_seen:
            return False   # the first topology says which neighbours to subscribe to
        if self.resumed_from is not None and self.mode == "realtime" and self.epoch_ns <= 0:
            return False   # what it sends again is stamped on the wall clock: /el/start first
        return endpoints_matched()


class EarlyMessages(Generic[T]):
    """Messages stamped on the wall clock that came before this agent knew the run's epoch (a
    peer had /el/start first): held, at most ``capacity``, and handed on once it is known."""

    def __init__(self, capacity: int = 1024) -> None:
        self.capacity = capacity
        self._held: list[T] = []

    def __len__(self) -> int:
        return len(self._held)

    def hold(self, message: T) -> bool:
        """Keep ``message`` for later; False (and not kept) when the buffer is full."""
        if len(self._held) >= self.capacity:
            return False
        self._held.append(message)
        return True

    def release(self) -> list[T]:
        """Everything held, in arrival order; the buffer is then empty."""
        held, self._held = self._held, []
        return held


LeaderPose = tuple[tuple[float, ...], tuple[float, ...]]   # the leader's (q, dq) of one step


@dataclass
class MarkerQueue(Generic[S]):
    """The drawings (arm markers and tracking errors) of every ``every``-th sample, each waiting
    for the leader's pose of its step, which may come after the agent's own sample.

    A drawing goes out once the leader's pose of its step is in; one that has waited while more
    than ``wait`` others queued behind it (realtime, the leader's sample lost) goes without it.
    """

    every: int                      # a drawing every this many samples; 0: none
    wait: int = 4                   # drawings that may queue before one goes without the leader
    leader_max: int = 64            # leader poses kept for drawings not yet due
    published: int = 0              # drawings sent
    pending: dict[int, S] = field(default_factory=dict)
    leader: dict[int, LeaderPose] = field(default_factory=dict)

    def draws(self, k: int) -> bool:
        return bool(self.every) and k % self.every == 0

    def resume(self, resumed_from: int, resend: int, past: dict[int, S]) -> None:
        """An agent started again at ``resumed_from`` sends its last ``resend`` samples again:
        their drawings are drawn again too (the recorder drops repeats), from ``past`` (the
        journal's samples by step); those before count as sent."""
        if not self.every:
            return
        redo = [k for k in range(0, resumed_from, self.every) if k >= resumed_from - resend]
        self.published = len(range(0, resumed_from, self.every)) - len(redo)
        self.pending = {k: past[k] for k in redo if k in past}
        self.wait = max(self.wait, len(self.pending) + 1)

    def add_sample(self, k: int, sample: S) -> None:
        if self.draws(k):
            self.pending[k] = sample

    def add_leader(self, k: int, pose: LeaderPose, next_step: int) -> bool:
        """The leader's pose of step ``k``; kept (True) only when a drawing wants it: a pending
        one, or one of a step not yet taken (``next_step`` on), while fewer than leader_max wait."""
        if not self.draws(k) or len(self.leader) >= self.leader_max or not (k in self.pending or k >= next_step):
            return False
        self.leader[k] = pose
        return True

    def due(self) -> list[tuple[int, S, LeaderPose | None]]:
        """The drawings to send now, in step order: (k, sample, the leader's pose or None)."""
        out = []
        for k in sorted(self.pending):
            pose = self.leader.pop(k, None)
            if pose is None and len(self.pending) <= self.wait:
                break
            out.append((k, self.pending.pop(k), pose))
        self.published += len(out)
        return out


@dataclass
class StallWatch:
    """A step that does not come: after ``resubscribe_after_s`` without one the streams it waits
    for are subscribed to again (once per that interval), and every ``report_every_s`` the log
    says what it waits for. A new step starts the count again.

    Parameters
    ----------
    resubscribe_after_s, report_every_s
        The two intervals [s].
    """

    resubscribe_after_s: float
    report_every_s: float
    step: int = -1
    since_s: float = 0.0
    resubscribed_at: float = 0.0    # seconds into the stall of the last resubscription
    reported_at: float = 0.0        # ... and of the last report

    def poll(self, step: int, now_s: float, reason_known: bool = True) -> tuple[bool, float | None]:
        """(subscribe again now, the stall's length [s] to report now or None), at monotonic
        ``now_s`` [s]; a stall is reported only while ``reason_known`` (what it waits for)."""
        if step != self.step:
            self.step, self.since_s, self.resubscribed_at, self.reported_at = step, now_s, 0.0, 0.0
            return False, None
        waited = now_s - self.since_s
        again = waited - self.resubscribed_at >= self.resubscribe_after_s
        if again:
            self.resubscribed_at = waited
        report = reason_known and waited - self.reported_at >= self.report_every_s
        if report:
            self.reported_at = waited
        return again, waited if report else None
