"""Verdicts on synthetic records: they must pass and fail where they should."""
import numpy as np
import pytest

from rise_cbf.harness.runs.verdicts import identification_verdict, qp_health, safety_verdict, settle_time


def test_safety_verdict_finds_max_and_time():
    t = np.linspace(0, 1, 11)
    b = np.full((11, 4), -0.5)
    b[7, 2] = -0.001
    v = safety_verdict(t, b)
    assert v.safe and v.max_barrier == -0.001 and v.t_max_barrier == pytest.approx(0.7) and v.barrier_index == 3


def test_safety_verdict_negative_control():
    t = np.linspace(0, 1, 11)
    b = np.full((11, 4), -0.5)
    b[3, 0] = 1e-9
    assert not safety_verdict(t, b).safe


def test_nan_barrier_is_unsafe_not_silent():
    t = np.linspace(0, 1, 3)
    b = np.array([[-1.0], [np.nan], [-1.0]])
    v = safety_verdict(t, b)
    assert not v.safe and np.isnan(v.max_barrier)


def test_envelope_and_floor_on_synthetic_decay():
    t = np.arange(0, 10, 1e-3)
    norm = np.maximum(0.9 * np.exp(-t), 1e-3)        # decays inside the envelope, then a floor
    d = np.stack([norm, np.zeros_like(norm)], axis=1)
    v = identification_verdict(t, d, 0.5 * norm, rate=1.0, tolerance=0.01)
    assert v.envelope_holds and v.identified
    assert v.dtilde_floor == pytest.approx(1e-3)
    assert v.settle_time == pytest.approx(np.log(90), abs=2e-3)


def test_envelope_negative_control_too_slow():
    t = np.arange(0, 10, 1e-3)
    d = np.stack([np.exp(-0.5 * t), np.zeros_like(t)], axis=1)   # rate 0.5 < lambda = 1
    v = identification_verdict(t, d, np.zeros_like(t), rate=1.0)
    assert not v.envelope_holds and v.worst_envelope_ratio > 2


def test_settle_time_none_when_last_sample_above():
    t = np.arange(5.0)
    assert settle_time(t, np.array([1, 0, 0, 0, 1.0]), 0.5) is None
    assert settle_time(t, np.array([1, 1, 0, 0, 0.0]), 0.5) == 2.0


def test_qp_health_counts():
    h = qp_health(np.array([1, 1, 2, 3, 1]), np.array([0, 1e-10, 0.5, 0.1, 0]), np.array([0, 0, 0.5, 0.1, 0]))
    assert h.qp_failures == 2 and h.qp_status_counts == {"optimal": 3, "infeasible": 1, "inaccurate": 1}
    assert h.qp_max_residual == 0.5 and h.max_slack == 0.5
