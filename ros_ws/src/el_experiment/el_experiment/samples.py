"""Sampled time series of a run, whatever produced them (reference run, agents' records, a bag)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Trajectories:
    """Sampled time series of a run: index k is t_k = k h.

    ``t`` [s] shape (K,); ``q``, ``dq``, ``effort``, ``r_hat``, ``v_hat`` shape (K, n, p) in
    agent-id order (column i-1 is agent i); ``q0``, ``dq0`` the leader's, shape (K, p);
    ``commanded`` (K, n, p) the mean torque the controller commanded over each period, which
    ``effort`` (the applied) equals for an agent without effort limits.
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    effort: np.ndarray
    r_hat: np.ndarray
    v_hat: np.ndarray
    q0: np.ndarray
    dq0: np.ndarray
    commanded: np.ndarray

    @classmethod
    def allocate(cls, steps: int, n: int, p: int = 2) -> Trajectories:
        """NaN-filled series for ``steps`` samples of ``n`` agents with ``p`` joints."""
        z3 = lambda: np.full((steps, n, p), np.nan)  # noqa: E731
        return cls(np.full(steps, np.nan), z3(), z3(), z3(), z3(), z3(), np.full((steps, p), np.nan),
                   np.full((steps, p), np.nan), z3())

    def store(self, row: int, t: float, samples: dict, agent_ids) -> None:
        self.t[row] = t
        for col, aid in enumerate(agent_ids):
            s = samples[aid]
            self.q[row, col], self.dq[row, col], self.effort[row, col] = s.q, s.dq, s.effort
            self.r_hat[row, col], self.v_hat[row, col] = s.r_hat, s.v_hat
            self.commanded[row, col] = s.commanded or s.effort
        self.q0[row], self.dq0[row] = samples[0].q, samples[0].dq

    def save(self, path) -> None:
        np.savez_compressed(path, **{k: getattr(self, k) for k in self.__dataclass_fields__})

    @classmethod
    def load(cls, path) -> Trajectories:
        with np.load(path) as data:
            arrays = {k: data[k] for k in cls.__dataclass_fields__ if k in data}
        arrays.setdefault("commanded", arrays["effort"])   # written before effort limits existed
        return cls(**arrays)
