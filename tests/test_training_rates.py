"""Tests of training_rates (c1, c2 from the training trajectory).

Run: python -m pytest -q tests/test_training_rates.py
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rise_cbf.plants.models.paper_example import f_k_batch, f_k_jacobian
from rise_cbf.harness.training.training_rates import (
    TrainingRates,
    residual_along,
    training_rates,
    training_trajectory,
)

AMPLITUDE = 0.7
OMEGA = 3.0


def _line(n=4001, stop=2.0 * np.pi):
    """A trajectory x(t) = (t, 0.3) on a uniform grid."""
    t = np.linspace(0.0, stop, n)
    x = np.column_stack([t, np.full_like(t, 0.3)])
    return t, x


class _KnownResidual:
    """f_hat = f_k - a(x) with a(x) = (A sin(w x1), -A cos(w x1)), so along x = (t, .)
    d(t) = a(x(t)): ||d_dot|| = A w and ||d_ddot|| = A w^2 at every t."""

    def __init__(self, amplitude=AMPLITUDE, omega=OMEGA, offset=0.0):
        self.amplitude, self.omega, self.offset = amplitude, omega, offset

    def a(self, x):
        x = np.atleast_2d(x)
        w = self.omega * x[:, 0]
        return self.amplitude * np.column_stack([np.sin(w), -np.cos(w)])

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        return (f_k_batch(x[None, :]) - self.a(x) + self.offset)[0]


def test_analytic_residual_bounds():
    t, x = _line()
    r = training_rates(t, x, _KnownResidual())
    assert isinstance(r, TrainingRates)
    assert r.c1 == pytest.approx(AMPLITUDE * OMEGA, rel=1e-3)
    assert r.c2 == pytest.approx(AMPLITUDE * OMEGA ** 2, rel=1e-3)
    assert r.max_d_norm == pytest.approx(AMPLITUDE, rel=1e-9)
    assert r.with_model and r.n_samples == t.shape[0]


def test_negative_control_frequency_is_resolved():
    """Doubling the frequency doubles c1 and quadruples c2: an estimator that ignored
    d (or returned a fixed number) would fail here."""
    t, x = _line()
    slow = training_rates(t, x, _KnownResidual(omega=OMEGA))
    fast = training_rates(t, x, _KnownResidual(omega=2 * OMEGA))
    assert fast.c1 == pytest.approx(2 * slow.c1, rel=2e-3)
    assert fast.c2 == pytest.approx(4 * slow.c2, rel=2e-3)
    assert not fast.c1 == pytest.approx(slow.c1, rel=0.1)


def test_negative_control_perfect_and_biased_model():
    """f_hat = f_k gives c1 = c2 = 0; a constant bias on f_hat leaves them at 0 too,
    while f_hat = 0 (d = f_k, not constant along the line) does not."""
    t, x = _line()
    exact = training_rates(t, x, _KnownResidual(amplitude=0.0))
    biased = training_rates(t, x, _KnownResidual(amplitude=0.0, offset=2.5))
    none = training_rates(t, x, None)
    assert exact.c1 < 1e-9 and exact.c2 < 1e-6
    assert biased.c1 < 1e-9 and biased.c2 < 1e-5
    assert biased.max_d_norm == pytest.approx(2.5 * np.sqrt(2.0), rel=1e-12)
    assert none.c1 > 0.1 and not none.with_model


def test_bias_does_not_change_rates():
    t, x = _line()
    plain = training_rates(t, x, _KnownResidual())
    biased = training_rates(t, x, _KnownResidual(offset=-1.7))
    assert biased.c1 == pytest.approx(plain.c1, rel=1e-9)
    assert biased.c2 == pytest.approx(plain.c2, rel=1e-6)


def test_no_model_matches_jacobian_along_training_trajectory():
    """With f_hat = 0, c1 = max ||J_fk(x) x_dot||, computed here independently from the
    analytic Jacobian and the Euler increments of the trajectory."""
    t, x = training_trajectory()
    r = training_rates(t, x, None, spacing=1e-3)
    x_dot = np.diff(x, axis=0) / np.diff(t)[:, None]
    stride = 10  # every 10th state is enough for the maximum to 1e-2 relative
    exact = max(np.linalg.norm(f_k_jacobian(x[k]) @ x_dot[k]) for k in range(0, len(x_dot), stride))
    assert r.c1 == pytest.approx(exact, rel=1e-2)


def test_training_trajectory_shape():
    from rise_cbf.harness.training.secondary_model import TrainingSettings

    s = TrainingSettings(stop_time=2.0, n_samples=1000)
    t, x = training_trajectory(s)
    assert t.shape == (s.n_trajectory_points,) and x.shape == (s.n_trajectory_points, 2)
    assert t[1] - t[0] == pytest.approx(s.step)


def test_callable_and_batch_models_agree():
    class Batch(_KnownResidual):
        def evaluate_batch(self, x):
            return f_k_batch(x) - self.a(x)

    t, x = _line(n=501)
    a = training_rates(t, x, _KnownResidual())
    b = training_rates(t, x, Batch())
    assert a.c1 == pytest.approx(b.c1, rel=1e-12) and a.c2 == pytest.approx(b.c2, rel=1e-9)


def test_result_is_frozen():
    t, x = _line(n=101)
    r = training_rates(t, x, None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.c1 = 0.0


@pytest.mark.parametrize("times, states, match", [
    (np.zeros((5, 1)), np.zeros((5, 2)), "times: got shape"),
    (np.arange(5.0), np.zeros((5, 3)), "states: got shape"),
    (np.arange(5.0), np.zeros((4, 2)), "got 5 and 4 samples"),
    (np.arange(2.0), np.zeros((2, 2)), "at least 3"),
    (np.array([0.0, 1.0, np.nan]), np.zeros((3, 2)), "times: got non-finite"),
    (np.arange(3.0), np.array([[0.0, 0.0], [np.inf, 0.0], [0.0, 0.0]]), "states: got non-finite"),
    (np.array([0.0, 1.0, 3.0, 4.0]), np.zeros((4, 2)), "non-uniform"),
])
def test_bad_trajectory(times, states, match):
    with pytest.raises(ValueError, match=match) as err:
        training_rates(times, states, None)
    assert "expected" in str(err.value)


@pytest.mark.parametrize("spacing", [0.0, -1.0, float("nan"), float("inf"), True, "0.01"])
def test_bad_spacing(spacing):
    t, x = _line(n=11)
    with pytest.raises(ValueError, match="spacing: got .*expected"):
        training_rates(t, x, None, spacing=spacing)


def test_bad_model_outputs():
    t, x = _line(n=11)
    with pytest.raises(ValueError, match=r"model: got an output of shape \(3,\), expected \(2,\)"):
        training_rates(t, x, lambda s: np.zeros(3))
    with pytest.raises(ValueError, match="model: got non-finite outputs, expected"):
        training_rates(t, x, lambda s: np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="model: got int, expected a callable"):
        residual_along(x, 3)


def test_paper_summaries_get_both_kinds_of_c1_c2():
    from rise_cbf.harness.training.training_rates import add_training_rates

    summaries = [{"case": "dnn-rise", "secondary_model": True, "alpha": 8.0, "k_d": 2.0},
                 {"case": "rise", "secondary_model": False, "alpha": 8.0, "k_d": 2.0},
                 {"case": "stopped", "error": "interrupted"}]
    add_training_rates(summaries)
    dnn, no_dnn, stopped = summaries
    # the shipped DNN's fit error varies less along the training data than f_k itself
    assert 0.0 < dnn["c1_training"] < no_dnn["c1_training"]
    assert 0.0 < dnn["c2_training"] < no_dnn["c2_training"]
    assert no_dnn["c1_training"] == pytest.approx(2.83, abs=0.01)   # f_hat = 0: the paper says 2.2
    assert dnn["beta_required_training"] == pytest.approx(dnn["c1_training"] + dnn["c2_training"] / 6.0)
    assert stopped == {"case": "stopped", "error": "interrupted"}    # a run without a record: untouched
