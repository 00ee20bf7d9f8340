"""Rate (8), gain condition (7), the two d_UB forms, chi, and the c1/c2 estimator."""
import math

import numpy as np
import pytest

from rise_cbf.rise_cbf_filter.bounds import chi, disturbance_bound
from rise_cbf.rise_cbf_filter.config import BoundForm
from rise_cbf.rise_cbf_filter.rates import convergence_rate, estimate_derivative_bounds, gain_condition_met, required_beta


def test_rate_8():
    assert convergence_rate(8.0, 2.0) == 1.0
    assert convergence_rate(2.0, 5.0) == 0.5


def test_gain_condition_7_paper_numbers():
    # paper, with DNN: c1 = 0.54, c2 = 4.02, alpha - k_d = 6 -> 1.21 (the paper prints 1.19)
    assert required_beta(0.54, 4.02, 8.0, 2.0) == pytest.approx(0.54 + 4.02 / 6.0)
    # without DNN: 2.2 + 15 / 6 = 4.7
    assert required_beta(2.2, 15.0, 8.0, 2.0) == pytest.approx(4.7)
    assert gain_condition_met(6.0, 2.2, 15.0, 8.0, 2.0)
    assert gain_condition_met(1.5, 0.54, 4.02, 8.0, 2.0)


def test_gain_condition_negative_control_beta_too_small():
    assert not gain_condition_met(1.5, 2.2, 15.0, 8.0, 2.0)
    assert not gain_condition_met(4.7, 2.2, 15.0, 8.0, 2.0)  # strict inequality


def test_max_one_in_7():
    # alpha - k_d < 1: the denominator is 1
    assert required_beta(1.0, 3.0, 2.0, 1.5) == pytest.approx(4.0)


def test_bound_forms():
    assert disturbance_bound(0.0, 3.0, 1.0, BoundForm.THEOREM) == 6.0
    assert disturbance_bound(2.0, 3.0, 1.0, BoundForm.THEOREM) == pytest.approx(6.0 * math.exp(-2.0))
    assert disturbance_bound(0.0, 3.0, 1.0, BoundForm.FLOORED, 0.01) == 3.0
    assert disturbance_bound(1.0, 3.0, 1.0, BoundForm.FLOORED, 0.01) == pytest.approx(3.0 * math.exp(-1.0))
    assert disturbance_bound(20.0, 3.0, 1.0, BoundForm.FLOORED, 0.01) == 0.01


def test_chi_by_hand():
    grad = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    d_hat = np.array([0.5, -0.25])
    # row 1: min(3*1, -0.5 + 0.1*1) = -0.4; row 2: min(3, 0.5 + 0.1) = 0.6; row 3: min(6, -0.5 + 0.2) = -0.3
    np.testing.assert_allclose(chi(grad, d_hat, 0.1, 3.0), [-0.4, 0.6, -0.3])
    # large d_UB: capped by d_bar ||grad B_i||
    np.testing.assert_allclose(chi(grad, d_hat, 10.0, 3.0), [3.0, 3.0, 6.0])


def test_derivative_bounds_of_a_sinusoid():
    h = 1e-4
    t = np.arange(0, 10, h)
    d = np.stack([2.0 * np.sin(3.0 * t), np.zeros_like(t)], axis=1)
    b = estimate_derivative_bounds(t, d, spacing=0.01)
    assert b.c1 == pytest.approx(6.0, rel=1e-3)
    assert b.c2 == pytest.approx(18.0, rel=1e-3)
    assert b.spacing == pytest.approx(0.01)


def test_derivative_bounds_noise_amplification_documented():
    """Noise of size e shows in c2 as about 4 e / spacing^2: a one-sample stride is useless."""
    rng = np.random.default_rng(0)
    h = 1e-4
    t = np.arange(0, 2, h)
    d = np.sin(t)[:, None] + 1e-6 * rng.standard_normal((len(t), 1))
    fine = estimate_derivative_bounds(t, d, spacing=h)
    coarse = estimate_derivative_bounds(t, d, spacing=0.01)
    assert fine.c2 > 100.0          # noise dominated
    assert coarse.c2 == pytest.approx(1.0, abs=0.1)


@pytest.mark.parametrize("bad, match", [
    (dict(t=np.array([0.0, 1.0]), d=np.zeros((2, 1))), "at least 3"),
    (dict(t=np.array([0.0, 1.0, 3.0]), d=np.zeros((3, 1))), "uniform"),
    (dict(t=np.arange(3.0), d=np.array([[0.0], [np.nan], [0.0]])), "non-finite"),
    (dict(t=np.arange(3.0), d=np.zeros((4, 1))), "shapes"),
])
def test_derivative_bounds_bad_input(bad, match):
    with pytest.raises(ValueError, match=match):
        estimate_derivative_bounds(**bad)
