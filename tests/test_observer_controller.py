"""Tier 1: the finite-time observer and the control law."""
import numpy as np
import pytest

from el_core.controller import ControllerGains, GainError, control_torque, reduce_consensus
from el_core.observer import EstimateSample, ObserverGains, observer_step
from el_core.trajectories import paper_trajectory


def run_observers(edges, steps, h=1e-3, gains=ObserverGains(1.0, 5.0), n=3, seed=0):
    """Agents 1..n on a fixed G_B (edges j->i), the paper leader as node 0; returns error history."""
    rng = np.random.default_rng(seed)
    est = {i: (tuple(rng.uniform(-1, 1, 2)), tuple(rng.uniform(-1, 1, 2))) for i in range(1, n + 1)}
    leader = paper_trajectory()
    errs = []
    for k in range(steps):
        t = k * h
        q0, dq0 = leader.position(t), leader.velocity(t)
        samples = {0: EstimateSample(q0, dq0), **{i: EstimateSample(*est[i]) for i in est}}
        errs.append(max(np.linalg.norm(np.subtract(est[i][0], q0)) + np.linalg.norm(np.subtract(est[i][1], dq0))
                        for i in est))
        est = {i: observer_step(est[i][0], est[i][1], [(5.0, samples[j]) for j, ti in edges if ti == i], gains, h)
               for i in est}
    return np.array(errs), est


def test_observer_reaches_leader_in_finite_time():
    errs, _ = run_observers([(0, 1), (1, 2), (2, 3), (3, 1)], steps=8000)
    assert errs[0] > 0.5
    # Within the sampled observer's residual (omega h chattering plus one period of lag per hop,
    # about 0.03 for a leader accelerating at 4 rad/s^2) after a finite time, and it stays there.
    reached = np.nonzero(errs < 0.05)[0]
    assert reached.size and reached[0] * 1e-3 < 2.0
    assert errs[reached[0]:].max() < 0.05
    assert errs[reached[0]:].max() < 0.02 * errs[0]


def test_observer_drifts_with_empty_graph():
    r, v = (0.2, -0.1), (0.5, 1.0)
    for _ in range(1000):
        r, v = observer_step(r, v, [], ObserverGains(1.0, 5.0), 1e-3)
    assert v == (0.5, 1.0)
    assert r == pytest.approx((0.2 + 0.5, -0.1 + 1.0), abs=1e-12)


def test_sign_law_by_hand():
    gains = ControllerGains(mu=1.5, eta=16.0, beta=25.0)
    cons = reduce_consensus([(5.0, (0.1, 0.2), (0.0, -0.1))], gains.mu, 2)
    q, dq, r, v = (0.3, 0.1), (0.2, 0.0), (0.0, 0.5), (0.0, 0.0)
    tau = control_torque(q, dq, r, v, cons, gains)
    lin = [-16 * 5 * ((0.3 - 0.1) + 1.5 * (0.2 - 0.0)), -16 * 5 * ((0.1 - 0.2) + 1.5 * (0.0 + 0.1))]
    s = [(0.3 - 0.0) + 1.5 * 0.2, (0.1 - 0.5) + 0.0]
    assert tau == pytest.approx((lin[0] - 25 * np.sign(s[0]), lin[1] - 25 * np.sign(s[1])), abs=1e-12)


def test_continuous_law_by_hand():
    gains = ControllerGains(mu=1.5, eta=16.0, beta=25.0, epsilon=0.5)
    cons = reduce_consensus([], gains.mu, 2)
    s = np.array([0.3, -0.4]) + 1.5 * np.array([0.0, 0.0])
    tau = control_torque((0.3, -0.4), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), cons, gains)
    assert tau == pytest.approx(tuple(-25 * s / (np.linalg.norm(s) + 0.5)), abs=1e-12)


@pytest.mark.parametrize("bad", [dict(mu=0.0), dict(eta=-1.0), dict(beta=float("nan")), dict(epsilon=0.0)])
def test_controller_gains_out_of_range_are_refused(bad):
    with pytest.raises(GainError):
        ControllerGains(**{**dict(mu=1.5, eta=16.0, beta=25.0), **bad})
