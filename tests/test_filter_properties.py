"""Property-based tests (hypothesis) of the safety filter in process, no FMU.

For random states in the safe set, disturbance estimates within d_bar and nominal
inputs, the constraints of (14) are rebuilt here from the system description and the
paper's formulas (NOTES.md), independently of the filter's code, and

* whenever the filter reports OPTIMAL, its u meets every barrier row and every input
  bound to 1e-8 (and equals u_nom whenever u_nom meets them);
* whenever its u does not meet them, that is reported: status not OPTIMAL and
  slack > 0 (slack = the largest barrier-row violation of u, 0 when u meets them);
  the input bounds are kept hard by every status but FAILED;
* a linear program decides feasibility independently: the filter never says OPTIMAL
  where the LP proves the rows infeasible, never INFEASIBLE where the LP finds them
  strictly feasible (margin > 1e-6), and on such strictly feasible QPs it returns a u
  that meets them.

Systems: the paper's (no input bounds; with and without the DNN; 'rise' and 'robust'),
the adaptive cruise control (one input, |u| <= 0.3 g; with k_b = 2 many states near the
boundary are infeasible, see scenarios/descriptions/acc.py) and the planar robot (two
inputs with bounds, a disc obstacle); and SafetyQP alone on random data.
"""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st
from scipy.optimize import linprog

from rise_cbf.scenarios.scenario import DESCRIPTIONS_DIR
from rise_cbf.rise_cbf_filter import FilterConfig, QPStatus, SafetyQP
from rise_cbf.rise_cbf_filter.bounds import disturbance_bound
from rise_cbf.rise_cbf_filter.system import load_description

TOL = 1e-8
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

unit = st.floats(0.0, 1.0, allow_nan=False)


def _systems():
    paper = load_description(DESCRIPTIONS_DIR / "paper.py")
    acc = load_description(DESCRIPTIONS_DIR / "acc.py")
    robot = load_description(DESCRIPTIONS_DIR / "robot.py")
    return {
        "paper-dnn-rise": (paper, {"secondary_model": True}, FilterConfig()),
        "paper-rise": (paper, {"secondary_model": False}, FilterConfig(beta=6.0)),
        "paper-robust": (paper, {"secondary_model": False}, FilterConfig(mode="robust")),
        "acc": (acc, {}, acc.config),
        "acc-kb2": (acc, {}, FilterConfig(alpha=8.0, k_d=2.0, beta=0.1, d_bar=0.25, k_b=2.0)),
        "robot": (robot, {}, robot.config),
    }


SYSTEMS = _systems()
FILTERS = {name: system.build_filter(params, cfg) for name, (system, params, cfg) in SYSTEMS.items()}


def state_of(name, system, a, b):
    """A state of the safe set from two numbers in [0, 1]."""
    if name.startswith("acc"):
        v = 30.0 * a                                   # beyond 18.78 m/s the headway may be infeasible
        return np.array([v, system.params["headway"] * v + 60.0 * b ** 2])
    lo, hi = system.sample_lower, system.sample_upper
    return lo + np.array([a, b]) * (hi - lo)


def constraints(name, x, d_hat, t=0.0):
    """The rows of (14) from the description and the paper's formulas: A u <= b and the box."""
    system, params, cfg = SYSTEMS[name]
    p = system.bound_params(params)
    b_x = system.barrier_value(x, p)
    jac = system.jacobian(x, p)
    f = system.known_drift(t, x, p)
    g = system.gain(t, x, p)
    norms = np.linalg.norm(jac, axis=1)
    if cfg.mode.value == "robust":
        chi = cfg.d_bar * norms
    else:
        d_ub = disturbance_bound(0.0, cfg.d_bar, cfg.rate, cfg.bound_form, cfg.d_ub_floor)
        chi = np.minimum(cfg.d_bar * norms, jac @ d_hat + d_ub * norms)
    # grad B_i^T (f + g u) + chi_i <= -k_b B_i
    return jac @ g, -cfg.k_b * b_x - jac @ f - chi, system.input_lower, system.input_upper, b_x


def lp_margin(a, b, lower, upper):
    """max s with A u + s <= b, lower <= u <= upper (s capped at 1): > 0 strictly feasible."""
    m = a.shape[1]
    c = np.zeros(m + 1)
    c[-1] = -1.0
    bounds = [(lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None) for lo, hi in zip(lower, upper)]
    res = linprog(c, A_ub=np.hstack([a, np.ones((a.shape[0], 1))]), b_ub=b, bounds=bounds + [(None, 1.0)],
                  method="highs")
    assert res.status == 0, res.message
    return -res.fun


def check_step(name, x, d_hat0, u_nom):
    system, params, cfg = SYSTEMS[name]
    assume(np.all(system.barrier_value(x, system.bound_params(params)) <= 0.0))
    flt = FILTERS[name]
    flt.reset()                                        # history-free: same example, same answer
    if cfg.mode.value == "rise":
        flt.observer.start(x, d_hat0)                  # x_tilde = 0, so d_hat = d_hat0
    s = flt.step(0.0, x, u_nom, 1e-3)
    d_hat = d_hat0 if cfg.mode.value == "rise" else np.zeros(system.n)
    if cfg.mode.value == "rise":
        np.testing.assert_array_equal(s.d_hat, d_hat0)
    a, b, lower, upper, _ = constraints(name, x, d_hat)
    u = s.u
    assert np.all(np.isfinite(u)) and math.isfinite(s.slack) and math.isfinite(s.residual)
    check_result(s.status, u, s.slack, s.residual, u_nom, *constraints(name, x, d_hat)[:4])
    return s.status


def check_result(status, u, slack, residual, u_nom, a, b, lower, upper):
    """The property of the module docstring for one solve."""
    barrier_violation = float(np.max(a @ u - b))
    bound_violation = float(max(np.max(lower - u), np.max(u - upper)))
    margin = lp_margin(a, b, lower, upper)
    # the slack reports the violation, to the filter's accuracy (TOL): a violation below it
    # may come with slack 0 (an iterate meeting every row to TOL, hypothesis found one at 1e-9)
    assert abs(slack - max(barrier_violation, 0.0)) <= max(TOL, 1e-9 * slack), (slack, barrier_violation)
    if status is QPStatus.OPTIMAL:
        assert barrier_violation <= TOL and bound_violation <= TOL, (barrier_violation, bound_violation)
        assert slack == 0.0 and residual <= TOL
        if np.all(a @ u_nom <= b) and np.all(lower <= u_nom) and np.all(u_nom <= upper):
            np.testing.assert_array_equal(u, u_nom)     # a feasible nominal input passes unchanged
        assert margin > -1e-7                           # never "optimal" where the LP proves infeasibility
    else:
        assert status in (QPStatus.INFEASIBLE, QPStatus.INACCURATE, QPStatus.FAILED)
        assert bound_violation <= TOL or status is QPStatus.FAILED   # the input bounds stay hard
    if barrier_violation > TOL:
        assert status is not QPStatus.OPTIMAL and slack > 0.0
    if bound_violation > TOL:
        assert status is QPStatus.FAILED
    if status is QPStatus.INFEASIBLE:
        assert slack > 0.0 and margin < 1e-6, margin    # infeasible only where the LP finds no strict room
    if margin > 1e-6:
        assert status is not QPStatus.INFEASIBLE
        assert barrier_violation <= TOL and bound_violation <= TOL, (status, barrier_violation, margin)


def d_hat_within(d_bar, n):
    """A vector with ||d_hat|| <= d_bar (direction and radius)."""
    return st.tuples(st.lists(st.floats(-1.0, 1.0), min_size=n, max_size=n), unit).map(
        lambda p: _scale(np.array(p[0]), d_bar * p[1]))


def _scale(v, radius):
    norm = np.linalg.norm(v)
    return v * (radius / norm) if norm > 0 else np.zeros_like(v)


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_filter_output_meets_the_constraints_or_says_it_does_not(name):
    system, params, cfg = SYSTEMS[name]
    u_range = 20.0 if name.startswith("paper") else 3.0 * float(np.max(np.abs(system.input_upper)))
    seen = set()

    @SETTINGS
    @given(a=unit, b=unit, d_hat0=d_hat_within(cfg.d_bar, system.n),
           u_nom=st.lists(st.floats(-u_range, u_range), min_size=system.m, max_size=system.m))
    def prop(a, b, d_hat0, u_nom):
        seen.add(check_step(name, state_of(name, system, a, b), d_hat0, np.array(u_nom)))

    prop()
    assert QPStatus.OPTIMAL in seen
    if name == "acc-kb2":
        assert QPStatus.INFEASIBLE in seen             # the property was exercised on both sides
    if name.startswith("paper"):
        assert seen == {QPStatus.OPTIMAL}              # Remark 7 holds there: k_b c > d_bar


@SETTINGS
@given(a=st.lists(st.floats(-5.0, 5.0), min_size=6, max_size=6), b=st.lists(st.floats(-5.0, 5.0), min_size=3,
       max_size=3), half_width=st.floats(0.1, 5.0), centre=st.lists(st.floats(-2.0, 2.0), min_size=2, max_size=2),
       u_nom=st.lists(st.floats(-10.0, 10.0), min_size=2, max_size=2))
def test_safety_qp_on_random_data(a, b, half_width, centre, u_nom):
    """SafetyQP alone on random 3-row, 2-input problems with a box: the same property."""
    a, b, u_nom = np.array(a).reshape(3, 2), np.array(b), np.array(u_nom)
    lower, upper = np.array(centre) - half_width, np.array(centre) + half_width
    qp = SafetyQP(2, 3, box=True)
    res = qp.solve(u_nom, a, b, lower=lower, upper=upper)
    check_result(res.status, res.u, res.slack, res.residual, u_nom, a, b, lower, upper)


def test_the_property_check_can_fail():
    """Negative control: check_result rejects a u that breaks a row claimed OPTIMAL, a
    claimed INFEASIBLE on a feasible QP, and a slack that does not match the violation."""
    name = "acc-kb2"
    x, d_hat = np.array([25.0, 45.0]), np.zeros(2)      # on the boundary at 25 m/s: infeasible
    flt = FILTERS[name]
    flt.reset()
    flt.observer.start(x, d_hat)
    s = flt.step(0.0, x, np.array([1.0]), 1e-3)
    rows = constraints(name, x, d_hat)[:4]
    assert s.status is QPStatus.INFEASIBLE and s.slack > 0.1
    check_result(s.status, s.u, s.slack, s.residual, np.array([1.0]), *rows)
    for claim in ((QPStatus.OPTIMAL, s.u, 0.0, 0.0), (QPStatus.INFEASIBLE, s.u, 0.0, s.residual)):
        with pytest.raises(AssertionError):
            check_result(*claim, np.array([1.0]), *rows)
    x = np.array([10.0, 80.0])                             # far from the boundary: feasible, u = u_nom
    rows = constraints(name, x, d_hat)[:4]
    with pytest.raises(AssertionError):
        check_result(QPStatus.INFEASIBLE, np.array([1.0]), 1e-3, 0.0, np.array([1.0]), *rows)
