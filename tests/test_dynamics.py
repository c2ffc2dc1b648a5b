"""Tier 1: the arm model's structural properties and the integrator."""
import math

import numpy as np
import pytest

from el_core.controller import ConsensusInput, ControllerGains, control_torque
from el_core.follower import fused_applies, generic_substeps, two_link_sign_substeps
from el_core.models import TwoLinkArm
from el_core.plant import SinusoidalDisturbance, semi_implicit_euler_step
from el_experiment.scenario import load_scenario

ARMS = [a.model for a in load_scenario(__import__("conftest").SCENARIOS / "paper.yaml").agents]


@pytest.mark.parametrize("arm", ARMS, ids=[f"agent{i + 1}" for i in range(len(ARMS))])
def test_mass_matrix_symmetric_positive_definite(arm):
    rng = np.random.default_rng(1)
    for q in rng.uniform(-math.pi, math.pi, size=(500, 2)):
        m = arm.mass_matrix(q)
        assert np.array_equal(m, m.T)
        assert np.linalg.eigvalsh(m)[0] > 0


@pytest.mark.parametrize("arm", ARMS, ids=[f"agent{i + 1}" for i in range(len(ARMS))])
def test_mdot_minus_2c_is_skew(arm):
    """Property P3, with dM/dt from a central difference along the motion (independent of C)."""
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(300):
        q = rng.uniform(-math.pi, math.pi, 2)
        dq = rng.uniform(-5, 5, 2)
        mdot = (arm.mass_matrix(q + h * dq) - arm.mass_matrix(q - h * dq)) / (2 * h)
        n = mdot - 2 * arm.coriolis(q, dq)
        assert np.allclose(n, -n.T, atol=1e-6)


def test_acceleration_matches_matrix_form():
    arm = ARMS[3]
    rng = np.random.default_rng(3)
    for _ in range(100):
        q, dq, u = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
        expected = np.linalg.solve(arm.mass_matrix(q), u - arm.coriolis(q, dq) @ dq - arm.gravity(q))
        assert np.allclose(arm.acceleration(*q, *dq, *u), expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("arm", ARMS[:2] + ARMS[3:4])
def test_free_arm_without_gravity_keeps_its_energy(arm):
    """Unforced, undisturbed, g = 0: energy stays within 0.1 % over 10 s of 0.1 ms steps."""
    free = TwoLinkArm(arm.m1, arm.m2, arm.l1, arm.l2, arm.lc1, arm.lc2, arm.I1, arm.I2, g=0.0)
    q, dq = (0.3, -0.7), (1.5, -2.0)
    e0 = free.energy(q, dq)
    zero = SinusoidalDisturbance.none()(0.0)
    worst = 0.0
    for _ in range(100_000):
        q, dq = semi_implicit_euler_step(free, q, dq, (0.0, 0.0), zero, 1e-4)
        worst = max(worst, abs(free.energy(q, dq) - e0))
    assert worst < 1e-3 * e0


def test_paper_disturbance_is_sin_and_cos_of_0_1_i_t():
    z = SinusoidalDisturbance.paper(3)
    t = 2.7
    assert z(t) == pytest.approx((math.sin(0.3 * t), math.cos(0.3 * t)), abs=1e-15)


@pytest.mark.parametrize("arm", ARMS, ids=[f"agent{i + 1}" for i in range(len(ARMS))])
def test_inertia_bounds_enclose_every_pose_and_are_attained(arm):
    """P2: k_m <= eig M(q) <= k_M for any q, with equality at q2 = 0 or pi (the search's argument)."""
    k_m, k_M = arm.inertia_eigen_bounds()
    rng = np.random.default_rng(7)
    eig = np.array([np.linalg.eigvalsh(arm.mass_matrix(q)) for q in rng.uniform(-10, 10, size=(2000, 2))])
    assert eig[:, 0].min() >= k_m - 1e-12 and eig[:, 1].max() <= k_M + 1e-12
    ends = [np.linalg.eigvalsh(arm.mass_matrix((0.3, q2))) for q2 in (0.0, math.pi)]
    assert k_m == pytest.approx(min(e[0] for e in ends), rel=1e-12)
    assert k_M == pytest.approx(max(e[1] for e in ends), rel=1e-12)


@pytest.mark.parametrize("arm", ARMS, ids=[f"agent{i + 1}" for i in range(len(ARMS))])
def test_coriolis_and_gravity_bounds_hold_and_are_tight(arm):
    """P4: ||C(q, dq)|| <= k_C ||dq|| and ||g(q)|| <= k_g everywhere, and neither bound is loose."""
    k_c, k_g = arm.coriolis_bound(), arm.gravity_bound()
    rng = np.random.default_rng(8)
    ratios, grav = [], []
    for _ in range(3000):
        q = rng.uniform(-math.pi, math.pi, 2)
        dq = rng.normal(size=2)
        ratios.append(np.linalg.norm(arm.coriolis(q, dq), 2) / np.linalg.norm(dq))
        grav.append(np.linalg.norm(arm.gravity(q)))
    assert max(ratios) <= k_c and max(grav) <= k_g + 1e-12
    assert max(ratios) > 0.97 * k_c          # random directions come within 3 % of the bound
    assert np.linalg.norm(arm.gravity((0.0, 0.0))) == pytest.approx(k_g, rel=1e-12)


def _composed_substeps(arm, dist, q, dq, r_hat, v_hat, consensus, gains, t_k, dt, substeps):
    """One period from the separate functions: control law, disturbance, integrator step."""
    impulse = [0.0, 0.0]
    for s in range(substeps):
        tau = control_torque(q, dq, r_hat, v_hat, consensus, gains)
        q, dq = semi_implicit_euler_step(arm, q, dq, tau, dist(t_k + s * dt), dt)
        impulse = [impulse[0] + tau[0], impulse[1] + tau[1]]
    return q, dq, (impulse[0], impulse[1])


@pytest.mark.parametrize("arm", ARMS, ids=[f"agent{i + 1}" for i in range(len(ARMS))])
def test_fused_period_is_the_composed_functions_bit_for_bit(arm):
    """The agent's fused physics loop (the paper's arm under the sign law) gives exactly the bits
    of control_torque, the disturbance and semi_implicit_euler_step composed, also on the sign
    law's switching surface (s = 0) and with no G_A neighbour (weight sum 0)."""
    rng = np.random.default_rng(7)
    gains = ControllerGains(mu=1.5, eta=16.0, beta=25.0)
    for trial in range(300):
        q = tuple(rng.normal(size=2))
        dq = tuple(rng.normal(scale=3.0, size=2))
        r_hat, v_hat = tuple(rng.normal(size=2)), tuple(rng.normal(size=2))
        if trial % 5 == 0:
            r_hat, v_hat = q, dq   # s = 0 at the first physics step
        consensus = ConsensusInput(0.0 if trial % 7 == 0 else float(rng.uniform(0, 3)), tuple(rng.normal(size=2)))
        dist = SinusoidalDisturbance.paper(1 + trial % 5)
        t_k = float(rng.uniform(0, 40))
        args = (arm, dist, q, dq, r_hat, v_hat, consensus, gains, t_k, 1e-4, 10)
        assert fused_applies(arm, dist, gains)
        assert two_link_sign_substeps(*args) == _composed_substeps(*args) == generic_substeps(*args)
    assert not fused_applies(arm, dist, ControllerGains(mu=1.5, eta=16.0, beta=25.0, epsilon=0.1))
