"""The gain tool (scripts/el gains): the paper's inequalities on hand-computed cases, on the paper's
graphs, designed gains checked independently (the designed scenario's reference run: test_reference_claims.py)."""
import json
import math

import numpy as np
import pytest
import yaml

from el_core.graphs import lyapunov_gamma
from el_experiment.gain_design import (
    DesignOptions,
    Gains,
    GraphQuantities,
    NetworkBounds,
    analyse,
    beta_bound,
    corollary_required_b,
    corollary_terms,
    initial_bounds,
    lyapunov_constants,
    mu_thresholds,
    optimised_gamma,
    phi,
    vdot_a_bound,
)
from el_experiment.gains import analyse_scenario, damping_time_constant, physics_step_for
from el_experiment.scenario import ScenarioError, load_scenario, parse_scenario
from sysutil import el

# --- a case small enough to do by hand: two followers on a chain 0 -> 1 -> 2, weights 1, p = 1 ----------------
# L22 = [[1, 0], [-1, 1]]; with Gamma = I, X = [[2, -1], [-1, 2]], eigenvalues 1 and 3.
HAND_BOUNDS = NetworkBounds(n=2, p=1, k_m=1.0, k_M=2.0, k_C=0.5, k_g=1.0, k_zeta=1.0, k_p=1.0, k_q=1.0,
                            k_a=1.0, k_b=1.0)
HAND_GRAPH = GraphQuantities(1, np.array([[1.0, 0.0], [-1.0, 1.0]]), np.ones(2),
                             np.array([[2.0, -1.0], [-1.0, 2.0]]), 1.0, 3.0)
STAR_GRAPH = GraphQuantities(2, np.eye(2), np.ones(2), 2.0 * np.eye(2), 2.0, 2.0)   # 0 -> 1, 0 -> 2
OPTS = DesignOptions(delta_fraction=0.01, margin=0.1, inner_fraction=0.9)
HAND_GAINS = Gains(mu=3.0, eta=10.0, beta=5.0, omega2=1.0)


def test_hand_case_single_bounds():
    # xi = k_g + k_zeta + k_M k_q = 1 + 1 + 2 = 4; eq:cond_beta: (k_C k_p^2 + xi) / gamma_min = 4.5
    assert HAND_BOUNDS.xi == pytest.approx(4.0)
    assert beta_bound(HAND_BOUNDS, HAND_GRAPH) == pytest.approx(4.5)
    th = mu_thresholds(HAND_BOUNDS, HAND_GRAPH, delta=0.01)
    assert th["mu1"] == pytest.approx(math.sqrt(2.01 / 6.0))      # (k_M + delta) / (2 lambda_max)
    assert th["mu2"] == pytest.approx(math.sqrt(1.98))            # 2 gamma_min (k_m - delta) / lambda_min
    assert th["mu4"] == pytest.approx(2.0)                        # eq:cond_V_PD: 2 k_M / lambda_min = 4
    # phi = mu^2 eta lambda_min / 2 - mu k_C k_p - k_M = 45 - 1.5 - 2
    assert phi(HAND_BOUNDS, HAND_GRAPH, 3.0, 10.0) == pytest.approx(41.5)
    # eq:cond_mu_VdotA_ND right side: (2 k_C k_p)^2 / (2 eta lambda_min) + k_C X = 1 / 20 + X / 2
    assert vdot_a_bound(HAND_BOUNDS, HAND_GRAPH, 10.0, 16.0) == pytest.approx(0.05 + 8.0)


def test_hand_case_initial_condition_bounds():
    ib = initial_bounds(HAND_BOUNDS, HAND_GRAPH, eta=10.0, opts=OPTS)
    mu3 = 1.1 * math.sqrt(1.98)                 # mu_2* dominates mu_1*, with the 10 % margin
    mu3sq = 1.21 * 1.98
    rho1 = 10 * 3 - 0.5 * 2.01 / mu3sq
    rho2 = 0.25 * 10 * 1 - 0.5 * 0.99 / mu3sq
    sigma2 = 0.5 * 0.99 - 0.99 ** 2 / (mu3sq * 10 * 1)
    g_l = 0.5 * 2.01 - 2.01 ** 2 / (4 * mu3sq * 10 * 3)
    v_bar = 10 * 3 * 1 + 0.5 * 2.01 * 1 + 2.01 * 1 * 1 / mu3
    x1, y1 = math.sqrt(v_bar / rho2), math.sqrt(v_bar / sigma2)
    v_hat = 10 * 3 * x1 ** 2 + 0.5 * 2.01 * y1 ** 2 + 2.01 * x1 * y1 / mu3
    for got, want in ((ib.mu3, mu3), (ib.rho1, rho1), (ib.rho2, rho2), (ib.sigma2, sigma2), (ib.g_l, g_l),
                      (ib.v_bar_star, v_bar), (ib.x1, x1), (ib.y1, y1), (ib.v_hat_star, v_hat),
                      (ib.x_cal, math.sqrt(v_hat / rho2)), (ib.y_cal, math.sqrt(v_hat / sigma2)),
                      (ib.x_cal - ib.vartheta, 0.9 * x1), (ib.y_cal - ib.varepsilon, 0.9 * y1)):
        assert got == pytest.approx(want, rel=1e-12)
    # Part 3.2's requirements on vartheta, varepsilon: X - vartheta in (0, X_1), Y - varepsilon in (0, Y_1)
    assert 0 < ib.x_cal - ib.vartheta < ib.x1 <= ib.x_cal and 0 < ib.y_cal - ib.varepsilon < ib.y1 <= ib.y_cal


def test_hand_case_corollary_minimum_matches_a_brute_force_split():
    ib = initial_bounds(HAND_BOUNDS, HAND_GRAPH, eta=10.0, opts=OPTS)
    t = corollary_terms(HAND_BOUNDS, HAND_GRAPH, HAND_GAINS, ib)
    e = math.sqrt(2 * 1) * 5.0 + 0.5 * 1 + 4.0           # sqrt(n p) beta + k_C k_p^2 + xi
    assert (t.a, t.b, t.c, t.d, t.e, t.f) == pytest.approx((5.0, 41.5, 0.5, 1.0, e, 3.0 * e))
    s, y_in, x_cal = 0.9 * ib.x1, 0.9 * ib.y1, ib.x_cal
    a1 = np.linspace(e / s, 5.0, 400_001)[1:-1]
    need = (0.5 * x_cal + 1.0 / (4 * (5.0 - a1))
            + np.maximum((3 * e) ** 2 / (4 * (a1 * s ** 2 - e * s)), e ** 2 / (4 * a1 * y_in ** 2) + 3 * e / y_in))
    b_req, a1_best = corollary_required_b(t)
    assert b_req == pytest.approx(need.min(), rel=1e-6)
    assert a1_best == pytest.approx(a1[need.argmin()], rel=1e-3)
    assert t.b > b_req          # the hand gains meet the Corollary ...
    # ... and so p is positive on the region R = U u V (checked on a grid, not through the Corollary)
    # V is cut at x <= X: the Lemma's part of the construction holds there only (see gain_design)
    xs = np.geomspace(1e-3, x_cal, 600)
    ys = np.geomspace(1e-3, 50 * ib.y_cal, 600)
    u_x = np.linspace(x_cal - ib.vartheta, x_cal, 60)
    v_y = np.linspace(ib.y_cal - ib.varepsilon, ib.y_cal, 60)
    assert t.p(u_x[:, None], ys[None, :]).min() > 0
    assert t.p(xs[:, None], v_y[None, :]).min() > 0


def test_hand_case_decay_rate_and_switching_constants():
    gains = HAND_GAINS
    consts = {}
    for g in (HAND_GRAPH, STAR_GRAPH):
        ib = initial_bounds(HAND_BOUNDS, g, gains.eta, OPTS)
        lc = lyapunov_constants(HAND_BOUNDS, g, gains, ib)
        lam_min, lam_max = g.lambda_min, g.lambda_max
        gm = 0.99
        n_mu = 0.5 * np.array([[0.5 * 10 * lam_min, gm / 3], [gm / 3, gm]])
        l_mu = np.array([[10 * lam_max, 0.5 * 2.01 / 3], [0.5 * 2.01 / 3, 0.5 * 2.01]])

        def eig2(m):   # closed form for a symmetric 2 x 2
            mean, rad = (m[0, 0] + m[1, 1]) / 2, math.hypot((m[0, 0] - m[1, 1]) / 2, m[0, 1])
            return mean - rad, mean + rad
        a, bq = 0.5 * 10 * lam_min, phi(HAND_BOUNDS, g, 3.0, 10.0) - 0.5 * ib.x_cal
        a3 = eig2(np.array([[a, -0.5], [-0.5, bq]]))[0] / 3.0
        assert lc["c"] == pytest.approx(eig2(n_mu)[0], rel=1e-12)
        assert lc["d"] == pytest.approx(eig2(l_mu)[1], rel=1e-12)
        assert lc["a3"] == pytest.approx(a3, rel=1e-12)
        # a_3 is what Part 4 asks of it: dV/dt <= -mu^-1 g(x, y) <= -a_3 (x^2 + y^2) for x <= X
        x, y = np.meshgrid(np.linspace(0, ib.x_cal, 300), np.geomspace(1e-3, 1e3, 300))
        g_xy = a * x ** 2 + phi(HAND_BOUNDS, g, 3.0, 10.0) * y ** 2 - 0.5 * x * y ** 2 - 1.0 * x * y
        assert (g_xy / 3.0 - lc["a3"] * (x ** 2 + y ** 2)).min() >= -1e-9 * (x ** 2 + y ** 2).max()
        consts[g.index] = lc
    an = analyse(HAND_BOUNDS, [HAND_GRAPH, STAR_GRAPH], gains, OPTS, switching_period_s=1.0)
    kappa = max(c["d"] for c in consts.values()) / min(c["c"] for c in consts.values())
    lam = min(c["a3"] / c["d"] for c in consts.values())
    assert an.kappa == pytest.approx(kappa) and an.Lambda == pytest.approx(lam)
    assert an.min_dwell_s == pytest.approx(math.log(kappa) / lam)
    dwell = next(c for c in an.conditions if c.key == "dwell")
    assert not dwell.holds and dwell.required == pytest.approx(math.log(kappa) / lam)


def test_hand_case_conditions_report_what_holds_and_what_does_not():
    an = analyse(HAND_BOUNDS, [HAND_GRAPH], HAND_GAINS, OPTS)
    rows = {c.key: c for c in an.conditions}
    assert rows["beta"].holds and rows["mu4"].holds and rows["phi"].holds and rows["omega2"].holds
    # Without the leader's joint accelerations: k_q / sqrt(n) bounds each (the largest ||ddq0||).
    assert rows["omega2"].required == pytest.approx(1.0 / math.sqrt(2.0))
    assert rows["omega2_printed"].required == pytest.approx(0.5)        # k_q / n, as printed
    assert rows["omega2"].margin == pytest.approx(1.0 - 1.0 / math.sqrt(2.0))
    weak = analyse(HAND_BOUNDS, [HAND_GRAPH], Gains(mu=1.9, eta=10.0, beta=4.4, omega2=0.4), OPTS)
    rows = {c.key: c for c in weak.conditions}
    assert not rows["beta"].holds and not rows["mu4"].holds and not rows["omega2"].holds
    assert not weak.all_hold
    # eta below the proof's eta > 1 is a failing row, not an error
    low = {c.key: c for c in analyse(HAND_BOUNDS, [HAND_GRAPH], Gains(3.0, 0.5, 5.0, 1.0), OPTS).conditions}
    assert not low["eta"].holds and low["beta"].holds


# --- the paper's graphs, through the command line ---------------------------------------------------------------

@pytest.fixture(scope="module")
def paper_json(paper_path):
    res = el("gains", paper_path, "--json", timeout=120)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def _laplacian_block(edges, n, weight):
    """L22 from the scenario's edge lists, built here without the project's Digraph."""
    lap = np.zeros((n + 1, n + 1))
    for j, i in edges:
        lap[i, j] -= weight
        lap[i, i] += weight
    return lap[1:, 1:]


@pytest.mark.cli
def test_paper_graphs_gamma_gives_positive_definite_x_and_lambda_min_is_numpys(paper_json, paper_path):
    raw = yaml.safe_load(paper_path.read_text())
    for g, edges in zip(paper_json["graphs"], raw["graphs"]["sensing"]):
        l22 = _laplacian_block(edges, 5, raw["graphs"]["weight"])
        assert np.allclose(np.array(g["l22"]), l22)
        gamma = np.array(g["gamma"])
        assert gamma.min() > 0 and gamma.max() == pytest.approx(1.0)
        x = np.diag(gamma) @ l22 + l22.T @ np.diag(gamma)
        eig = np.linalg.eigvalsh(x)
        assert eig[0] > 0
        assert np.allclose(np.array(g["x"]), x)
        assert g["lambda_min_x"] == pytest.approx(eig[0], rel=1e-12)
        assert g["lambda_max_x"] == pytest.approx(eig[-1], rel=1e-12)
        # Qu's construction is feasible too, but the chosen Gamma is never worse for the bounds
        qu = lyapunov_gamma(l22)
        qu_eig = np.linalg.eigvalsh(np.diag(qu) @ l22 + l22.T @ np.diag(qu))[0]
        assert qu_eig > 0 and gamma.min() * eig[0] >= qu.min() * qu_eig * (1 - 1e-9)


@pytest.mark.cli
def test_paper_hand_tuned_gains_are_reported_against_the_bounds(paper_json, paper_path):
    rows = {(c["key"], c["graph"]): c for c in paper_json["conditions"]}
    beta = rows[("beta", 1)]
    b = paper_json["bounds"]
    assert beta["value"] == 25.0 and not beta["holds"]
    assert beta["required"] == pytest.approx((b["k_C"] * b["k_p"] ** 2 + b["xi"]) / paper_json["graphs"][0]["gamma_min"])
    assert rows[("omega2", None)]["holds"] and rows[("omega2", None)]["required"] == pytest.approx(b["k_q_joint"])
    assert rows[("omega2_printed", None)]["required"] == pytest.approx(b["k_q"] / 5)
    assert all(c["margin"] is not None and math.isfinite(c["margin"]) for c in paper_json["conditions"] if c["holds"])
    assert not rows[("gb_tree", None)]["holds"]          # G_B is empty on [10, 20): the paper's own stress test
    table = el("gains", paper_path, timeout=120)
    assert table.returncode == 0                          # violations are reported, not refused
    for label in ("eq:cond_beta", "eq:cond_V_PD", "eq:cond_mu_VdotA_ND", "cor:bounded_pd_function_2",
                  "thm:switch_stable", "thm:dist_observer_cao", "subsec:IC_bound"):
        assert label in table.stdout
    assert "do not hold" in table.stdout and "X_1 =" in table.stdout and "Y =" in table.stdout


# --- designed gains, checked without the design code -------------------------------------------------------------

def _random_h_eigen_range(sc, gains, gamma, x, rng, draws=300):
    """Eigenvalues of H_mu(q) (eq:V_01_quad) for random poses q of every arm: min and max."""
    n = len(sc.agents)
    lo, hi = math.inf, -math.inf
    xk = np.kron(x, np.eye(2))
    for _ in range(draws):
        m = np.zeros((2 * n, 2 * n))
        for k, a in enumerate(sc.agents):
            m[2 * k:2 * k + 2, 2 * k:2 * k + 2] = gamma[k] * a.model.mass_matrix(rng.uniform(-math.pi, math.pi, 2))
        h = np.block([[0.5 * gains.eta * xk, 0.5 * m / gains.mu], [0.5 * m / gains.mu, 0.5 * m]])
        e = np.linalg.eigvalsh(h)
        lo, hi = min(lo, e[0]), max(hi, e[-1])
    return lo, hi


@pytest.mark.parametrize("generated", [False, True], ids=["paper", "generated8"])
def test_designed_gains_satisfy_every_condition_they_were_designed_for(generated, paper_path):
    if generated:
        raw = yaml.safe_load(paper_path.read_text())
        for key in ("agents", "graphs"):
            raw.pop(key)
        raw["generate"] = {"agents": 8, "seed": 11}
        sc = parse_scenario(raw, "generated8")
    else:
        sc = load_scenario(paper_path)
    from el_experiment.gains import design_gains, scenario_theory
    theory = scenario_theory(sc)
    b, graphs = theory.bounds, theory.graphs
    gains = design_gains(sc, theory)
    an, _ = analyse_scenario(sc, gains, theory)
    designed_for = {"eta", "beta", "mu4", "mu3", "rho", "sigma", "phi", "vdot_a", "p_pd", "omega2"}
    assert all(c.holds for c in an.conditions if c.key in designed_for), \
        [c.as_dict() for c in an.conditions if c.key in designed_for and not c.holds]
    rng = np.random.default_rng(5)
    for g, pg in zip(graphs, an.per_graph):
        # Recomputed here from the scenario and numpy, not through the module's formulas:
        l22 = sc.topology.sensing[g.index - 1].l22()
        x = np.diag(g.gamma) @ l22 + l22.T @ np.diag(g.gamma)
        lam = np.linalg.eigvalsh(x)
        assert gains.beta > (b.k_C * b.k_p ** 2 + b.k_g + b.k_zeta + b.k_M * b.k_q) / g.gamma.min()
        assert gains.mu > math.sqrt(2 * b.k_M / lam[0])
        phi_here = 0.5 * gains.mu ** 2 * gains.eta * lam[0] - gains.mu * b.k_C * b.k_p - b.k_M
        assert phi_here > (2 * b.k_C * b.k_p) ** 2 / (2 * gains.eta * lam[0]) + b.k_C * pg["x_cal"]
        # p of eq:Vdot_bound_T1 is positive on U and on V with x <= X (where the proof uses it: S),
        # on a grid, not through the Corollary's split
        e = math.sqrt(2 * len(sc.agents)) * gains.beta + b.k_C * b.k_p ** 2 + b.xi
        f = gains.mu * e

        def p(xq, yq, lam=lam, phi_here=phi_here, e=e, f=f):
            return (0.5 * gains.eta * lam[0] * xq ** 2 + phi_here * yq ** 2 - b.k_C * xq * yq ** 2
                    - 2 * b.k_C * b.k_p * xq * yq - e * xq - f * yq)
        x_cal, y_cal = pg["x_cal"], pg["y_cal"]
        ys = np.geomspace(1e-6, 100 * y_cal, 800)
        xs = np.geomspace(1e-6, x_cal, 800)
        assert p(np.linspace(x_cal - pg["vartheta"], x_cal, 80)[:, None], ys[None, :]).min() > 0
        assert p(xs[:, None], np.linspace(y_cal - pg["varepsilon"], y_cal, 80)[None, :]).min() > 0
        # L_mu > H_mu(q) > N_mu: H's eigenvalues over random poses stay within [c_j, d_j]
        lo, hi = _random_h_eigen_range(sc, gains, g.gamma, x, rng, draws=100)
        assert pg["c"] <= lo and hi <= pg["d"]


def test_optimised_gamma_is_feasible_on_random_graphs():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(2, 9))
        adj = np.zeros((n + 1, n + 1))
        for node in range(1, n + 1):                     # a spanning tree from the leader ...
            adj[node, rng.integers(0, node)] = rng.uniform(0.5, 5)
        for _ in range(n):                               # ... plus random follower edges
            i, j = rng.integers(1, n + 1, size=2)
            if i != j:
                adj[i, j] = rng.uniform(0.5, 5)
        lap = np.diag(adj.sum(axis=1)) - adj
        l22 = lap[1:, 1:]
        gamma = optimised_gamma(l22)
        x = np.diag(gamma) @ l22 + l22.T @ np.diag(gamma)
        assert gamma.max() == pytest.approx(1.0) and gamma.min() > 0
        assert np.linalg.eigvalsh(x)[0] > 0


@pytest.mark.cli
def test_design_writes_a_runnable_copy_and_refuses_to_overwrite(tmp_path, paper_path):
    out = tmp_path / "paper_designed.yaml"
    res = el("gains", paper_path, "--design", "--out", out, timeout=120)
    assert res.returncode == 0, res.stderr
    assert str(out) in res.stdout
    designed, original = yaml.safe_load(out.read_text()), yaml.safe_load(paper_path.read_text())
    changed = {k for k in original if original[k] != designed.get(k)}
    assert changed <= {"name", "description", "controller", "observer", "physics_step_s", "expect_claims"}
    sc, sc0 = load_scenario(out), load_scenario(paper_path)
    gains = Gains(sc.controller.mu, sc.controller.eta, sc.controller.beta, sc.observer.omega2)
    assert (gains.mu, gains.eta, gains.beta) != (1.5, 16.0, 25.0)
    # the stiffer designed damping gets a physics step that resolves it as the reference experiment does
    assert sc.period_ns % sc.substeps == 0
    assert sc.physics_step_s <= 0.75 * damping_time_constant(sc0, gains) + 1e-15
    assert sc0.physics_step_s <= 0.75 * damping_time_constant(sc0, Gains(1.5, 16.0, 25.0, 5.0))
    assert physics_step_for(sc0, Gains(1.5, 16.0, 25.0, 5.0)) == sc0.physics_step_s
    again = el("gains", paper_path, "--design", "--out", out, timeout=120)
    assert again.returncode == 2 and "exists already" in again.stderr


def test_theory_block_overrides_k_a_k_b_and_is_checked(paper_path):
    raw = yaml.safe_load(paper_path.read_text())
    raw["theory"] = {"k_a": 20.0, "k_b": 30.0}
    an, source = analyse_scenario(parse_scenario(raw, "theory.yaml"))
    assert (an.bounds.k_a, an.bounds.k_b) == (20.0, 30.0) and source["k_a"] == "scenario theory.k_a"
    raw["theory"] = {"k_a": -1.0}
    with pytest.raises(ScenarioError, match=r"theory.yaml: theory.k_a: must be positive"):
        parse_scenario(raw, "theory.yaml")
    raw["theory"] = {"kappa": 1.0}
    with pytest.raises(ScenarioError, match=r"theory.kappa: unknown key"):
        parse_scenario(raw, "theory.yaml")


# The designed gains' 40 s reference run is checked in test_reference_claims.py, beside the others.


def test_the_observer_is_certified_above_the_leaders_joint_acceleration_not_the_printed_bound(paper_path):
    """omega_2 = 2.5 satisfies the paper's printed omega_2 > k_q / n (1.67) but not the proof's
    need, the largest |ddq0| of a joint (3.72): refused; 3.75 is certified. Reference runs confirm
    both sides (tests/test_theory_studies.py, the gain study)."""
    raw = yaml.safe_load(paper_path.read_text())
    for omega2, certified in ((2.5, False), (3.75, True)):     # either side of the corrected bound
        raw["observer"]["omega2"] = omega2
        rows = {c.key: c for c in analyse_scenario(parse_scenario(raw, f"omega2 = {omega2}"))[0].conditions}
        assert rows["omega2_printed"].holds and rows["omega2"].required == pytest.approx(3.7243, abs=1e-3)
        assert rows["omega2"].holds is certified, omega2
