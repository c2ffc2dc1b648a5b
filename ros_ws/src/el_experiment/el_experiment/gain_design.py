"""The paper's gain inequalities and dwell-time condition, as numbers, free of ROS.

Everything here is a pure function of a few scalar bounds of the agents and the leader
(:class:`NetworkBounds`) and of the follower blocks L_22 of the sensing graphs G_A,j. The
scenario-to-bounds step (arms, disturbances, leader trajectory, initial conditions) lives in
``el_experiment.gains``; this module knows no arm and no file.

What is computed, in the paper's order (Remark 3 (rem:gain_design)):

* per graph G_A,j: Gamma (Lemma 4 (cor:dst_laplacian_pd), normalised to max gamma_i = 1),
  X = Gamma L_22 + L_22^T Gamma, lambda_min(X), lambda_max(X), gamma_min;
* beta of eq. (36) eq:cond_beta, beta > (k_C k_p^2 + xi) / gamma_min, xi = k_g + k_zeta + k_M k_q;
* mu_1* .. mu_4* (Section III-B (subsec:IC_bound), eq. (24) eq:cond_V_PD);
* the initial-condition bounds X_1, Y_1, X, Y of Section III-B (subsec:IC_bound);
* phi(mu, eta) > 0 and eq. (33) eq:cond_mu_VdotA_ND (g of eq. (31a) eq:Vdot_A positive definite for
  ||q~|| <= X, Lemma 3 (lem:bounded_pd_function));
* p of eq. (37) eq:Vdot_bound_T1 positive definite on the region R of
  Corollary 1 (cor:bounded_pd_function_2);
* per graph the constants c_j = lambda_min(N_mu), d_j = lambda_max(L_mu), a_3,j and
  Lambda_j = a_3,j / d_j, then kappa and the smallest dwell time log(kappa) / Lambda of
  Theorem 3 (thm:switch_stable);
* the observer condition omega_2 > k_q / n of Theorem 1 (thm:dist_observer_cao).

Every strict inequality ``gain > bound`` is designed as ``gain = (1 + margin) bound``.

Where this module departs from the paper's text, and why
--------------------------------------------------------
1. Stacked bounds. P4 and P5 bound each agent (||g_i|| < k_g, ||zeta_i|| <= k_zeta) but the
   proof uses them on the stacked vectors (x^T Gamma_p Delta <= xi ||x||, below eq. (29) eq:Vdot_combined).
   So k_g and k_zeta here bound the stacked ||g|| and ||zeta||: sqrt(sum_i k_g,i^2) and
   sqrt(sum_i k_zeta,i^2). k_p, k_q are stacked already in Assumption 1 (assm:leader_traj).
2. The l1-norm. eq. (34) eq:Vdot_B_tP uses ||x||_1 <= sqrt(n) ||x||_2, but x has n p entries, so the
   constant is sqrt(n p); e = sqrt(n p) beta + k_C k_p^2 + xi (and eq. (37) eq:Vdot_bound_T1's
   factor gamma_min in front of beta is dropped: beta ||Gamma_p x||_1 <= beta ||x||_1 as
   max gamma_i = 1, which is the value Part 3.2 itself states for e).
3. Corollary 1 (cor:bounded_pd_function_2) as written asks a_1 > e / X and b_1,x > f / (4 (...)).
   For a_1 x^2 - e x > 0 on x in [X - vartheta, X] one needs a_1 > e / (X - vartheta), and the
   discriminant f^2 - 4 b_1 (a_1 x^2 - e x) < 0 needs b_1,x > f^2 / (4 (a_1 s^2 - e s)),
   s = X - vartheta (a_1 x^2 - e x grows on that interval, so s is the worst point). These
   corrected forms are used.
   The Corollary claims h > 0 on all of V = {x > 0, y in [Y - varepsilon, Y]}, but its Lemma
   part (g > 0) holds for x <= X only, and for x well beyond X the term -c x y^2 wins (the
   designed paper gains give p < 0 near x = 100 X, y = Y). The proof uses h only on
   S = R without {x > X} u {y > Y}, where the construction is valid; the positivity this
   module reports is on U and on V cut at x <= X.
4. k_a, k_b. Assumption assm:IC bounds ||q_i(0)||, but Section III-B (subsec:IC_bound) uses
   ||q~(0)|| <= k_a, ||dq~(0)|| <= k_b for the errors to the leader. The caller passes bounds
   of the errors (``el_experiment.gains`` takes sqrt(n) max_i ||q_i(0) - q_0(0)||, the
   Assumption's per-agent form applied to the errors, unless the scenario gives k_a, k_b).
5. Theorem 3 (thm:switch_stable) says 0 < kappa < 1; with kappa = max_j d_j / min_j c_j >= 1 it is
   kappa >= 1 (Liberzon's statement), and the dwell time log(kappa) / Lambda is >= 0.

The Y_cal computation (left out of the paper: "Similarly, Y is obtained using eq:W_bound_y")
-----------------------------------------------------------------------------------------
Write, for the 2 x 2 pattern [[B I, C I], [C I, D I]] of L_mu, H_mu, N_mu, the two Schur
complements of Lemma 2 (lem:W_bound): F = B - C^2 / D (bounds ||q~||) and G = D - C^2 / B
(bounds ||dq~||). For N_mu = 1/2 [[eta lambda_min(X) / 2, mu^-1 g_m], [mu^-1 g_m, g_m]],
g_m = gamma_min (k_m - delta):

    F_N(mu) = eta lambda_min(X) / 4 - g_m / (2 mu^2)             (= rho_2(mu) of the paper)
    G_N(mu) = g_m / 2 - g_m^2 / (mu^2 eta lambda_min(X))          (=: sigma_2(mu))

For mu > mu_4*, L_mu > H_mu > N_mu (below eq. (24) eq:cond_V_PD; H - N and L - H are positive
definite by their Schur complements once mu^2 > 2 k_M / (eta lambda_min(X)), which mu_4*
gives with eta >= 1). So for any state, V = [q~; dq~]^T H_mu [q~; dq~] >= W_N, and
eq:W_bound_y applied to N_mu gives ||dq~||^2 <= V / sigma_2(mu) <= V / sigma_2(mu_3*)
(sigma_2 grows with mu). This is the parallel of eq. (21) eq:initial_X1 and eq:contradict_T2_maximal
with rho_2 replaced by sigma_2:

    Y_1 = sqrt(V_bar* / sigma_2(mu_3*)),   Y = sqrt(V_hat* / sigma_2(mu_3*)).

sigma_2(mu_3*) > 0 because mu_3* >= mu_2* > sqrt(2 g_m / lambda_min(X)) and eta >= 1; the
bound ||dq~(0)|| <= Y_1 holds because ||dq~(0)||^2 <= V_bar_mu(0) / G_L(mu) with
G_L(mu) = (k_M + delta) / 2 - (k_M + delta)^2 / (4 mu^2 eta lambda_max(X)) >= sigma_2(mu_3*)
(checked and reported as ``G_L(mu_3*) > sigma_2(mu_3*)``, the parallel of the paper's
rho_1(mu_3*) > rho_2(mu_3*)).

One consequence the paper does not state: X is non-increasing in eta (V_bar* and rho_2 are
both affine in eta; d/deta (a eta + c) / (b eta - c') < 0), so X computed at eta ~ 1 stays a
valid bound as eta grows, but Y grows like sqrt(eta) (V_hat* = O(eta), sigma_2 -> g_m / 2).
This module therefore computes X and Y at the eta being checked (or designed), not once.

The decay rate a_3 (Part 4, "one can find a scalar a_3 > 0")
-------------------------------------------------------------
After T_1, eq:Vdot_tQ_exp and eq. (36) eq:cond_beta give dV/dt <= -mu^-1 g(x, y), x = ||q~||,
y = ||dq~||, and on D (x <= X) g(x, y) >= a x^2 + (phi - k_C X) y^2 - d x y with
a = eta lambda_min(X) / 2, d = 2 k_C k_p. This is the quadratic form of
Q = [[a, -d/2], [-d/2, phi - k_C X]], whose smallest eigenvalue is its minimum over unit
(x, y) >= 0 (the off-diagonal is negative, so the eigenvector is of one sign). Hence
a_3 = lambda_min(Q) / mu, positive exactly when eq. (33) eq:cond_mu_VdotA_ND holds.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from el_core.graphs import lyapunov_gamma, lyapunov_x


class GainDesignError(ValueError):
    """The bounds or the graphs cannot be used by the paper's inequalities."""


@dataclass(frozen=True)
class NetworkBounds:
    """The constants of P2, P4, P5, Assumptions assm:leader_traj and assm:IC.

    ``k_m``, ``k_M`` [kg m^2]: inertia eigenvalue bounds (P2); ``k_C`` [kg m^2]: Coriolis
    bound (P4); ``k_g``, ``k_zeta`` [N m]: stacked gravity and disturbance bounds; ``k_p``
    [rad/s], ``k_q`` [rad/s^2]: stacked leader velocity and acceleration bounds; ``k_a`` [rad],
    ``k_b`` [rad/s]: bounds of ||q~(0)||, ||dq~(0)||; ``n`` followers with ``p`` joints each.
    """

    n: int
    p: int
    k_m: float
    k_M: float
    k_C: float
    k_g: float
    k_zeta: float
    k_p: float
    k_q: float
    k_a: float
    k_b: float
    k_q_joint: float | None = None
    """max over joints of sup_t |ddq0_c(t)| [rad/s^2]; None: bounded by k_q / sqrt(n) (the
    largest ||ddq0||, which bounds each of its components)."""

    def __post_init__(self) -> None:
        if self.n < 1 or self.p < 1:
            raise GainDesignError(f"need n >= 1 followers and p >= 1 joints, got n={self.n}, p={self.p}")
        for name in ("k_m", "k_M", "k_C", "k_g", "k_zeta", "k_p", "k_q", "k_a", "k_b"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise GainDesignError(f"bound {name} must be finite and non-negative, got {v!r}")
        if not 0 < self.k_m <= self.k_M:
            raise GainDesignError(f"need 0 < k_m <= k_M, got k_m={self.k_m!r}, k_M={self.k_M!r}")

    @property
    def joint_acceleration(self) -> float:
        """The bound the observer's omega_2 must exceed: :attr:`k_q_joint`, or k_q / sqrt(n)."""
        return self.k_q_joint if self.k_q_joint is not None else self.k_q / math.sqrt(self.n)

    @property
    def xi(self) -> float:
        """xi = k_g + k_zeta + k_M k_q [N m] (below eq:Vdot_combined)."""
        return self.k_g + self.k_zeta + self.k_M * self.k_q


@dataclass(frozen=True)
class DesignOptions:
    """The designer's free choices.

    ``delta_fraction``: delta = delta_fraction k_m ("sufficiently small", k_m - delta > 0).
    ``margin``: every strict ``> bound`` is met as ``(1 + margin) bound``.
    ``inner_fraction``: X - vartheta = inner_fraction X_1 and Y - varepsilon = inner_fraction
    Y_1, in (0, 1) (Part 3.2 asks X_1 > X - vartheta > 0 and Y_1 > Y - varepsilon > 0).
    """

    delta_fraction: float = 0.01
    margin: float = 0.1
    inner_fraction: float = 0.9

    def __post_init__(self) -> None:
        if not 0 < self.delta_fraction < 1:
            raise GainDesignError(f"delta_fraction must be in (0, 1), got {self.delta_fraction!r}")
        if not self.margin > 0:
            raise GainDesignError(f"margin must be positive, got {self.margin!r}")
        if not 0 < self.inner_fraction < 1:
            raise GainDesignError(f"inner_fraction must be in (0, 1), got {self.inner_fraction!r}")


@dataclass(frozen=True)
class GraphQuantities:
    """L_22, Gamma (diagonal, as a vector), X (n x n; the paper's X is this (x) I_p)."""

    index: int
    l22: np.ndarray
    gamma: np.ndarray
    x: np.ndarray
    lambda_min: float
    lambda_max: float

    @property
    def gamma_min(self) -> float:
        return float(self.gamma.min())

    def as_dict(self) -> dict:
        return {"index": self.index, "l22": self.l22.tolist(), "gamma": self.gamma.tolist(),
                "x": self.x.tolist(), "lambda_min_x": self.lambda_min, "lambda_max_x": self.lambda_max,
                "gamma_min": self.gamma_min}


def _gamma_score(log_gamma: np.ndarray, l22: np.ndarray) -> float:
    gamma = np.exp(log_gamma - log_gamma.max())
    lam = float(np.linalg.eigvalsh(lyapunov_x(l22, gamma))[0])
    return math.log(gamma.min()) + math.log(lam) if lam > 0 else -math.inf


def optimised_gamma(l22: np.ndarray, tolerance: float = 1e-4) -> np.ndarray:
    """A diagonal Gamma (max gamma_i = 1) that makes the paper's bounds least conservative.

    Lemma cor:dst_laplacian_pd only asserts that some Gamma exists, and the bounds depend on the
    choice: beta through 1 / gamma_min (eq:cond_beta), mu_4* through 1 / sqrt(lambda_min(X)), and
    X, Y through both. Qu's construction (:func:`el_core.graphs.lyapunov_gamma`) can leave
    gamma_min at 0.04 on a chain, which multiplies beta by 25. This maximises
    log gamma_min + log lambda_min(X) by a pattern search on log gamma (steps halved from 1 to
    ``tolerance``), started from Qu's Gamma and from I; the better end point wins. Whatever it
    returns keeps X positive definite (the score is -inf otherwise, and Qu's start is feasible).
    """
    l22 = np.asarray(l22, dtype=float)
    best_u, best = None, -math.inf
    for start in (np.log(lyapunov_gamma(l22)), np.zeros(l22.shape[0])):
        u, score, step = start.copy(), _gamma_score(start, l22), 1.0
        while step > tolerance:
            improved = False
            for k in range(u.size):
                for move in (step, -step):
                    trial = u.copy()
                    trial[k] += move
                    s = _gamma_score(trial, l22)
                    if s > score + 1e-12:
                        u, score, improved = trial, s, True
            if not improved:
                step /= 2.0
        if score > best:
            best_u, best = u, score
    assert best_u is not None  # Qu's start is feasible, so some score beat -inf
    gamma = np.exp(best_u - best_u.max())
    return gamma


def graph_quantities(index: int, l22: np.ndarray, gamma_method: str = "optimised") -> GraphQuantities:
    """Gamma, X and X's extreme eigenvalues for one G_A,j (Lemma cor:dst_laplacian_pd).

    ``gamma_method``: "optimised" (:func:`optimised_gamma`) or "qu" (Qu's construction).
    """
    l22 = np.asarray(l22, dtype=float)
    if gamma_method == "optimised":
        gamma = optimised_gamma(l22)
    elif gamma_method == "qu":
        gamma = lyapunov_gamma(l22)
    else:
        raise GainDesignError(f"unknown gamma_method {gamma_method!r} (optimised, qu)")
    x = lyapunov_x(l22, gamma)
    eig = np.linalg.eigvalsh(x)
    if eig[0] <= 0:
        raise GainDesignError(f"G_A,{index}: Gamma L22 + L22^T Gamma is not positive definite "
                              f"(lambda_min = {eig[0]:.3g})")
    return GraphQuantities(index, l22, gamma, x, float(eig[0]), float(eig[-1]))


@dataclass(frozen=True)
class Gains:
    """mu [s], eta, beta [N m] of eq:claw_track_sign and the observer's omega_2 [rad/s^2] and
    omega_1 [rad/s] (eq:dist_observer)."""

    mu: float
    eta: float
    beta: float
    omega2: float
    omega1: float = 1.0


# --- single inequalities -------------------------------------------------------------------

def beta_bound(b: NetworkBounds, g: GraphQuantities) -> float:
    """Right side of eq:cond_beta: (k_C k_p^2 + xi) / gamma_min [N m]."""
    return (b.k_C * b.k_p ** 2 + b.xi) / g.gamma_min


def mu_thresholds(b: NetworkBounds, g: GraphQuantities, delta: float) -> dict[str, float]:
    """The lower bounds mu_1*, mu_2*, mu_4* must exceed [s] (subsec:IC_bound, eq:cond_V_PD)."""
    gm = g.gamma_min * (b.k_m - delta)
    return {"mu1": math.sqrt((b.k_M + delta) / (2.0 * g.lambda_max)),
            "mu2": math.sqrt(2.0 * gm / g.lambda_min),
            "mu4": math.sqrt(2.0 * b.k_M / g.lambda_min)}


def phi(b: NetworkBounds, g: GraphQuantities, mu: float, eta: float) -> float:
    """phi(mu, eta) = mu^2 eta lambda_min(X) / 2 - mu k_C k_p - k_M (above eq:Vdot_A)."""
    return 0.5 * mu ** 2 * eta * g.lambda_min - mu * b.k_C * b.k_p - b.k_M


def vdot_a_bound(b: NetworkBounds, g: GraphQuantities, eta: float, x_cal: float) -> float:
    """Right side of eq:cond_mu_VdotA_ND: (2 k_C k_p)^2 / (2 eta lambda_min(X)) + k_C X."""
    return (2.0 * b.k_C * b.k_p) ** 2 / (2.0 * eta * g.lambda_min) + b.k_C * x_cal


@dataclass(frozen=True)
class InitialBounds:
    """Section subsec:IC_bound at one eta: mu_3*, rho's, sigma's, V_bar*, X_1, Y_1, V_hat*, X, Y."""

    delta: float
    mu3: float
    rho1: float
    rho2: float
    g_l: float
    sigma2: float
    v_bar_star: float
    x1: float
    y1: float
    v_hat_star: float
    x_cal: float
    y_cal: float
    vartheta: float
    varepsilon: float


def initial_bounds(b: NetworkBounds, g: GraphQuantities, eta: float, opts: DesignOptions) -> InitialBounds:
    """X_1, Y_1, X, Y (eq:initial_X1, eq:X_bound, and the Y derivation of the module docstring)."""
    delta = opts.delta_fraction * b.k_m
    th = mu_thresholds(b, g, delta)
    mu3 = (1.0 + opts.margin) * max(th["mu1"], th["mu2"])
    km_d, kM_d = b.k_m - delta, b.k_M + delta
    gm = g.gamma_min * km_d
    rho1 = eta * g.lambda_max - 0.5 * kM_d / mu3 ** 2
    rho2 = 0.25 * eta * g.lambda_min - 0.5 * gm / mu3 ** 2
    g_l = 0.5 * kM_d - kM_d ** 2 / (4.0 * mu3 ** 2 * eta * g.lambda_max)
    sigma2 = 0.5 * gm - gm ** 2 / (mu3 ** 2 * eta * g.lambda_min)
    if rho2 <= 0 or sigma2 <= 0:
        raise GainDesignError(f"G_A,{g.index}: eta = {eta:g} leaves rho_2 = {rho2:.3g}, sigma_2 = {sigma2:.3g}; "
                              "eta must be at least 1")

    def v_bar(xq: float, yq: float) -> float:
        return eta * g.lambda_max * xq ** 2 + 0.5 * kM_d * yq ** 2 + kM_d * xq * yq / mu3

    v_bar_star = v_bar(b.k_a, b.k_b)
    x1, y1 = math.sqrt(v_bar_star / rho2), math.sqrt(v_bar_star / sigma2)
    v_hat_star = v_bar(x1, y1)
    x_cal, y_cal = math.sqrt(v_hat_star / rho2), math.sqrt(v_hat_star / sigma2)
    return InitialBounds(delta, mu3, rho1, rho2, g_l, sigma2, v_bar_star, x1, y1, v_hat_star, x_cal, y_cal,
                         vartheta=x_cal - opts.inner_fraction * x1, varepsilon=y_cal - opts.inner_fraction * y1)


@dataclass(frozen=True)
class CorollaryTerms:
    """p(x, y) = a x^2 + b y^2 - c x y^2 - d x y - e x - f y of eq:Vdot_bound_T1, and R's edges."""

    a: float
    b: float
    c: float
    d: float
    e: float
    f: float
    x_cal: float
    x_inner: float
    y_inner: float

    def p(self, x, y):
        """p(x, y) itself, elementwise on arrays."""
        return (self.a * x ** 2 + self.b * y ** 2 - self.c * x * y ** 2 - self.d * x * y
                - self.e * x - self.f * y)


def corollary_terms(b: NetworkBounds, g: GraphQuantities, gains: Gains, ib: InitialBounds) -> CorollaryTerms:
    """The coefficients of p and the region R = U u V with X - vartheta, Y - varepsilon."""
    e = math.sqrt(b.n * b.p) * gains.beta + b.k_C * b.k_p ** 2 + b.xi
    return CorollaryTerms(a=0.5 * gains.eta * g.lambda_min, b=phi(b, g, gains.mu, gains.eta), c=b.k_C,
                          d=2.0 * b.k_C * b.k_p, e=e, f=gains.mu * e, x_cal=ib.x_cal,
                          x_inner=ib.x_cal - ib.vartheta, y_inner=ib.y_cal - ib.varepsilon)


def corollary_required_b(t: CorollaryTerms, iterations: int = 200) -> tuple[float, float]:
    """Smallest b for which Corollary cor:bounded_pd_function_2's construction exists, and its a_1.

    The Corollary splits a = a* + a_1 and b = b* + b_1 with b* > c X + d^2 / (4 a*) (Lemma
    lem:bounded_pd_function), a_1 > e / s, b_1 > f^2 / (4 (a_1 s^2 - e s)) and
    b_1 > e^2 / (4 a_1 t^2) + f / t, s = X - vartheta, t = Y - varepsilon (forms corrected as in
    the module docstring). For a given a the required b is the minimum over a_1 in (e / s, a) of
    the sum of the two lower bounds; every term is convex in a_1, so a golden-section search
    finds it. Returns (inf, nan) when a <= e / s: no split exists.
    """
    s, tt = t.x_inner, t.y_inner
    lo, hi = t.e / s, t.a
    if hi <= lo:
        return math.inf, math.nan

    def need(a1: float) -> float:
        b_star = t.c * t.x_cal + t.d ** 2 / (4.0 * (t.a - a1))
        b1x = t.f ** 2 / (4.0 * (a1 * s ** 2 - t.e * s))
        b1y = t.e ** 2 / (4.0 * a1 * tt ** 2) + t.f / tt
        return b_star + max(b1x, b1y)

    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    left, right = lo, hi
    x1, x2 = right - ratio * (right - left), left + ratio * (right - left)
    f1, f2 = need(x1), need(x2)
    for _ in range(iterations):
        if f1 <= f2:
            right, x2, f2 = x2, x1, f1
            x1 = right - ratio * (right - left)
            f1 = need(x1)
        else:
            left, x1, f1 = x1, x2, f2
            x2 = left + ratio * (right - left)
            f2 = need(x2)
    a1 = 0.5 * (left + right)
    return need(a1), a1


def lyapunov_constants(b: NetworkBounds, g: GraphQuantities, gains: Gains, ib: InitialBounds
                       ) -> dict[str, float]:
    """c_j = lambda_min(N_mu), d_j = lambda_max(L_mu), a_3 and Lambda_j = a_3 / d_j (sec:switch_top)."""
    mu, eta = gains.mu, gains.eta
    kM_d = b.k_M + ib.delta
    gm = g.gamma_min * (b.k_m - ib.delta)
    l_mu = np.array([[eta * g.lambda_max, 0.5 * kM_d / mu], [0.5 * kM_d / mu, 0.5 * kM_d]])
    n_mu = 0.5 * np.array([[0.5 * eta * g.lambda_min, gm / mu], [gm / mu, gm]])
    a = 0.5 * eta * g.lambda_min
    q = np.array([[a, -b.k_C * b.k_p], [-b.k_C * b.k_p, phi(b, g, mu, eta) - b.k_C * ib.x_cal]])
    a3 = float(np.linalg.eigvalsh(q)[0]) / mu
    c_j = float(np.linalg.eigvalsh(n_mu)[0])
    d_j = float(np.linalg.eigvalsh(l_mu)[-1])
    return {"c": c_j, "d": d_j, "a3": a3, "Lambda": a3 / d_j}


# --- the whole check ------------------------------------------------------------------------

@dataclass
class Condition:
    """One row of the table: ``value`` must exceed ``required`` (both in the row's unit)."""

    key: str
    label: str
    text: str
    required: float
    value: float
    graph: int | None = None
    note: str = ""

    @property
    def holds(self) -> bool:
        return bool(math.isfinite(self.value) and self.value > self.required)

    @property
    def margin(self) -> float:
        """How far the value is above what the row needs (negative: below), in the row's unit."""
        return self.value - self.required

    def as_dict(self) -> dict:
        d = asdict(self)
        d["holds"] = self.holds
        d["margin"] = self.margin
        return d


@dataclass
class Analysis:
    """Everything :func:`analyse` computed: bounds, per-graph numbers, conditions, switching."""

    bounds: NetworkBounds
    options: DesignOptions
    gains: Gains
    graphs: list[GraphQuantities]
    per_graph: list[dict]
    conditions: list[Condition]
    kappa: float
    Lambda: float
    min_dwell_s: float
    switching_period_s: float | None
    notes: list[str] = field(default_factory=list)

    @property
    def all_hold(self) -> bool:
        return all(c.holds for c in self.conditions)

    def as_dict(self) -> dict:
        return {"bounds": dict(asdict(self.bounds), xi=self.bounds.xi), "options": asdict(self.options),
                "gains": asdict(self.gains), "graphs": [g.as_dict() for g in self.graphs],
                "per_graph": self.per_graph, "conditions": [c.as_dict() for c in self.conditions],
                "switching": {"kappa": self.kappa, "Lambda": self.Lambda, "min_dwell_s": self.min_dwell_s,
                              "switching_period_s": self.switching_period_s},
                "all_hold": self.all_hold, "notes": self.notes}


def analyse(b: NetworkBounds, graphs: Sequence[GraphQuantities], gains: Gains, opts: DesignOptions = DesignOptions(),
            switching_period_s: float | None = None, estimate_always_spanning: bool | None = None,
            estimate_note: str = "") -> Analysis:
    """Every condition of the module docstring for the given gains, per graph where it depends on one.

    ``switching_period_s``: the scenario's time between switches, compared with the minimal dwell
    time (None: no switching, the row is left out). ``estimate_always_spanning``: whether G_B(t)
    contains a spanning tree rooted at the leader at every t (Theorem thm:dist_observer_cao).
    """
    if not graphs:
        raise GainDesignError("no sensing graph given")
    conds: list[Condition] = []
    per_graph: list[dict] = []
    # The proof assumes eta > 1 (below eq:claw_track_sign); X, Y computed at eta = 1 bound every
    # larger eta (X is non-increasing in eta), so a smaller eta is reported, not refused.
    conds.append(Condition("eta", "eq:claw_track_sign", "eta > 1 (assumed throughout the proof)", 1.0, gains.eta))
    for g in graphs:
        j = g.index
        ib = initial_bounds(b, g, max(gains.eta, 1.0), opts)
        th = mu_thresholds(b, g, ib.delta)
        terms = corollary_terms(b, g, gains, ib)
        b_req, a1 = corollary_required_b(terms)
        lc = lyapunov_constants(b, g, gains, ib)
        ph = phi(b, g, gains.mu, gains.eta)
        conds += [
            Condition("beta", "eq:cond_beta", "beta > (k_C k_p^2 + xi) / gamma_min", beta_bound(b, g), gains.beta, j),
            Condition("mu4", "eq:cond_V_PD", "mu > mu_4* = sqrt(2 k_M / lambda_min(X))", th["mu4"], gains.mu, j,
                      "implies mu > mu_3* = max(mu_1*, mu_2*): L_mu > H_mu > N_mu > 0"),
            Condition("mu3", "subsec:IC_bound", "mu >= mu_3* (X, Y are computed for mu >= mu_3*)",
                      ib.mu3 * (1 - 1e-12), gains.mu, j),
            Condition("rho", "subsec:IC_bound", "rho_1(mu_3*) > rho_2(mu_3*)", ib.rho2, ib.rho1, j),
            Condition("sigma", "subsec:IC_bound", "G_L(mu_3*) > sigma_2(mu_3*) (for Y_1)", ib.sigma2, ib.g_l, j),
            Condition("phi", "Part 3.1", "phi(mu, eta) > 0 (mu_5*, eta_1*)", 0.0, ph, j),
            Condition("vdot_a", "eq:cond_mu_VdotA_ND",
                      "phi(mu, eta) > (2 k_C k_p)^2 / (2 eta lambda_min(X)) + k_C X", vdot_a_bound(b, g, gains.eta,
                                                                                                 ib.x_cal), ph, j,
                      "g positive definite for ||q~|| <= X (Lemma lem:bounded_pd_function)"),
            Condition("p_pd", "cor:bounded_pd_function_2",
                      "phi(mu, eta) > smallest b of the Corollary's construction (p positive definite on R)",
                      b_req, ph, j, f"a_1 = {a1:.4g}" if math.isfinite(a1) else "a <= e / (X - vartheta): no split"),
        ]
        per_graph.append({"index": j, **{f"{k}_star": v for k, v in th.items()}, **asdict(ib),
                          "phi": ph, "corollary": asdict(terms), "corollary_b_required": b_req,
                          "corollary_a1": a1, **lc})
    c_min = min(pg["c"] for pg in per_graph)
    d_max = max(pg["d"] for pg in per_graph)
    kappa = d_max / c_min
    lam = min(pg["Lambda"] for pg in per_graph)
    dwell = math.log(kappa) / lam if lam > 0 else math.inf
    notes: list[str] = []
    if switching_period_s is not None and len(graphs) > 1:
        conds.append(Condition("dwell", "thm:switch_stable",
                               "switching period > log(kappa) / Lambda (minimal dwell time) [s]",
                               dwell, switching_period_s, None,
                               f"kappa = {kappa:.4g}, Lambda = {lam:.4g} 1/s"
                               + ("" if lam > 0 else "; Lambda <= 0: a frozen system is not shown stable")))
    conds += observer_conditions(b, gains)
    if estimate_always_spanning is not None:
        conds.append(Condition("gb_tree", "thm:dist_observer_cao",
                               "G_B(t) contains a spanning tree rooted at the leader at every t (1 = yes)",
                               0.5, 1.0 if estimate_always_spanning else 0.0, None, estimate_note))
    return Analysis(b, opts, gains, list(graphs), per_graph, conds, kappa, lam, dwell, switching_period_s, notes)


def observer_conditions(b: NetworkBounds, gains: Gains) -> list[Condition]:
    """The distributed observer's conditions as its proof uses them, and the one the paper prints.

    eq:observer_vel moves each component of v_hat_i by omega_2 per second at most, so v_hat_i can
    follow dq0 only if omega_2 exceeds every joint's |ddq0|: that is what Cao's Theorem 4.1 needs
    of each component. The paper prints omega_2 > k_q / n with k_q the stacked bound of
    assm:leader_traj, which is sqrt(n) times smaller than that (k_q / n = max ||ddq0|| / sqrt(n)):
    shown, not certified. Once v_hat_i = dq0, eq:observer_pos is the same sign law for r_hat_i,
    finite-time for any omega_1 > 0.
    """
    return [
        Condition("omega2", "eq:observer_vel", "omega_2 > max_joint sup_t |ddq0| (proof of thm:dist_observer_cao)",
                  b.joint_acceleration, gains.omega2, None, "certified: v_hat moves omega_2 per component per s"),
        Condition("omega2_printed", "thm:dist_observer_cao", "omega_2 > k_q / n (as printed; weaker, not certified)",
                  b.k_q / b.n, gains.omega2, None, "the paper's statement; implied by the row above"),
        Condition("omega1", "eq:observer_pos", "omega_1 > 0 (r_hat's sign law once v_hat = dq0)", 0.0, gains.omega1),
    ]
