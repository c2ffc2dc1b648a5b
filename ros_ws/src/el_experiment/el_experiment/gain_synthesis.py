"""Gains by the design procedure of Remark rem:gain_design: beta, mu and omega_2 from their
bounds (el_experiment.gain_design), eta as the smallest value at which the Lyapunov conditions
hold for every sensing graph, each raised by the design margin and rounded up to 3 significant
figures."""
from __future__ import annotations

import math
from collections.abc import Sequence

from el_experiment.gain_design import (
    DesignOptions,
    GainDesignError,
    Gains,
    GraphQuantities,
    NetworkBounds,
    beta_bound,
    corollary_required_b,
    corollary_terms,
    initial_bounds,
    mu_thresholds,
    phi,
    vdot_a_bound,
)


def _significant_ceil(x: float, digits: int = 3) -> float:
    """x rounded up to ``digits`` significant figures, so designed gains read well in a file."""
    if x <= 0:
        return x
    exponent = math.floor(math.log10(x)) - digits + 1
    up = math.ceil(x / 10.0 ** exponent - 1e-9)
    return float(f"{up}e{exponent}")


def eta_conditions_hold(b: NetworkBounds, graphs: Sequence[GraphQuantities], opts: DesignOptions,
                        gains: Gains) -> bool:
    """phi > 0, eq:cond_mu_VdotA_ND and the Corollary for every graph, X, Y computed at ``gains.eta``:
    the conditions that an eta of Remark rem:gain_design must meet."""
    for g in graphs:
        ib = initial_bounds(b, g, gains.eta, opts)
        ph = phi(b, g, gains.mu, gains.eta)
        if not ph > vdot_a_bound(b, g, gains.eta, ib.x_cal) or not ph > 0:
            return False
        if not ph > corollary_required_b(corollary_terms(b, g, gains, ib))[0]:
            return False
    return True


def eta_boundary(b: NetworkBounds, graphs: Sequence[GraphQuantities], opts: DesignOptions, mu: float, beta: float,
                 omega2: float, omega1: float = 1.0) -> float:
    """The smallest eta >= 1 (to a relative 1e-6) at which :func:`eta_conditions_hold` with these
    mu and beta, found by doubling and bisection; raises GainDesignError when none up to 1e12 does."""
    ok = lambda eta: eta_conditions_hold(b, graphs, opts, Gains(mu, eta, beta, omega2, omega1))  # noqa: E731
    lo, hi = 1.0, 1.0
    if ok(hi):
        return hi
    while not ok(hi):
        lo, hi = hi, hi * 2.0
        if hi > 1e12:
            raise GainDesignError("no eta up to 1e12 satisfies the conditions")
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        if ok(mid):
            hi = mid
        else:
            lo = mid
        if hi / lo < 1.0 + 1e-6:
            break
    return hi


def design(b: NetworkBounds, graphs: Sequence[GraphQuantities], opts: DesignOptions = DesignOptions(),
           omega2: float | None = None, omega1: float = 1.0) -> Gains:
    """mu, eta, beta (and omega_2) by Remark rem:gain_design, the same for every G_A,j.

    beta = (1 + margin) max_j (eq:cond_beta bound); mu = (1 + margin) max_j mu_4* (Remark
    rem:two_design: hold mu as small as the theory allows and raise eta); eta: the smallest
    value >= 1 found by doubling and bisection at which phi > 0, eq:cond_mu_VdotA_ND and the
    Corollary hold for every graph with X, Y recomputed at that eta, then raised by the margin.
    omega_2: the given value if it satisfies the observer's condition (:func:`observer_conditions`),
    else (1 + margin) max_joint sup |ddq0|; omega_1 is kept. Each gain is rounded up to 3
    significant figures.
    """
    if not graphs:
        raise GainDesignError("no sensing graph given")
    up = 1.0 + opts.margin
    beta = _significant_ceil(up * max(beta_bound(b, g) for g in graphs))
    delta = opts.delta_fraction * b.k_m
    mu = _significant_ceil(up * max(mu_thresholds(b, g, delta)["mu4"] for g in graphs))
    w2_needed = b.joint_acceleration
    w2 = omega2 if omega2 is not None and omega2 > w2_needed else _significant_ceil(up * w2_needed)

    hi = eta_boundary(b, graphs, opts, mu, beta, w2, omega1)
    ok = lambda eta: eta_conditions_hold(b, graphs, opts, Gains(mu, eta, beta, w2, omega1))  # noqa: E731
    eta = _significant_ceil(up * hi)
    while not ok(eta):  # the conditions are not proven monotone in eta; never hand back a failing eta
        eta = _significant_ceil(eta * up)
    return Gains(mu, eta, beta, w2, omega1)
