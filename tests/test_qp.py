"""The CBF-QP against closed-form solutions, its tolerance, failure policy and silence."""
import numpy as np
import pytest

from rise_cbf.rise_cbf_filter.barrier import BoxBarrier
from rise_cbf.rise_cbf_filter.config import FilterConfig
from rise_cbf.rise_cbf_filter.input_constraints import BoxInputConstraints
from rise_cbf.rise_cbf_filter.qp import QPFailedError, QPStatus, SafetyQP
from rise_cbf.rise_cbf_filter.safety_filter import NonFiniteInputError, SafetyFilter

A_BOX = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])


def box_rows(lo, hi):
    """lo <= u <= hi written as A u <= b with the paper's constant Jacobian."""
    return A_BOX, np.array([-lo[0], hi[0], -lo[1], hi[1]])


@pytest.mark.parametrize("seed", range(20))
def test_box_constraints_closed_form(seed):
    """With rows -u_i <= -lo_i, u_i <= hi_i the minimiser of ||u - u_nom||^2 is the clip."""
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-2, 0, 2)
    hi = lo + rng.uniform(0.1, 2, 2)
    u_nom = rng.uniform(-4, 4, 2)
    qp = SafetyQP(2, 4)
    res = qp.solve(u_nom, *box_rows(lo, hi))
    assert res.status is QPStatus.OPTIMAL
    np.testing.assert_allclose(res.u, np.clip(u_nom, lo, hi), atol=1e-8)
    assert res.residual <= 1e-8
    assert res.n_active == int(np.sum((u_nom < lo) | (u_nom > hi)))


def test_nominal_returned_exactly_when_feasible():
    qp = SafetyQP(2, 4)
    res = qp.solve(np.array([0.1, -0.2]), *box_rows([-1, -1], [1, 1]))
    assert res.status is QPStatus.OPTIMAL and res.residual == 0.0
    np.testing.assert_array_equal(res.u, [0.1, -0.2])


def test_halfplane_projection_closed_form():
    a = np.array([[1.0, 2.0]])
    b = np.array([1.0])
    u_nom = np.array([3.0, 3.0])
    expected = u_nom - (a[0] @ u_nom - b[0]) / (a[0] @ a[0]) * a[0]
    res = SafetyQP(2, 1).solve(u_nom, a, b)
    np.testing.assert_allclose(res.u, expected, atol=1e-9)
    assert res.n_active == 1


def test_infeasible_is_reported_and_relaxed():
    qp = SafetyQP(2, 4)
    # u1 <= -1 and -u1 <= -1 (u1 >= 1): infeasible
    a, b = A_BOX, np.array([-1.0, -1.0, 1.0, 1.0])
    res = qp.solve(np.array([0.0, 0.0]), a, b)
    assert res.status is QPStatus.INFEASIBLE
    assert res.slack > 0.5          # the two rows cannot both hold: total violation 2
    assert res.residual > 0.5       # the returned u does violate the original QP, and says so
    assert np.all(np.isfinite(res.u))


def test_input_bounds_stay_hard_in_relaxation():
    qp = SafetyQP(2, 4, box=True)
    a, b = A_BOX, np.array([-1.0, -1.0, 1.0, 1.0])
    res = qp.solve(np.zeros(2), a, b, lower=np.array([-0.5, -0.5]), upper=np.array([0.5, 0.5]))
    assert res.status is QPStatus.INFEASIBLE
    assert np.all(res.u >= -0.5 - 1e-8) and np.all(res.u <= 0.5 + 1e-8)


def test_failure_raises_when_opted_in():
    qp = SafetyQP(2, 4, box=True, raise_on_failure=True)
    # relaxation infeasible too: the input box is empty in effect (lower > upper slips past no validation here)
    with pytest.raises(QPFailedError):
        qp.solve(np.zeros(2), A_BOX, np.ones(4), lower=np.array([1.0, 1.0]), upper=np.array([-1.0, -1.0]))


def test_nothing_printed_by_the_solver(capfd):
    """OSQP prints from C (e.g. polishing notes) even with verbose=False: it must not, here."""
    flt = SafetyFilter(FilterConfig(beta=6.0), BoxBarrier(2, 1.0), 2)
    rng = np.random.default_rng(1)
    for k in range(300):
        x = rng.uniform(-1, 1, 2)
        flt.step(k * 1e-3, x, rng.uniform(-20, 20, 2), 1e-3)
    SafetyQP(2, 4).solve(np.zeros(2), A_BOX, np.array([-1.0, -1.0, 1.0, 1.0]))
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_filter_rejects_non_finite_input_naming_it():
    flt = SafetyFilter(FilterConfig(), BoxBarrier(2, 1.0), 2)
    with pytest.raises(NonFiniteInputError, match=r"input 'x\[2\]' is nan"):
        flt.step(0.0, np.array([0.0, np.nan]), np.zeros(2), 1e-3)
    with pytest.raises(NonFiniteInputError, match=r"input 'u_nom\[1\]' is inf"):
        flt.step(0.0, np.zeros(2), np.array([np.inf, 0.0]), 1e-3)


def test_filter_safety_constraint_by_hand_robust():
    """Robust mode at x = (0.9, 0): row 2 is u1 + d_bar <= -k_b (x1 - c) -> u1 <= -3 + 1 = -2."""
    flt = SafetyFilter(FilterConfig(mode="robust"), BoxBarrier(2, 1.0), 2)
    s = flt.step(0.0, np.array([0.9, 0.0]), np.array([5.0, 0.0]), 1e-3)
    np.testing.assert_allclose(s.u, [-2.0, 0.0], atol=1e-8)
    assert s.n_active == 1 and s.status is QPStatus.OPTIMAL


def test_box_input_constraints_validated():
    with pytest.raises(ValueError, match="lower 1.0 > upper 0.0"):
        BoxInputConstraints([1.0, 0.0], [0.0, 1.0])


def test_badly_scaled_rows_are_solved_not_relaxed():
    """A barrier row of norm 5e-5 beside rows of norm 1 and 2.2 (found by hypothesis in
    tests/test_filter_properties.py): OSQP's tolerances on the original rows let the small
    row be violated and the relaxed QP then broke another by 2e-4; the retry with rows
    scaled to norm 1 gives the exact optimum (0, -0.5)."""
    a = np.array([[0.0, 1.0], [1.0, 2.0], [-5.0380247495821176e-05, 0.0]])
    b = np.array([0.0, -1.0, 0.0])
    qp = SafetyQP(2, 3, box=True)
    res = qp.solve(np.zeros(2), a, b, lower=-np.ones(2), upper=np.ones(2))
    assert res.status is QPStatus.OPTIMAL and res.slack == 0.0
    assert np.max(a @ res.u - b) <= 1e-8
    np.testing.assert_allclose(res.u, [0.0, -0.5], atol=1e-9)
    # the rows of the next solve are the unscaled ones again: a well-scaled QP is solved as before
    res2 = qp.solve(np.array([0.0, 1.0]), np.eye(2)[:1].repeat(3, axis=0), np.array([0.5, 0.5, 0.5]),
                    lower=-np.ones(2), upper=np.ones(2))
    assert res2.status is QPStatus.OPTIMAL and res2.u[1] == pytest.approx(0.5, abs=1e-9) or res2.u[0] <= 0.5 + 1e-9


def test_a_degenerate_vertex_is_solved_exactly():
    """Rows meeting at an acute angle at the optimum u = 0 (found by hypothesis): OSQP's ADMM
    stalls at max_iter at eps 1e-10 and its fallback violated a row by 0.0105; the exact
    active-set solver (DAQP) gives the optimum."""
    pytest.importorskip("daqp")
    a = np.array([[-1.0, 0.0625], [-1.0, -1.0], [1.0, 0.0]])
    b = np.array([0.0, 1.0, 0.0])
    res = SafetyQP(2, 3, box=True).solve(np.array([0.0, 1.0]), a, b, lower=-np.ones(2), upper=np.ones(2))
    assert res.status is QPStatus.OPTIMAL and res.slack == 0.0 and "DAQP" in res.solver_status
    assert np.max(a @ res.u - b) <= 1e-8
    np.testing.assert_allclose(res.u, [0.0, 0.0], atol=1e-9)
