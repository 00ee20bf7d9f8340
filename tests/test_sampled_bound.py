"""The sampled-data extension (issue 10): the 'sampled' bound form, the observer's step
limits and matched integrator, the online monitor, time-varying barriers.

In-process loops on the paper's Sec. V system (Euler plant, as the paper simulates) and
on small systems of their own; the FMU-level checks are in test_harness_sampled_options.py.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from rise_cbf.plants.models.paper_example import f_k, nominal_tracker
from rise_cbf.rise_cbf_filter.barrier import Barrier
from rise_cbf.rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf.rise_cbf_filter.observer import euler_step_limit, matched_coefficients
from rise_cbf.rise_cbf_filter.safety_filter import SafetyFilter, StepTimingError
from rise_cbf.rise_cbf_filter.system import DescriptionError, SystemDescription, load_description, validate_description

from golden_records import PAPER, paper_filter


def paper_loop(filt, stop_time, h=1e-4, x0=(0.0, 0.0), gain=5.0, jacobi=False, sigma=0.0, seed=0):
    """The paper's Euler loop x+ = x + h (f_k(x) + u); Jacobi: the plant applies u_k-1 and
    the filter sees u_nom_k-1. Returns (max over t of max_i B_i(x_true), list of steps)."""
    rng = np.random.default_rng(seed)
    x = np.array(x0, dtype=float)
    u_applied = np.zeros(2)
    u_nom_prev = nominal_tracker(0.0, x, gain)
    worst, steps = -math.inf, []
    for k in range(int(round(stop_time / h))):
        t = k * h
        xm = x + rng.normal(0.0, sigma, 2) if sigma else x
        u_nom = nominal_tracker(t, xm, gain)
        st = filt.step(t, xm, u_nom_prev if jacobi else u_nom, h)
        u_nom_prev = u_nom
        steps.append(st)
        worst = max(worst, float(np.max(np.abs(x))) - 1.0)
        x = x + h * (f_k(x) + (u_applied if jacobi else st.u))
        u_applied = st.u
    return worst, steps


# --- the sampled bound ----------------------------------------------------------------------

def test_measured_disturbance_is_exact_for_an_euler_plant():
    """d_m = (x_k - x_k-1)/h - f(x_k-1) - u_k-1 equals d(x_k-1) for the Euler plant, so
    d_residual = ||d(x_k-1) - d_hat_k|| to rounding."""
    filt = paper_filter(bound_form="sampled")
    model = load_description(PAPER)
    p = model.bound_params({})
    x, h = np.array([0.2, 0.1]), 1e-3
    prev = None
    for k in range(400):
        t = k * h
        st = filt.step(t, x, nominal_tracker(t, x, 5.0), h)
        if prev is not None:
            d_prev = f_k(prev) - model.known_drift(0.0, prev, p)
            assert st.d_residual == pytest.approx(float(np.linalg.norm(d_prev - st.d_hat)), abs=1e-9)
        prev = x.copy()
        x = x + h * (f_k(x) + st.u)


def test_sampled_bound_never_exceeds_d_bar_bound_and_is_tighter_than_floored():
    filt = paper_filter(bound_form="sampled")
    _, steps = paper_loop(filt, 3.0, h=1e-3)
    d_ub = np.array([s.d_ub for s in steps])
    d_hat = np.array([np.linalg.norm(s.d_hat) for s in steps])
    assert d_ub[0] == 3.0  # nothing measured yet: d_bar
    assert np.all(d_ub <= 3.0 + d_hat + 1e-15)
    floored = np.array([s.d_ub for s in paper_loop(paper_filter(), 3.0, h=1e-3)[1]])
    assert np.mean(d_ub[500:]) < 0.5 * np.mean(floored[500:])


def test_no_dnn_low_beta_sampled_safe_where_floored_is_not():
    """The issue's negative control: without the DNN and with beta = 1.5 the floored
    bound (d_UB at its 0.01 floor) lets the state out; the sampled bound does not."""
    floored, _ = paper_loop(paper_filter(secondary_model=False), 20.0, h=2e-4)
    sampled, _ = paper_loop(paper_filter(secondary_model=False, bound_form="sampled"), 20.0, h=2e-4)
    assert floored > 0.0
    assert -0.003 <= sampled <= 0.0


def _bound_violations(filt, stop_time, h, sigma, seed=0):
    """Samples where the true ||d(x_k) - d_hat_k|| exceeds the d_UB_k in use (no secondary
    model: d = f_k), in the paper's Euler loop with measurement noise sigma."""
    rng = np.random.default_rng(seed)
    x = np.zeros(2)
    violations = 0
    for k in range(int(round(stop_time / h))):
        t = k * h
        xm = x + rng.normal(0.0, sigma, 2)
        st = filt.step(t, xm, nominal_tracker(t, xm, 5.0), h)
        if np.linalg.norm(f_k(x) - st.d_hat) > st.d_ub:
            violations += 1
        x = x + h * (f_k(x) + st.u)
    return violations


def test_sampled_bound_with_zero_lipschitz_and_noise_is_violated_under_noise():
    """Negative control: with L_d = 0 and no noise term, under sensor noise the measured
    residual alone does not bound ||d - d_hat|| (the noise can cancel it at a sample, and
    d moves between samples): d_UB_k < ||d(x_k) - d_hat_k|| at many samples. With the
    declared L_d and noise bound it never is."""
    sigma, h = 2e-5, 2e-4
    bad = _bound_violations(paper_filter(bound_form="sampled", lipschitz_d=0.0, noise_bound=0.0,
                                         secondary_model=False), 4.0, h, sigma)
    good = _bound_violations(paper_filter(bound_form="sampled", noise_bound=4 * sigma * math.sqrt(2),
                                          secondary_model=False), 4.0, h, sigma)
    assert bad > 100
    assert good == 0
    # without noise, L_d = 0 misses that d moves between samples (measured: 11269 of 20000)
    assert _bound_violations(paper_filter(bound_form="sampled", lipschitz_d=0.0, secondary_model=False), 4.0, h,
                             0.0) > 1000
    assert _bound_violations(paper_filter(bound_form="sampled", secondary_model=False), 4.0, h, 0.0) == 0


def test_window_divides_the_noise_term_and_still_bounds():
    """sampled_window = 10 averages d_m over 10 intervals: the noise term 2 eps / H is a
    tenth, d_UB is much smaller, and it still bounds ||d - d_hat|| at every sample."""
    sigma, h = 2e-5, 2e-4
    eps = 4 * sigma * math.sqrt(2)
    means = {}
    for window in (1, 10):
        def build():
            return paper_filter(bound_form="sampled", noise_bound=eps, secondary_model=False, sampled_window=window)

        assert _bound_violations(build(), 2.0, h, sigma) == 0
        means[window] = np.mean([s.d_ub for s in paper_loop(build(), 2.0, h=h, sigma=sigma)[1][1000:]])
    assert means[10] < 0.3 * means[1]


def test_jacobi_prediction_keeps_the_loop_safe():
    """Jacobi coupling (libcosim's): the input acts one sample later. The issue's case,
    the rise case (no DNN, beta = 6) over 15 s at h = 1e-3: the floored bound leaves S
    (negative control), the sampled bound with input_delay = 1 (the constraint imposed
    at the one-step prediction) does not."""
    h = 1e-3
    floored, _ = paper_loop(paper_filter(beta=6.0, secondary_model=False), 15.0, h=h, jacobi=True)
    sampled, _ = paper_loop(paper_filter(beta=6.0, bound_form="sampled", input_delay=1, secondary_model=False),
                            15.0, h=h, jacobi=True)
    assert floored > 0.0
    assert -0.02 <= sampled <= 0.0  # safe, and far from the robust bound's -0.2


def test_sampled_bound_refuses_k_b_h_above_one():
    filt = paper_filter(bound_form="sampled")
    with pytest.raises(StepTimingError, match=r"k_b h = 1\.5.*needs k_b h <= 1"):
        filt.step(0.0, np.zeros(2), np.zeros(2), 0.15)


def test_configuration_of_the_extension_is_validated():
    with pytest.raises(ConfigError, match=r"'lipschitz_d': got -1\.0, expected lipschitz_d >= 0"):
        FilterConfig(lipschitz_d=-1.0)
    with pytest.raises(ConfigError, match=r"'input_delay': got 2, expected an integer input_delay >= 0 and <= 1 "
                                          r"\(0: Gauss-Seidel"):
        FilterConfig(input_delay=2)
    with pytest.raises(ConfigError, match=r"'observer_integrator': got 'rk4', expected one of 'euler', 'matched'"):
        FilterConfig(observer_integrator="rk4")
    with pytest.raises(ConfigError, match=r"'bound_form': got 'exact', expected one of 'floored', 'theorem', "
                                          r"'sampled'"):
        FilterConfig(bound_form="exact")


# --- the observer at coarse steps ------------------------------------------------------------

def _held_state_run(filt, h, steps=40):
    """x held at the edge of S (the issue's 'x held' case): ||x_tilde|| per step."""
    x = np.array([0.99, 0.0])
    norms, us = [], []
    for k in range(steps):
        st = filt.step(k * h, x, np.array([1.0, 0.0]), h)
        norms.append(st.x_tilde_norm)
        us.append(st.u.copy())
    return np.array(norms), np.array(us)


def test_euler_observer_refuses_steps_beyond_its_stability_limit():
    limit = euler_step_limit(8.0, 2.0)
    assert limit == pytest.approx(0.2555, abs=1e-4)
    filt = paper_filter(secondary_model=False)
    with pytest.raises(StepTimingError, match=r"alpha h = 2\.4\): the Euler observer \(5\)-\(6\) is unstable for "
                                              r"h >= 0\.2555.*observer_integrator = 'matched'"):
        filt.step(0.0, np.zeros(2), np.zeros(2), 0.3)
    # just below the limit the step is taken
    filt.step(0.0, np.zeros(2), np.zeros(2), 0.25)


def test_matched_observer_is_stable_where_euler_diverges():
    """The issue's case: alpha = 8, h = 0.3, x held. The Euler observer (driven directly,
    past the filter's refusal) grows without bound; the matched one stays bounded (the
    beta h = 0.45 sign steps leave a bounded limit cycle, no growth)."""
    from rise_cbf.rise_cbf_filter.observer import RiseObserver

    def held(integrator):
        obs = RiseObserver(2, 8.0, 2.0, 1.5, integrator=integrator)
        x = np.array([0.99, 0.0])
        obs.start(x)
        norms = []
        for _ in range(40):
            obs.estimate(x)
            norms.append(math.sqrt(obs.x_tilde_sq))
            assert obs.advance(np.array([1.0, 0.0]), 0.3)
        return np.array(norms)

    euler, matched = held("euler"), held("matched")
    assert euler[-1] > 1e3 * euler[1]
    assert matched.max() < 1.0
    assert matched[-10:].max() <= matched[:30].max()
    filt = paper_filter(secondary_model=False, observer_integrator="matched", k_b=1.0)
    norms, _ = _held_state_run(filt, 0.3)
    assert np.all(np.isfinite(norms)) and norms.max() < 1.0


def test_matched_coefficients_are_euler_to_first_order_and_have_the_flow_eigenvalues():
    a_x, c_i = matched_coefficients(8.0, 2.0, 1e-5)
    assert a_x == pytest.approx(8e-5, rel=1e-4)
    assert c_i == pytest.approx(17e-5, rel=1e-4)
    h = 0.3
    a_x, c_i = matched_coefficients(8.0, 2.0, h)
    m = np.array([[1.0 - a_x, h], [-(c_i - 2.0 * a_x), 1.0 - 2.0 * h]])
    flow = np.linalg.eigvals(np.array([[-8.0, 1.0], [-1.0, -2.0]]) * h)
    assert np.sort(np.linalg.eigvals(m).real) == pytest.approx(np.sort(np.exp(flow).real), rel=1e-9)


# --- the online monitor (Remark 6) -----------------------------------------------------------

def test_monitor_holds_when_identified_and_trips_without_rise_gain():
    good = paper_filter(bound_form="sampled")
    _, steps = paper_loop(good, 4.0, h=1e-3)
    assert all(s.guarantee == 1 for s in steps[:2000])
    # negative control: beta = 0 and d_bar far too small for the envelope: x_tilde leaves it
    bad = paper_filter(beta=0.0, secondary_model=False, d_bar=0.05, monitor_floor=1e-4)
    _, steps = paper_loop(bad, 4.0, h=1e-3)
    assert steps[-1].monitor_trips >= 1
    assert any(s.guarantee == 0 for s in steps)


def test_monitor_fallback_uses_d_bar_for_the_hold_time():
    flt = paper_filter(beta=0.0, secondary_model=False, d_bar=0.05, monitor_floor=1e-4, monitor_hold=0.5)
    _, steps = paper_loop(flt, 4.0, h=1e-3)
    first = next(k for k, s in enumerate(steps) if s.guarantee == 0)
    assert steps[first].d_ub == 0.05  # d_bar from the tripping sample on
    assert all(s.d_ub == 0.05 for s in steps[first:first + 500])


# --- time-varying barriers -------------------------------------------------------------------

def _moving_wall(time_varying=True, derivative=True):
    """1-D x' = u + d with a wall that closes in: B(t, x) = x - (1 - 0.1 t); the nominal
    input pushes toward it."""
    def barrier(t, x, p):
        return np.array([x[0] - (1.0 - 0.1 * t)])

    return SystemDescription(
        name="Wall", n=1, m=1, barrier=barrier, barrier_jacobian=lambda t, x, p: np.array([[1.0]]),
        config=FilterConfig(beta=0.5, d_bar=0.5, k_b=5.0, bound_form="floored"),
        sample_lower=(-2.0,), sample_upper=(2.0,), time_varying_barrier=time_varying,
        barrier_time_derivative=(lambda t, x, p: np.array([0.1])) if derivative else None)


def _wall_loop(system, stop=5.0, h=1e-3):
    filt = system.build_filter()
    x, worst = np.array([0.0]), -math.inf
    for k in range(int(stop / h)):
        t = k * h
        st = filt.step(t, x, np.array([1.0]), h)
        worst = max(worst, float(x[0] - (1.0 - 0.1 * t)))
        x = x + h * (st.u + 0.2 * np.sin(x))
    return worst


def test_moving_barrier_is_kept_with_its_time_derivative():
    assert _wall_loop(_moving_wall()) <= 0.0
    assert _wall_loop(_moving_wall(derivative=False)) <= 0.0  # dB/dt by central differences in t


def test_moving_barrier_without_its_time_derivative_is_left():
    """Negative control: the same wall with dB/dt left out of the condition (a Barrier
    built without a time derivative) is crossed."""
    system = _moving_wall()
    p = system.bound_params()
    static = Barrier(1, 1, lambda t, x: system.barrier_value(x, p, t), lambda t, x: np.array([[1.0]]))
    filt = SafetyFilter(system.config, static, 1)
    x, worst = np.array([0.0]), -math.inf
    for k in range(5000):
        t = k * 1e-3
        st = filt.step(t, x, np.array([1.0]), 1e-3)
        worst = max(worst, float(x[0] - (1.0 - 0.1 * t)))
        x = x + 1e-3 * (st.u + 0.2 * np.sin(x))
    assert worst > 0.0


def test_undeclared_time_dependence_is_refused():
    with pytest.raises(DescriptionError, match=r"B\(t = 0\.5\) = .* != B\(t = 0\) = .*time_varying_barrier=True"):
        validate_description(_moving_wall(time_varying=False, derivative=False), n_samples=20)
