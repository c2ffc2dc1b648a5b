"""Delay between agents, and its compensation, free of ROS.

The paper assumes a neighbour's data are current. A network delays them: the sample of step k
reaches its receivers d periods late. In lockstep and in the reference run the delay is
emulated exactly, as a whole number of steps: at its step k an agent uses every received sample
(its neighbours' and the leader's) of step max(k - d, 0), so the run stays deterministic and a
distributed run equals the reference run with the same delay. In realtime the delay is the
links' own (a deployment's or netsweep's impairments).

Compensation, off by default: a received sample stamped t_j is extrapolated to the receiver's
time t with its own velocity, q_j + (t - t_j) dq_j and r_hat_j + (t - t_j) v_hat_j, the
velocities kept as they are.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from el_core.follower import AgentSample


class DelayError(ValueError):
    """A delay that is not a whole, non-negative number of steps."""


@dataclass(frozen=True)
class LinkDelay:
    """``steps`` [periods] of every received sample; ``compensate`` extrapolates each to the
    receiver's time (:func:`extrapolated`)."""

    steps: int = 0
    compensate: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 0:
            raise DelayError(f"a delay is a whole number of steps >= 0, got {self.steps!r}")

    def data_step(self, k: int) -> int:
        """The step whose samples an agent uses at its step k."""
        return max(k - self.steps, 0)


NO_DELAY = LinkDelay()


@dataclass(frozen=True)
class LinkLoss:
    """Loss emulated in the reference run: the sample of step k >= 1 that sender j sends to
    receiver i is lost with probability ``percent`` / 100, drawn by a generator seeded with
    (``seed``, i, j), and i holds j's last sample it received, as a lossy link leaves it. Step 0
    always arrives. The same seed loses the same samples in every run."""

    percent: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.percent, bool) or not (isinstance(self.percent, (int, float)) and math.isfinite(self.percent)
                                                  and 0.0 <= self.percent < 100.0):
            raise DelayError(f"a loss is a percentage in [0, 100), got {self.percent!r}")

    def lost(self, receiver: int, sender: int, steps: int) -> np.ndarray:
        """Which of steps 0 .. ``steps`` of the link sender -> receiver are lost, shape (steps + 1,)."""
        draws = np.random.default_rng([self.seed, receiver, sender]).random(steps + 1) < self.percent / 100.0
        draws[0] = False
        return draws


NO_LOSS = LinkLoss()


class LossyReceivers:
    """What each receiver holds of its senders' samples under a :class:`LinkLoss`: the sample of
    the step it uses where that one arrived, else the last one that did (extrapolated to its
    time by its own age when the delay is compensated)."""

    def __init__(self, loss: LinkLoss, steps: int) -> None:
        self.loss, self.steps = loss, steps
        self._lost: dict[tuple[int, int], np.ndarray] = {}
        self._kept: dict[tuple[int, int], AgentSample] = {}

    def used(self, receiver: int, samples: dict[int, AgentSample], k: int, period_s: float, delay: LinkDelay
             ) -> dict[int, AgentSample]:
        """Receiver's samples at its step k of ``samples`` (those of step delay.data_step(k))."""
        out = {}
        for j, s in samples.items():
            link = (receiver, j)
            if link not in self._lost:
                self._lost[link] = self.loss.lost(receiver, j, self.steps)
            if j == receiver or not self._lost[link][s.k] or link not in self._kept:
                self._kept[link] = s
            held = self._kept[link]
            out[j] = extrapolated(held, (k - held.k) * period_s) if delay.compensate else held
        return out


def extrapolated(sample: AgentSample, lag_s: float, estimate_lag_s: float | None = None) -> AgentSample:
    """``sample`` carried forward with its own velocities, positions only: q by ``lag_s`` [s],
    r_hat by ``estimate_lag_s`` (the same lag when None; in realtime the state and the estimate
    of a neighbour can come from different steps)."""
    est_lag = lag_s if estimate_lag_s is None else estimate_lag_s
    if lag_s == 0.0 and est_lag == 0.0:
        return sample
    return replace(sample, q=tuple(x + lag_s * v for x, v in zip(sample.q, sample.dq)),
                   r_hat=tuple(x + est_lag * v for x, v in zip(sample.r_hat, sample.v_hat)))


def received(samples: dict[int, AgentSample], lag_steps: int, period_s: float, delay: LinkDelay
             ) -> dict[int, AgentSample]:
    """What a receiver uses of ``samples`` sent ``lag_steps`` periods ago: as they are, or
    extrapolated to its time when the delay is compensated."""
    if not delay.compensate or lag_steps == 0:
        return samples
    lag = lag_steps * period_s
    return {j: extrapolated(s, lag) for j, s in samples.items()}
