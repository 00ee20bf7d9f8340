"""The QP solver option (issue 14, item 5): OSQP and DAQP on the same QPs, 'auto', validation.

Seeded random QPs (no timing assertions; bench/bench_qp_scaling.py measures the costs).
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from rise_cbf.plants.models.paper_example import f_k, nominal_tracker
from rise_cbf.rise_cbf_filter import qp as qp_module
from rise_cbf.rise_cbf_filter.barrier import Barrier
from rise_cbf.rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf.rise_cbf_filter.input_constraints import BoxInputConstraints
from rise_cbf.rise_cbf_filter.qp import AUTO_DAQP_MIN_M, QP_SOLVERS, QPStatus, SafetyQP, resolve_solver
from rise_cbf.rise_cbf_filter.safety_filter import SafetyFilter
from rise_cbf.rise_cbf_filter.system import load_description

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "descriptions" / "paper.py"
U_MAX = 20.0


def random_feasible_qp(rng, m, r, box=True):
    """Rows of mixed norms, bounds met with margin by a point u0 inside the box, and a
    nominal input far outside, so that several rows are active at the optimum."""
    a = rng.standard_normal((r, m)) * rng.uniform(0.1, 10.0, (r, 1))
    u0 = rng.uniform(-0.5, 0.5, m) * (U_MAX if box else 1.0)
    b = a @ u0 + rng.uniform(0.0, 2.0, r)
    u_nom = rng.standard_normal(m) * 40.0
    return u_nom, a, b


def solve_both(m, r, u_nom, a, b, box=True, **kw):
    bounds = dict(lower=np.full(m, -U_MAX), upper=np.full(m, U_MAX)) if box else {}
    out = {}
    for solver in ("osqp", "daqp"):
        q = SafetyQP(m, r, box=box, solver=solver, **kw)
        out[solver] = q.solve(u_nom, a, b, **bounds)
    return out["osqp"], out["daqp"]


@pytest.mark.parametrize("m, r", [(2, 4), (3, 6), (5, 10), (8, 16), (8, 50), (16, 32)])
@pytest.mark.parametrize("seed", range(8))
def test_same_optimum_on_random_feasible_qps(m, r, seed):
    rng = np.random.default_rng(1000 * m + r + seed)
    u_nom, a, b = random_feasible_qp(rng, m, r)
    o, d = solve_both(m, r, u_nom, a, b)
    assert o.status is QPStatus.OPTIMAL and d.status is QPStatus.OPTIMAL, (o.solver_status, d.solver_status)
    assert d.solver_status == "solved (DAQP)"
    np.testing.assert_allclose(d.u, o.u, atol=1e-6 * max(1.0, float(np.abs(o.u).max())))
    assert d.residual <= 1e-8 and o.residual <= 1e-8
    assert d.residual <= max(o.residual, 1e-12)  # at least as tight as OSQP's (exact to rounding)
    assert d.slack == 0.0 == o.slack
    # DAQP's u is the exact minimiser: its cost is not above OSQP's (to rounding)
    assert np.sum((d.u - u_nom) ** 2) <= np.sum((o.u - u_nom) ** 2) * (1 + 1e-9) + 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_same_optimum_without_box_and_with_input_rows(seed):
    rng = np.random.default_rng(seed)
    m, r, k = 4, 8, 3
    u_nom, a, b = random_feasible_qp(rng, m, r + k, box=False)
    res = {}
    for solver in ("osqp", "daqp"):
        q = SafetyQP(m, r, k=k, solver=solver)
        res[solver] = q.solve(u_nom, a[:r], b[:r], a[r:], b[r:])
    assert res["osqp"].status is QPStatus.OPTIMAL and res["daqp"].status is QPStatus.OPTIMAL
    np.testing.assert_allclose(res["daqp"].u, res["osqp"].u, atol=1e-6)
    assert res["daqp"].n_active == res["osqp"].n_active >= 1


def test_nominal_feasible_is_returned_exactly_by_both():
    for solver in ("osqp", "daqp"):
        res = SafetyQP(3, 2, solver=solver).solve(np.array([0.1, -0.2, 0.3]), np.eye(3)[:2], np.ones(2))
        assert res.status is QPStatus.OPTIMAL and res.solver_status == "nominal feasible"
        np.testing.assert_array_equal(res.u, [0.1, -0.2, 0.3])


@pytest.mark.parametrize("case", ["contradicting rows", "row beyond the box"])
def test_same_status_on_infeasible_qps(case):
    m = 3
    if case == "contradicting rows":  # u1 <= -1 and u1 >= 1
        a = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
        b = np.array([-1.0, -1.0, 5.0])
    else:  # u1 >= 30 with |u1| <= 20
        a = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
        b = np.array([-30.0, 1.0, 1.0])
    o, d = solve_both(m, 3, np.array([0.5, 3.0, 0.0]), a, b)
    assert o.status is QPStatus.INFEASIBLE and d.status is QPStatus.INFEASIBLE, (o.solver_status, d.solver_status)
    assert d.solver_status == "primal infeasible (DAQP)"
    assert o.slack > 0.5 and d.slack > 0.5
    # the same slack-relaxed QP decides the input in both paths
    np.testing.assert_allclose(d.u, o.u, atol=1e-6)
    assert d.slack == pytest.approx(o.slack, abs=1e-6)
    assert d.residual == pytest.approx(o.residual, abs=1e-6)
    assert np.all(np.abs(d.u) <= U_MAX + 1e-8)  # the input constraints stay hard


def test_daqp_state_is_history_free():
    """Cold solves: a fresh instance with the saved state gives the same bits."""
    rng = np.random.default_rng(7)
    m, r = 6, 12
    qps = [random_feasible_qp(rng, m, r) for _ in range(6)]
    box = dict(lower=np.full(m, -U_MAX), upper=np.full(m, U_MAX))
    q1 = SafetyQP(m, r, box=True, solver="daqp")
    for u_nom, a, b in qps[:3]:
        q1.solve(u_nom, a, b, **box)
    q2 = SafetyQP(m, r, box=True, solver="daqp")
    q2.set_state(q1.get_state())
    for u_nom, a, b in qps[3:]:
        assert np.array_equal(q1.solve(u_nom, a, b, **box).u, q2.solve(u_nom, a, b, **box).u)


# --- 'auto' ---------------------------------------------------------------------------------

def test_auto_picks_osqp_below_the_threshold_and_daqp_above():
    assert AUTO_DAQP_MIN_M == 3
    assert resolve_solver("auto", 1) == resolve_solver("auto", 2) == "osqp"
    assert resolve_solver("auto", 3) == resolve_solver("auto", 32) == "daqp"
    assert SafetyQP(2, 4).solver == "osqp"  # SafetyQP's own default
    assert SafetyQP(2, 4, solver="auto").solver == "osqp"
    assert SafetyQP(4, 8, solver="auto").solver == "daqp"
    assert FilterConfig().qp_solver == "auto"


def _paper_filter(solver):
    system = load_description(PAPER)
    return system.build_filter({"secondary_model": True}, dataclasses.replace(system.config, qp_solver=solver))


def _paper_push_rows(solver, steps=1500, h=1e-3):
    """The paper's Euler loop, its tracker pushed out of the square: the QP is active most steps."""
    filt = _paper_filter(solver)
    x, rows, active = np.array([0.3, -0.2]), [], 0
    for k in range(steps):
        t = k * h
        u_nom = nominal_tracker(t, x, 5.0) + min(1.0, t / 0.1) * np.array([12.0, -9.0])
        st = filt.step(t, x, u_nom, h)
        active += not np.array_equal(st.u, u_nom)
        rows.append(np.r_[st.u, st.x_hat, st.d_hat, st.d_ub, st.b, st.du_norm, st.residual, st.x_tilde_norm,
                          st.n_active, int(st.status)])
        x = x + h * (f_k(x) + st.u)
    return filt, np.array(rows), active


def test_auto_keeps_the_paper_filter_bit_identical_to_osqp():
    filt, auto_rows, active = _paper_push_rows("auto")
    assert filt.qp.solver == "osqp"
    assert active > 1000  # the comparison covers solved QPs, not only the nominal-feasible shortcut
    _, osqp_rows, _ = _paper_push_rows("osqp")
    assert np.array_equal(auto_rows, osqp_rows)


def test_negative_control_daqp_is_close_but_not_bit_identical_on_the_paper_filter():
    """The comparison above can fail: DAQP's exact optimum differs from OSQP's in the last bits."""
    filt, daqp_rows, _ = _paper_push_rows("daqp", steps=300)
    assert filt.qp.solver == "daqp"
    _, osqp_rows, _ = _paper_push_rows("osqp", steps=300)
    assert not np.array_equal(daqp_rows, osqp_rows)
    np.testing.assert_allclose(daqp_rows[:, :2], osqp_rows[:, :2], atol=1e-6)


def test_filters_agree_on_a_larger_polytope():
    """n = m = 8, r = 16 with box inputs, 200 steps: 'auto' runs DAQP and stays within
    OSQP's tolerance of the OSQP filter."""
    rng = np.random.default_rng(3)
    n, r = 8, 16
    a = rng.standard_normal((r, n))
    a /= np.linalg.norm(a, axis=1)[:, None]
    a.setflags(write=False)
    out = {}
    for solver in ("osqp", "auto"):
        filt = SafetyFilter(FilterConfig(d_bar=1.0, qp_solver=solver),
                            Barrier(n, r, lambda t, x: a @ x - 1.0, lambda t, x: a), n,
                            input_constraints=BoxInputConstraints(np.full(n, -U_MAX), np.full(n, U_MAX)))
        x, us, statuses = np.zeros(n), [], set()
        for k in range(200):
            t = k * 1e-3
            st = filt.step(t, x, 5.0 * (3.0 * np.eye(n)[k % n] - x), 1e-3)
            us.append(st.u)
            statuses.add(st.status)
            x = x + 1e-3 * (st.u + 0.3 * np.sin(x))
        out[solver] = (filt.qp.solver, np.array(us), statuses)
    assert out["auto"][0] == "daqp" and out["osqp"][0] == "osqp"
    assert out["auto"][2] == out["osqp"][2] == {QPStatus.OPTIMAL}
    np.testing.assert_allclose(out["auto"][1], out["osqp"][1], atol=1e-6)


# --- validation -------------------------------------------------------------------------------

@pytest.mark.parametrize("value", ["cplex", "OSQP", "", 1, None, True])
def test_config_rejects_unknown_solvers(value):
    with pytest.raises(ConfigError) as err:
        FilterConfig(qp_solver=value)
    assert err.value.parameter == "qp_solver"
    assert str(err.value) == (f"parameter 'qp_solver': got {value!r}, expected one of 'auto', 'osqp', 'daqp'")


def test_config_accepts_every_solver():
    for solver in QP_SOLVERS:
        assert FilterConfig(qp_solver=solver).qp_solver == solver


def test_safety_qp_rejects_unknown_solvers():
    with pytest.raises(ValueError, match=r"qp_solver: got 'gurobi', expected one of 'auto', 'osqp', 'daqp'"):
        SafetyQP(2, 4, solver="gurobi")


@pytest.fixture
def no_daqp(monkeypatch):
    """DAQP not importable (as in an FMU host without it)."""
    monkeypatch.setitem(sys.modules, "daqp", None)  # import daqp -> ImportError


def test_without_daqp_auto_falls_back_to_osqp_and_daqp_is_a_configuration_error(no_daqp):
    assert not qp_module.daqp_available()
    assert resolve_solver("auto", 32) == "osqp"
    assert SafetyQP(8, 16, box=True, solver="auto").solver == "osqp"
    with pytest.raises(ConfigError, match=r"parameter 'qp_solver': got 'daqp', expected 'auto' or 'osqp' "
                                          r"\(the DAQP package is not installed here"):
        FilterConfig(qp_solver="daqp")
    with pytest.raises(ValueError, match="DAQP package is not installed"):
        SafetyQP(4, 8, solver="daqp")
    cfg = FilterConfig(qp_solver="auto")  # fine without DAQP
    assert cfg.qp_solver == "auto"


def test_negative_control_daqp_is_available_here():
    """The fixture above is what removes DAQP: without it DAQP is there and 'auto' takes it."""
    assert qp_module.daqp_available()
    assert resolve_solver("auto", 32) == "daqp"


# --- fallbacks of the DAQP path ---------------------------------------------------------------

def test_a_daqp_solution_violating_a_row_is_not_reported_and_osqp_decides(monkeypatch):
    """Negative control of the residual check: a DAQP u that misses residual_tol is never
    OPTIMAL by DAQP; OSQP's path then solves the step."""
    rng = np.random.default_rng(11)
    m, r = 4, 8
    u_nom, a, b = random_feasible_qp(rng, m, r)
    q = SafetyQP(m, r, box=True, solver="daqp")
    real_solve = q._daqp.solve

    class Wrong:
        def __getattr__(self, name):
            return getattr(q._daqp_real, name)

        def solve(self):
            x, f, flag, info = real_solve()
            return x + 1e-3, f, flag, info

    q._daqp_real = q._daqp
    q._daqp = Wrong()
    res = q.solve(u_nom, a, b, lower=np.full(m, -U_MAX), upper=np.full(m, U_MAX))
    assert res.status is QPStatus.OPTIMAL and res.residual <= 1e-8
    assert "DAQP first: optimal, but a row violated by" in res.solver_status
    ref = SafetyQP(m, r, box=True, solver="osqp").solve(u_nom, a, b, lower=np.full(m, -U_MAX),
                                                         upper=np.full(m, U_MAX))
    np.testing.assert_allclose(res.u, ref.u, atol=1e-9)


def test_daqp_iteration_limit_goes_to_osqp_path():
    rng = np.random.default_rng(5)
    m, r = 8, 16
    u_nom, a, b = random_feasible_qp(rng, m, r)
    q = SafetyQP(m, r, box=True, solver="daqp", max_iter=1)
    res = q.solve(u_nom, a, b, lower=np.full(m, -U_MAX), upper=np.full(m, U_MAX))
    assert "DAQP first: iteration limit" in res.solver_status
    assert res.status is not QPStatus.OPTIMAL or res.residual <= 1e-8  # never optimal while violating a row
