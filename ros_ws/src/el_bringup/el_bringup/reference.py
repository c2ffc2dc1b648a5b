"""The reference run: the whole network in one process, with the same functions and the same
sampling semantics as the distributed system (see :mod:`el_agent.follower`)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from el_agent.follower import FollowerCore, gather_held_inputs, leader_sample
from el_bringup.scenario import Scenario


def make_follower(scenario: Scenario, agent_id: int) -> FollowerCore:
    """The :class:`FollowerCore` of one agent of the scenario, in its initial state."""
    spec = scenario.agent(agent_id)
    return FollowerCore(agent_id, spec.arm, spec.disturbance, spec.q0, spec.dq0, spec.r_hat0, spec.v_hat0,
                        scenario.controller, scenario.observer, scenario.period_s, scenario.substeps)


@dataclass
class Trajectories:
    """Sampled time series of a run: index k is t_k = k h.

    ``t`` [s] shape (K,); ``q``, ``dq``, ``effort``, ``r_hat``, ``v_hat`` shape (K, n, 2) in
    agent-id order (column i-1 is agent i); ``q0``, ``dq0`` the leader's, shape (K, 2).
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    effort: np.ndarray
    r_hat: np.ndarray
    v_hat: np.ndarray
    q0: np.ndarray
    dq0: np.ndarray

    @classmethod
    def allocate(cls, steps: int, n: int) -> "Trajectories":
        z3 = lambda: np.full((steps, n, 2), np.nan)  # noqa: E731
        return cls(np.full(steps, np.nan), z3(), z3(), z3(), z3(), z3(), np.full((steps, 2), np.nan),
                   np.full((steps, 2), np.nan))

    def store(self, row: int, t: float, samples: dict, agent_ids) -> None:
        self.t[row] = t
        for col, aid in enumerate(agent_ids):
            s = samples[aid]
            self.q[row, col], self.dq[row, col], self.effort[row, col] = s.q, s.dq, s.effort
            self.r_hat[row, col], self.v_hat[row, col] = s.r_hat, s.v_hat
        self.q0[row], self.dq0[row] = samples[0].q, samples[0].dq

    def save(self, path) -> None:
        np.savez_compressed(path, **{k: getattr(self, k) for k in self.__dataclass_fields__})

    @classmethod
    def load(cls, path) -> "Trajectories":
        with np.load(path) as data:
            return cls(**{k: data[k] for k in cls.__dataclass_fields__})


def run_reference(scenario: Scenario, progress: Optional[Callable[[int, int], None]] = None) -> Trajectories:
    """Run the scenario in one process; returns samples k = 0..K (t_K = duration)."""
    ids = scenario.agent_ids
    cores = [make_follower(scenario, aid) for aid in ids]
    steps = scenario.n_steps
    traj = Trajectories.allocate(steps + 1, len(ids))
    topo, leader, h, mu = scenario.topology, scenario.leader, scenario.period_s, scenario.controller.mu
    for k in range(steps + 1):
        t = k * h
        samples = {core.agent_id: core.sample() for core in cores}
        samples[0] = leader_sample(k, leader.position(t), leader.velocity(t))
        traj.store(k, t, samples, ids)
        if k == steps:
            break
        t_ns = k * scenario.period_ns
        sensing, estimate = topo.sensing_edges(t_ns), topo.estimate_edges(t_ns)
        for core in cores:
            core.step(gather_held_inputs(core.agent_id, sensing, estimate, samples, mu))
        if progress is not None and k % 1000 == 0:
            progress(k, steps)
    return traj
