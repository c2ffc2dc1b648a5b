"""Where the sampled system's tracking floor comes from, measured: ``scripts/el study floor``.

After the transient the paper run's stacked error settles near 0.04-0.05 rad instead of zero.
Two explanations compete: the estimate's delay (each G_B hop adds a period) or the sign law's
chattering at the physics step. The study runs the scenario (in one process, the reference run)

- as it is,
- with G_B connecting every follower straight to the leader (no multi-hop delay),
- with the observer bypassed: every agent's r_hat, v_hat set to the leader's exact q0, dq0 at
  each sample time (a diagnostic variant only this study uses),

each at physics steps of 0.1, 0.05 and 0.025 ms, and reports the error over the last 5 s of the
run (the window of claim 3: long after the outage, the floor alone). If halving the physics step halves the
floor while removing the delay does not, the floor is the sign law's chattering.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from el_core.follower import gather_held_inputs, leader_sample
from el_core.graphs import Digraph, Edge, TopologySchedule
from el_experiment.metrics import CLAIM3_WINDOW_S, stacked_errors
from el_experiment.reference import make_follower, run_reference
from el_experiment.samples import Trajectories
from el_experiment.scenario import Scenario

PHYSICS_STEPS_S = (1e-4, 5e-5, 2.5e-5)
VARIANTS = ("as is", "G_B straight from the leader", "observer bypassed (exact leader state)")


@dataclass(frozen=True)
class FloorRow:
    """One run of the study: variant, physics step [s], RMS and max of the stacked err_q [rad]
    over the last 5 s of the run (all of it when shorter), and its wall time [s]."""

    variant: str
    physics_step_s: float
    rms_err_q: float
    max_err_q: float
    wall_s: float


def _star_estimate(sc: Scenario) -> Scenario:
    topo = sc.topology
    weight = max((e.weight for g in topo.estimate for e in g.edges), default=1.0)
    star = Digraph(len(sc.agents), tuple(Edge(0, a.agent_id, weight) for a in sc.agents))
    return replace(sc, topology=TopologySchedule(topo.sensing, tuple(star for _ in topo.estimate), topo.period_ns,
                                                 topo.order, topo.start_ns, topo.outages))


def with_physics_step(sc: Scenario, step_s: float) -> Scenario:
    """The scenario with physics step ``step_s`` [s] (it must divide the communication period)."""
    substeps = round(sc.period_s / step_s)
    if substeps < 1 or abs(substeps * step_s - sc.period_s) > 1e-12:
        raise ValueError(f"physics step {step_s} s does not divide the period {sc.period_s} s")
    return replace(sc, substeps=substeps)


def tail_err_q(traj: Trajectories, sc: Scenario) -> np.ndarray:
    """The stacked err_q [rad] over the last CLAIM3_WINDOW_S of the run (all of it when shorter)."""
    err = stacked_errors(traj)["err_q"]
    start = max(0.0, sc.duration_s - CLAIM3_WINDOW_S)
    return err[(traj.t >= start - 1e-9) & (traj.t < sc.duration_s - 1e-9)]


def run_bypassed(sc: Scenario) -> Trajectories:
    """The reference run with every agent's estimate replaced by the leader's exact state at
    each sample time (the observer bypassed)."""
    ids = sc.agent_ids
    cores = [make_follower(sc, aid) for aid in ids]
    traj = Trajectories.allocate(sc.n_steps + 1, len(ids), sc.agents[0].model.dof)
    for k in range(sc.n_steps + 1):
        t = k * sc.period_s
        q0, dq0 = sc.leader.position(t), sc.leader.velocity(t)
        for core in cores:
            core.set_estimate(q0, dq0)
        samples = {core.agent_id: core.sample() for core in cores}
        samples[0] = leader_sample(k, q0, dq0)
        traj.store(k, t, samples, ids)
        if k == sc.n_steps:
            break
        t_ns = k * sc.period_ns
        sensing, estimate = sc.topology.sensing_edges(t_ns), sc.topology.estimate_edges(t_ns)
        for core in cores:
            core.step(gather_held_inputs(core.agent_id, sensing, estimate, samples, sc.controller.mu, len(core.q)))
    return traj


def floor_study(sc: Scenario, steps: Sequence[float] = PHYSICS_STEPS_S,
                progress: Callable[[FloorRow], None] | None = None) -> list[FloorRow]:
    """Every variant at every physics step; the error measured over the last CLAIM3_WINDOW_S."""
    rows = []
    for variant in VARIANTS:
        for step in steps:
            run_sc = with_physics_step(_star_estimate(sc) if variant == VARIANTS[1] else sc, step)
            t0 = time.perf_counter()
            traj = run_bypassed(run_sc) if variant == VARIANTS[2] else run_reference(run_sc)
            wall = time.perf_counter() - t0
            tail = tail_err_q(traj, sc)
            row = FloorRow(variant, step, float(np.sqrt(np.mean(tail ** 2))), float(np.max(tail)), wall)
            rows.append(row)
            if progress is not None:
                progress(row)
    return rows
