"""Where the sampled system's tracking floor comes from, measured: ``scripts/el study floor``.

After the transient the paper run's stacked error settles near 0.04-0.05 rad instead of zero.
Two explanations compete: the estimate's delay (each G_B hop adds a period) or the sign law's
chattering at the physics step. The study runs the scenario (in one process, the reference run)

- as it is,
- with G_B connecting every follower straight to the leader (no multi-hop delay),
- with the observer bypassed: every agent's r_hat, v_hat set to the leader's exact q0, dq0 at
  each sample time (``observer.bypass``, a diagnostic of reference runs),

each at physics steps of 0.1, 0.05 and 0.025 ms, and reports the error over the last 5 s of the
run (the window of claim 3: long after the outage, the floor alone). If halving the physics step halves the
floor while removing the delay does not, the floor is the sign law's chattering. The runs are a
sweep's (el_experiment.presets, ``floor``).
"""
from __future__ import annotations

from dataclasses import dataclass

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


def star_estimate(sc: Scenario) -> list[list[list[float]]]:
    """The scenario's ``graphs.estimate`` with every G_B,j a star from the leader to each follower,
    at the largest weight of its G_B's (a value for ``--set graphs.estimate``)."""
    weight = max((e.weight for g in sc.topology.estimate for e in g.edges), default=1.0)
    return [[[0, a.agent_id, weight] for a in sc.agents] for _ in sc.topology.estimate]
