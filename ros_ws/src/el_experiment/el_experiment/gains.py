"""scripts/el gains: the paper's gain conditions for a scenario, and gains designed by them.

The mathematics is :mod:`el_experiment.gain_design`; this module turns a scenario into its bounds
(arms, disturbances, leader trajectory, initial conditions), prints the table or JSON, and writes
the designed scenario copy.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from el_core.params import NS_PER_S
from el_experiment.gain_design import (
    Analysis,
    DesignOptions,
    Gains,
    GraphQuantities,
    NetworkBounds,
    analyse,
    graph_quantities,
)
from el_experiment.gain_synthesis import design
from el_experiment.scenario import Scenario, ScenarioError


def scenario_bounds(sc: Scenario) -> tuple[NetworkBounds, dict]:
    """The constants of the paper for a scenario, and where each came from (for the report).

    k_m, k_M, k_C: extremes over every agent's model (``EulerLagrangeModel.bounds``: closed form
    for the two-link arm, a stated search for a URDF); k_g, k_zeta: stacked, sqrt(sum_i k_i^2)
    (see gain_design's docstring), the plant's friction counted in k_zeta;
    k_p, k_q: ``SumOfSinusoids.bounds`` over the run; k_a, k_b: the scenario's ``theory`` block
    if it gives them, else sqrt(n) max_i ||q_i(0) - q_0(0)|| and likewise for velocities.
    """
    n = len(sc.agents)
    models = [a.model.bounds() for a in sc.agents]
    k_g_each = [m.k_g for m in models]
    k_zeta_each = [a.disturbance.bound() + a.model.friction_bound() for a in sc.agents]
    k_p, k_q = sc.leader.bounds(n, sc.duration_s)
    q00 = np.asarray(sc.leader.position(0.0))
    dq00 = np.asarray(sc.leader.velocity(0.0))
    theory = sc.raw.get("theory") or {}
    root_n = math.sqrt(n)
    k_a_ic = root_n * max(float(np.linalg.norm(np.asarray(a.q0) - q00)) for a in sc.agents)
    k_b_ic = root_n * max(float(np.linalg.norm(np.asarray(a.dq0) - dq00)) for a in sc.agents)
    k_a = float(theory.get("k_a", k_a_ic))
    k_b = float(theory.get("k_b", k_b_ic))
    source = {"k_a": "scenario theory.k_a" if "k_a" in theory else "initial conditions",
              "k_b": "scenario theory.k_b" if "k_b" in theory else "initial conditions",
              "k_a_initial_conditions": k_a_ic, "k_b_initial_conditions": k_b_ic,
              "k_g_per_agent_max": max(k_g_each), "k_zeta_per_agent_max": max(k_zeta_each),
              "model_bounds": sorted({m.how for m in models})}
    b = NetworkBounds(n=n, p=sc.agents[0].model.dof, k_m=min(m.k_m for m in models),
                      k_M=max(m.k_M for m in models), k_C=max(m.k_C for m in models),
                      k_g=math.sqrt(sum(x * x for x in k_g_each)), k_zeta=math.sqrt(sum(x * x for x in k_zeta_each)),
                      k_p=k_p, k_q=k_q, k_a=k_a, k_b=k_b,
                      k_q_joint=sc.leader.acceleration_component_bound(sc.duration_s))
    return b, source


def options_from(sc: Scenario) -> DesignOptions:
    theory = sc.raw.get("theory") or {}
    kw = {k: float(theory[k]) for k in ("delta_fraction", "margin", "inner_fraction") if k in theory}
    return DesignOptions(**kw)


def _estimate_connectivity(sc: Scenario) -> tuple[bool, str]:
    """Whether G_B(t) has a spanning tree from the leader at every t, and why not."""
    topo = sc.topology
    problems = [f"G_B,{j} has none" for j, g in enumerate(topo.estimate, 1)
                if j in topo.order and not g.has_leader_spanning_tree()]
    problems += [f"G_B empty on [{o.start_ns / NS_PER_S:g}, {o.end_ns / NS_PER_S:g}) s"
                 for o in topo.outages if o.family == "estimate" and o.start_ns < sc.duration_ns]
    return not problems, "; ".join(problems)


@dataclass(frozen=True)
class ScenarioTheory:
    """What the inequalities need of a scenario, gains aside: computed once per command."""

    bounds: NetworkBounds
    source: dict
    graphs: tuple[GraphQuantities, ...]
    options: DesignOptions


def scenario_theory(sc: Scenario) -> ScenarioTheory:
    """Bounds, the G_A,j that sigma(t) visits with their Gamma and X, and the designer's options."""
    b, source = scenario_bounds(sc)
    graphs = tuple(graph_quantities(j, g.l22()) for j, g in enumerate(sc.topology.sensing, 1)
                   if j in sc.topology.order)
    return ScenarioTheory(b, source, graphs, options_from(sc))


def design_gains(sc: Scenario, theory: ScenarioTheory | None = None) -> Gains:
    """Remark rem:gain_design for the scenario (its omega2 kept if it satisfies the observer)."""
    th = theory or scenario_theory(sc)
    return design(th.bounds, th.graphs, th.options, sc.observer.omega2, sc.observer.omega1)


def analyse_scenario(sc: Scenario, gains: Gains | None = None,
                     theory: ScenarioTheory | None = None) -> tuple[Analysis, dict]:
    """The full check of a scenario's gains (or of ``gains``)."""
    th = theory or scenario_theory(sc)
    c = sc.controller
    gains = gains or Gains(c.mu, c.eta, c.beta, sc.observer.omega2, sc.observer.omega1)
    spanning, why = _estimate_connectivity(sc)
    sensing_outage = [o for o in sc.topology.outages if o.family == "sensing"]
    an = analyse(th.bounds, th.graphs, gains, th.options, sc.topology.period_ns / NS_PER_S, spanning, why)
    if sensing_outage:
        an.notes.append("the scenario has a G_A outage: G_A(t) then has no spanning tree and no theorem applies")
    if c.epsilon is not None:
        an.notes.append(f"continuous controller (epsilon = {c.epsilon:g}): the same gains give practical tracking "
                        "into the ball Omega (eq:claw_track_sig), not exact tracking")
    return an, th.source


def format_table(sc: Scenario, an: Analysis, source: dict) -> str:
    b = an.bounds
    lines = [f"{sc.name}: gain conditions of Ye, Anderson and Yu for mu = {an.gains.mu:g}, eta = {an.gains.eta:g}, "
             f"beta = {an.gains.beta:g}, omega1 = {an.gains.omega1:g}, omega2 = {an.gains.omega2:g}", "",
             "bounds (P2, P4, P5, assm:leader_traj, assm:IC):",
             f"  k_m = {b.k_m:.5g}  k_M = {b.k_M:.5g} kg m^2 (extreme eigenvalues of M(q)); k_C, k_g, k_m, k_M: "
             f"{'; '.join(source['model_bounds'])}",
             f"  k_C = {b.k_C:.5g} kg m^2   k_g = {b.k_g:.5g} N m (stacked; per agent max "
             f"{source['k_g_per_agent_max']:.4g})   k_zeta = {b.k_zeta:.5g} N m (stacked; per agent max "
             f"{source['k_zeta_per_agent_max']:.4g})",
             f"  k_p = {b.k_p:.5g} rad/s   k_q = {b.k_q:.5g} rad/s^2 (stacked, over {sc.duration_s:g} s)   "
             f"xi = {b.xi:.5g} N m",
             f"  max_joint sup |ddq0| = {b.joint_acceleration:.5g} rad/s^2 (the leader's largest joint "
             "acceleration, sampled every 1 ms and raised by its jerk bound)",
             f"  k_a = {b.k_a:.5g} rad ({source['k_a']})   k_b = {b.k_b:.5g} rad/s ({source['k_b']})",
             f"  delta = {an.options.delta_fraction:g} k_m, margin {an.options.margin:g}, "
             f"X - vartheta = {an.options.inner_fraction:g} X_1", "", _step_line(sc, an.gains), ""]
    for g, pg in zip(an.graphs, an.per_graph):
        lines.append(f"G_A,{g.index}: gamma = [{', '.join(f'{x:.4g}' for x in g.gamma)}]  "
                     f"lambda_min(X) = {g.lambda_min:.5g}  lambda_max(X) = {g.lambda_max:.5g}  "
                     f"gamma_min = {g.gamma_min:.4g}")
        lines.append(f"  mu_1* > {pg['mu1_star']:.4g}  mu_2* > {pg['mu2_star']:.4g}  mu_3* = {pg['mu3']:.4g}  "
                     f"mu_4* > {pg['mu4_star']:.4g}   X_1 = {pg['x1']:.4g}  Y_1 = {pg['y1']:.4g}  "
                     f"X = {pg['x_cal']:.4g}  Y = {pg['y_cal']:.4g}")
        lines.append(f"  phi = {pg['phi']:.4g}  a_3 = {pg['a3']:.4g}  c_j = {pg['c']:.4g}  d_j = {pg['d']:.4g}  "
                     f"Lambda_j = {pg['Lambda']:.4g} 1/s")
    lines += ["", f"switching: kappa = {an.kappa:.5g}  Lambda = {an.Lambda:.5g} 1/s  minimal dwell time "
              f"log(kappa)/Lambda = {an.min_dwell_s:.5g} s  (scenario switches every "
              f"{an.switching_period_s:g} s)" if an.switching_period_s else "", ""]
    head = f"{'condition':<74} {'graph':>5} {'needs >':>12} {'scenario':>12} {'margin':>11}  holds"
    lines += [head, "-" * len(head)]
    for c in an.conditions:
        graph = f"{c.graph}" if c.graph is not None else "all"
        lines.append(f"{c.text[:74]:<74} {graph:>5} {c.required:>12.5g} {c.value:>12.5g} {c.margin:>+11.4g}  "
                     f"{'yes' if c.holds else 'NO'}  [{c.label}]" + (f"  {c.note}" if c.note else ""))
    failing = [c for c in an.conditions if not c.holds]
    lines.append("")
    lines.append("every condition holds" if not failing else
                 f"{len(failing)} of {len(an.conditions)} conditions do not hold (reported, not refused: the paper "
                 "itself tunes its gains below its bounds)")
    lines += [f"note: {x}" for x in an.notes]
    return "\n".join(lines)


STEP_PER_DAMPING_TIME = 0.75
"""Physics step / fastest damping time constant of the reference experiment (docs/experiment.md, "Time"):
eta mu sum_j a_ij = 240 N m s/rad on k_m = 0.032 kg m^2 is 0.135 ms, stepped at 0.1 ms."""


def damping_time_constant(sc: Scenario, gains: Gains) -> float:
    """The fastest time constant [s] of the damping term eta mu sum_j a_ij (dq_i - dq_j).

    For agent i it is lambda_min(M_i) / (eta mu max_j sum_k a_ik over the graphs G_A,j): the
    explicit step must resolve it (semi-implicit Euler on pure damping is stable below twice it).
    """
    worst = math.inf
    for a in sc.agents:
        k_m_i = a.model.bounds().k_m
        in_weight = max(sum(e.weight for e in g.in_edges(a.agent_id)) for g in sc.topology.sensing)
        if in_weight > 0:
            worst = min(worst, k_m_i / (gains.eta * gains.mu * in_weight))
    return worst


def _step_line(sc: Scenario, gains: Gains) -> str:
    """What physics step these gains need, against the scenario's."""
    tau = damping_time_constant(sc, gains)
    need = STEP_PER_DAMPING_TIME * tau
    verdict = "resolves it" if sc.physics_step_s <= need else "is too coarse: the arms may diverge"
    return (f"physics step: the fastest damping time constant of these gains is {tau:.3g} s, so a step of at most "
            f"{need:.3g} s ({STEP_PER_DAMPING_TIME:g} of it); the scenario's {sc.physics_step_s:g} s {verdict}")


def physics_step_for(sc: Scenario, gains: Gains, time_constant_s: float | None = None) -> float:
    """The scenario's physics step [s] if it resolves the designed damping as finely as the
    reference experiment does, else the largest divisor of the period (whole ns) that does.
    ``time_constant_s``: :func:`damping_time_constant`, if the caller has it already."""
    tau = damping_time_constant(sc, gains) if time_constant_s is None else time_constant_s
    limit = STEP_PER_DAMPING_TIME * tau
    if sc.physics_step_s <= limit:
        return sc.physics_step_s
    for substeps in range(sc.substeps + 1, 1_000_001):
        if sc.period_ns % substeps == 0 and sc.period_ns / substeps / NS_PER_S <= limit:
            return sc.period_ns // substeps / NS_PER_S
    raise ScenarioError(sc.source, "physics_step_s", f"no step of whole nanoseconds resolves {limit:.3g} s")


def coarsest_physics_step(sc: Scenario, gains: Gains, cap_s: float) -> float:
    """The largest divisor of the period (whole ns), at most ``cap_s`` [s], that resolves the
    damping of ``gains`` as finely as the reference experiment does."""
    limit = min(cap_s, STEP_PER_DAMPING_TIME * damping_time_constant(sc, gains))
    for substeps in range(1, 1_000_001):
        if sc.period_ns % substeps == 0 and sc.period_ns / substeps / NS_PER_S <= limit:
            return sc.period_ns // substeps / NS_PER_S
    raise ScenarioError(sc.source, "physics_step_s", f"no step of whole nanoseconds resolves {limit:.3g} s")


def designed_scenario(sc: Scenario, gains: Gains, physics_step_s: float) -> dict:
    """The scenario's mapping with the designed mu, eta, beta, omega2 and physics step (everything
    else kept)."""
    raw = json.loads(json.dumps(sc.raw))  # a deep copy of plain YAML data
    raw["name"] = f"{sc.name}_designed"
    raw["description"] = (f"{sc.raw.get('description', sc.name)} Gains designed by scripts/el gains --design "
                          "(Remark rem:gain_design).")
    raw["controller"] = dict(raw["controller"], mu=gains.mu, eta=gains.eta, beta=gains.beta)
    raw["observer"] = dict(raw["observer"], omega2=gains.omega2)
    raw["physics_step_s"] = physics_step_s
    # Claims 4 and 5 compare mu = 4 or epsilon runs with the hand-tuned baseline; a designed copy
    # is compared by the user, so only the tracking claims are expected of it.
    raw["expect_claims"] = [c for c in raw.get("expect_claims", [1, 2, 3]) if c in (1, 2, 3)] or [1, 3]
    raw.pop("baseline", None)
    return raw


def write_designed(sc: Scenario, gains: Gains, out: Path, force: bool = False,
                   physics_step_s: float | None = None) -> dict:
    """Write the designed copy to ``out`` (its physics step ``physics_step_s``, else
    :func:`physics_step_for`'s); returns its mapping."""
    if out.exists() and not force:
        raise ScenarioError(str(out), "(file)", "exists already; pass --force to overwrite it")
    tau = damping_time_constant(sc, gains)
    raw = designed_scenario(sc, gains, physics_step_s or physics_step_for(sc, gains, tau))
    header = (f"# {raw['name']}: {sc.source} with gains designed by `scripts/el gains --design`:\n"
              f"# mu = {gains.mu:g}, eta = {gains.eta:g}, beta = {gains.beta:g}, omega2 = {gains.omega2:g} "
              f"(hand-tuned: mu = {sc.controller.mu:g}, eta = {sc.controller.eta:g}, beta = {sc.controller.beta:g}).\n"
              f"# physics_step_s = {raw['physics_step_s']:g} s: at most {STEP_PER_DAMPING_TIME:g} of the fastest "
              f"damping time constant ({tau:.3g} s), as in the reference experiment.\n")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(header + yaml.safe_dump(raw, sort_keys=False, default_flow_style=None, width=120))
    return raw
