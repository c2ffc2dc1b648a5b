"""Certify, then confirm: ``scripts/el study gains`` sweeps each gain across the boundary that
``scripts/el gains`` certifies, the other gains held at the scenario's values, and runs the
reference for each value.

The boundary of a gain is the value above which its own conditions hold:

- beta: eq:cond_beta over every G_A,j;
- mu: mu_4* of eq:cond_V_PD over every G_A,j;
- eta: the smallest eta at which phi > 0, eq:cond_mu_VdotA_ND and the Corollary hold with the
  scenario's mu and beta (:func:`el_experiment.gain_synthesis.eta_boundary`); none when no eta does;
- omega2: the leader's largest joint acceleration (eq:observer_vel);
- omega1: 0 (eq:observer_pos needs only omega1 > 0), so its sweep never crosses a boundary.

Each run reports the tail error (claim 3's window), the observers' error there, the outage ball
(claim 2) and which claims hold. The runs are a sweep's (el_experiment.presets, ``gains``).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

from el_experiment.gain_design import GainDesignError, Gains
from el_experiment.gain_synthesis import eta_boundary
from el_experiment.gains import analyse_scenario, physics_step_for, scenario_theory
from el_experiment.scenario import Scenario

GAINS = ("beta", "eta", "mu", "omega1", "omega2")
FACTORS = (0.25, 0.5, 0.8, 1.25, 2.0)
"""Multiples of a gain's boundary the study runs (beside the scenario's own value)."""
OMEGA1_FACTORS = (0.25, 0.5, 1.0, 2.0, 4.0)
"""omega1 has no boundary above 0: multiples of the scenario's value instead."""


class StudyError(ValueError):
    """A gain the study does not know, or a scenario it cannot sweep."""


@dataclass(frozen=True)
class GainRow:
    """One reference run: ``gain`` set to ``value``, the others the scenario's.

    ``boundary``: the certified boundary of that gain (NaN: none exists); ``certified``: value
    above it. Errors [rad]: ``tail_err_q`` the largest stacked ||q - q0|| over the last 5 s,
    ``tail_err_rhat`` the observers' ||r_hat - q0|| there, ``outage_ball`` the largest ||q - q0||
    while G_B is empty. ``claims``: claim id -> holds (None: the run does not cover it)."""

    gain: str
    value: float
    boundary: float
    certified: bool
    tail_err_q: float
    tail_err_rhat: float
    outage_ball: float
    claims: dict = field(default_factory=dict)
    wall_s: float = 0.0
    physics_step_s: float = 0.0
    diverged: bool = False


def boundaries(sc: Scenario) -> dict[str, float]:
    """Each gain's certified boundary for the scenario (NaN where none exists)."""
    th = scenario_theory(sc)
    an, _ = analyse_scenario(sc, theory=th)
    need = {key: max(c.required for c in an.conditions if c.key == key) for key in ("beta", "mu4", "omega2")}
    c, o = sc.controller, sc.observer
    try:
        eta = eta_boundary(th.bounds, th.graphs, th.options, c.mu, c.beta, o.omega2, o.omega1)
    except GainDesignError:
        eta = math.nan
    return {"beta": need["beta"], "mu": need["mu4"], "eta": eta, "omega1": 0.0, "omega2": need["omega2"]}


def with_gain(sc: Scenario, gain: str, value: float) -> Scenario:
    """The scenario with one gain changed (its name says which)."""
    c, o = sc.controller, sc.observer
    if gain in ("beta", "eta", "mu"):
        c = replace(c, **{gain: value})
    elif gain in ("omega1", "omega2"):
        o = replace(o, **{gain: value})
    else:
        raise StudyError(f"unknown gain {gain!r}; the study knows {', '.join(GAINS)}")
    return replace(sc, controller=c, observer=o, name=f"{sc.name} {gain} = {value:g}")


def sweep_values(sc: Scenario, gain: str, boundary: float) -> list[float]:
    """The values of one gain's sweep: multiples of its boundary and the scenario's own value."""
    current = getattr(sc.controller if gain in ("beta", "eta", "mu") else sc.observer, gain)
    if gain == "omega1" or not math.isfinite(boundary) or boundary <= 0:
        values = [current * f for f in OMEGA1_FACTORS]
    else:
        values = [float(f"{boundary * f:.3g}") for f in FACTORS]
        if gain == "eta":
            values = [max(v, 1.0) for v in values]
    return sorted(set(values) | {current})


def resolving_step(sc: Scenario, gain: str, values: Sequence[float]) -> float:
    """The physics step [s] that resolves the damping of every value of a sweep as finely as the
    paper's run does (el_experiment.gains.physics_step_for): a larger eta or mu stiffens the loop,
    and at the scenario's step the explicit integrator would diverge for reasons that are the
    integrator's, not the theory's. One step for the whole sweep, so that its values compare."""
    steps = []
    for v in values:
        run_sc = with_gain(sc, gain, v)
        c, o = run_sc.controller, run_sc.observer
        steps.append(physics_step_for(run_sc, Gains(c.mu, c.eta, c.beta, o.omega2, o.omega1)))
    return min(steps)
