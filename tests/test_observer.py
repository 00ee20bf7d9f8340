"""The RISE observer on known disturbances: rate (8), and the beta = 0 negative control."""
import numpy as np
import pytest

from rise_cbf.harness.runs.verdicts import identification_verdict
from rise_cbf.rise_cbf_filter.observer import RiseObserver, direction
from rise_cbf.rise_cbf_filter.rates import convergence_rate


def simulate(disturbance, alpha=8.0, k_d=2.0, beta=1.5, h=1e-4, stop=8.0, x0=(0.3, -0.2)):
    """Open loop xdot = d(t) (f = 0, u = 0): the observer must identify d(t)."""
    obs = RiseObserver(2, alpha, k_d, beta)
    n = int(round(stop / h))
    t = np.arange(n) * h
    x = np.array(x0, dtype=float)
    obs.start(x)
    d_tilde = np.empty((n, 2))
    xt = np.empty(n)
    for k in range(n):
        d = disturbance(t[k])
        d_hat = obs.estimate(x)
        d_tilde[k] = d - d_hat
        xt[k] = np.linalg.norm(obs.x_tilde)
        obs.advance(np.zeros(2), h)
        x = x + h * d
    return t, d_tilde, xt


def test_direction_is_exactly_as_defined():
    assert np.array_equal(direction(np.zeros(3)), np.zeros(3))
    np.testing.assert_allclose(direction(np.array([3.0, 4.0])), [0.6, 0.8])


def test_start_sets_x_hat_to_x0_and_d_hat_to_d_hat0():
    obs = RiseObserver(2, 8.0, 2.0, 1.0)
    obs.start(np.array([1.0, 2.0]), np.array([0.5, -0.5]))
    np.testing.assert_array_equal(obs.estimate(np.array([1.0, 2.0])), [0.5, -0.5])
    np.testing.assert_array_equal(obs.x_tilde, [0.0, 0.0])


def test_integral_form_by_hand():
    """One step of the integral form, computed by hand."""
    obs = RiseObserver(1, alpha=8.0, k_d=2.0, beta=1.5)
    obs.start(np.array([0.0]))
    obs.estimate(np.array([0.0]))
    obs.advance(np.array([1.0]), 0.1)            # x_hat = 0 + 0.1 * (1 + 0 + 0) = 0.1
    d_hat = obs.estimate(np.array([0.0]))        # x_tilde = -0.1
    # d_hat = k_d x_tilde + integral(0) = -0.2
    np.testing.assert_allclose(d_hat, [-0.2])
    obs.advance(np.array([0.0]), 0.1)
    # integral = 0.1 * ((2*8 + 1) * -0.1 + 1.5 * -1) = -0.32
    np.testing.assert_allclose(obs.integral, [-0.32])


def test_constant_disturbance_converges_at_rate_8():
    rate = convergence_rate(8.0, 2.0)
    assert rate == 1.0
    t, dt, xt = simulate(lambda t: np.array([0.8, -0.5]), beta=0.5)
    v = identification_verdict(t, dt, xt, rate, tolerance=5e-3)
    assert v.envelope_holds and v.worst_envelope_ratio <= 1.0 + v.envelope_rtol
    assert v.xtilde_bound_met
    # discrete time: the error stops decaying at a floor of order beta h (here ~1.6e-3)
    assert v.final_dtilde < 5e-3 and v.dtilde_floor < 5e-3
    # and the decay is really exponential: at t = 3 s the error is below the envelope
    k = int(3.0 / 1e-4)
    assert np.linalg.norm(dt[k]) <= v.dtilde0 * np.exp(-rate * 3.0)


def test_time_varying_disturbance_identified_when_7_holds():
    # d = (sin t, cos 2t): c1 = ||d_dot|| <= sqrt(1 + 4), c2 <= sqrt(1 + 16); (7) needs beta > 2.24 + 4.13/6
    d = lambda t: np.array([np.sin(t), np.cos(2.0 * t)])
    t, dt, xt = simulate(d, beta=3.5, stop=10.0)
    v = identification_verdict(t, dt, xt, 1.0, tolerance=0.02)
    assert v.envelope_holds, v
    assert v.settle_time is not None and v.settle_time < 6.0


def test_negative_control_beta_zero_misses_envelope():
    """beta = 0 on a disturbance with nonzero derivative: the envelope must fail."""
    d = lambda t: np.array([np.sin(t), np.cos(2.0 * t)])
    t, dt, xt = simulate(d, beta=0.0, stop=10.0)
    v = identification_verdict(t, dt, xt, 1.0, tolerance=0.02)
    assert not v.envelope_holds
    assert v.worst_envelope_ratio > 1.5
    assert not v.identified


def test_state_round_trip():
    obs = RiseObserver(2, 8.0, 2.0, 1.5)
    obs.start(np.array([0.1, 0.2]))
    obs.estimate(np.array([0.2, 0.1]))
    obs.advance(np.array([1.0, 1.0]), 0.01)
    saved = obs.get_state()
    a = obs.estimate(np.array([0.3, 0.3])).copy()
    obs.set_state(saved)
    b = obs.estimate(np.array([0.3, 0.3]))
    np.testing.assert_array_equal(a, b)
