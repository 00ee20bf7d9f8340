"""The lean hot path computes exactly what the numpy form computed, bit for bit.

``SafetyFilter.step`` works on Python floats for element-wise arithmetic and keeps
numpy for every matrix-vector product and ||v||^2 (which may use fused multiply-adds);
``SafetyQP.solve`` decides feasibility, residual and active rows from one product A u.
Two kinds of checks:

* the platform facts that make this exact (numpy's v @ v is its vdot; its einsum
  sum of squares is the plain sum for n <= 2; np.minimum returns its second operand on
  a tie, also +0 / -0; I @ u is u for nonzero entries; A @ u does not depend on where
  the arrays lie in memory), each on random data: if one fails on another machine the
  filter there may differ in the last bit from the numpy form, and this file says which;
* a step written as the numpy form was (observer arrays, ``bounds.chi``, ``jac @ g``,
  ``_violation`` and ``_n_active``), run next to the filter over closed loops of the
  paper's and the library's descriptions in every mode: every output bitwise equal.
"""
import math

import numpy as np
import pytest

from rise_cbf.scenarios.scenario import DESCRIPTIONS_DIR
from rise_cbf.rise_cbf_filter import FilterConfig, SafetyQP
from rise_cbf.rise_cbf_filter.bounds import chi, disturbance_bound
from rise_cbf.rise_cbf_filter.config import Mode
from rise_cbf.rise_cbf_filter.system import load_description

RNG_SEED = 11


def bits(a):
    return np.asarray(a, dtype=float).view(np.uint64)


def random_vectors(rng, n, count, spread=5):
    return rng.standard_normal((count, n)) * 10.0 ** rng.uniform(-spread, spread, (count, n))


# --------------------------------------------------------------------------- platform facts

@pytest.mark.parametrize("n", range(1, 7))
def test_self_dot_is_vdot(n):
    for v in random_vectors(np.random.default_rng(RNG_SEED + n), n, 3000):
        assert bits(float(v @ v)) == bits(float(np.vdot(v, v)))


@pytest.mark.parametrize("n", (1, 2))
def test_einsum_row_norms_are_plain_sums_for_n_up_to_2(n):
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(2000):
        jac = random_vectors(rng, n, 4)
        plain = [sum([v * v for v in row]) for row in jac.tolist()]
        assert np.array_equal(bits(np.einsum("ij,ij->i", jac, jac)), bits(plain))


@pytest.mark.parametrize("r", range(1, 10))
def test_minimum_returns_the_second_operand_on_ties(r):
    rng = np.random.default_rng(RNG_SEED + r)
    for _ in range(200):
        a = rng.choice([-0.0, 0.0, 1.0, -2.5], r)
        b = rng.choice([-0.0, 0.0, 1.0, -2.5], r)
        got = np.minimum(a, b)
        want = [x if x < y else y for x, y in zip(a.tolist(), b.tolist())]
        assert np.array_equal(bits(got), bits(want))


def test_identity_product_keeps_nonzero_entries():
    rng = np.random.default_rng(RNG_SEED)
    for m in (1, 2, 3):
        eye = np.eye(m)
        for u in random_vectors(rng, m, 2000):
            assert np.array_equal(bits(eye @ u), bits(u))


def test_matrix_vector_product_ignores_memory_layout():
    rng = np.random.default_rng(RNG_SEED)
    for rows in (1, 4, 6, 9):
        for _ in range(500):
            a = random_vectors(rng, 2, rows)
            u = random_vectors(rng, 2, 1)[0]
            big = np.zeros(rows * 2 + 3)
            big[1:1 + rows * 2] = a.ravel()
            a_view = big[1:1 + rows * 2].reshape(rows, 2)   # 8-byte aligned, not 16
            u_view = np.zeros(5)[1:3]
            u_view[:] = u
            out = np.zeros(rows)
            np.matmul(a, u, out=out)
            want = bits(a @ u)
            for got in (a_view @ u, a @ u_view, out, a @ np.array(u.tolist())):
                assert np.array_equal(bits(got), want)


# --------------------------------------------------------------------------- the numpy form

class NumpyObserver:
    """The observer as it was written with arrays (eqs. (5)-(6), explicit Euler)."""

    def __init__(self, n, alpha, k_d, beta):
        self.alpha, self.k_d, self.beta = alpha, k_d, beta
        self.x_hat, self.integral, self.d_hat0 = np.zeros(n), np.zeros(n), np.zeros(n)
        self.x_tilde, self.d_hat = np.zeros(n), np.zeros(n)
        self.started = False

    def start(self, x0):
        self.x_hat[:] = x0
        self.integral[:] = 0.0
        self.d_hat0[:] = 0.0
        self.x_tilde[:] = 0.0
        self.d_hat[:] = self.d_hat0
        self.started = True

    def estimate(self, x):
        np.subtract(x, self.x_hat, out=self.x_tilde)
        np.multiply(self.x_tilde, self.k_d, out=self.d_hat)
        self.d_hat += self.d_hat0
        self.d_hat += self.integral
        return self.d_hat

    def advance(self, known_rate, h):
        xt = self.x_tilde
        dx = known_rate + self.d_hat
        dx += xt * self.alpha
        dx *= h
        dx += self.x_hat
        di = xt * (self.k_d * self.alpha + 1.0)
        norm = float(np.sqrt(xt @ xt))
        di += (xt / norm) * self.beta if norm != 0.0 else 0.0
        di *= h
        di += self.integral
        self.x_hat, self.integral = dx, di


def norm(v):
    s = float(np.vdot(v, v))
    return math.sqrt(s) if s < math.inf else math.hypot(*v.tolist())


def numpy_step(filt, qp, obs, t0, t, x, u_nom, h):
    """One step as SafetyFilter.step computed it with arrays (no refusals exercised)."""
    cfg = filt.config
    f = filt.known_drift(t, x) if filt.known_drift is not None else np.zeros(filt.n)
    g = filt.input_gain(t, x) if filt.input_gain is not None else np.eye(filt.n)
    b = filt.barrier.value(t, x)
    jac = filt.barrier.jacobian(t, x)
    if cfg.mode is Mode.RISE:
        if not obs.started:
            obs.start(x)
        d_hat = obs.estimate(x)
        d_ub = disturbance_bound(t - t0, cfg.d_bar, cfg.rate, cfg.bound_form, cfg.d_ub_floor)
        chi_values = chi(jac, d_hat, d_ub, cfg.d_bar)
    elif cfg.mode is Mode.ROBUST:
        d_hat, d_ub = np.zeros(filt.n), cfg.d_bar
        chi_values = cfg.d_bar * np.sqrt(np.einsum("ij,ij->i", jac, jac))
    else:
        d_hat, d_ub, chi_values = np.zeros(filt.n), 0.0, 0.0
    a_bar = jac @ g
    b_bar = -(cfg.k_b * b) - jac @ f - chi_values
    ic = filt.input_constraints
    if ic is not None:
        a_u, b_u = ic.rows(x)
        lower, upper = ic.box(x)
        res = qp.solve(u_nom, a_bar, b_bar, a_u, b_u, lower, upper)
    else:
        res = qp.solve(u_nom, a_bar, b_bar)
    # the QP's figures from its numpy methods (the QP was just loaded with these rows)
    if res.solver_status == "nominal feasible":
        assert qp._violation(u_nom) == 0.0
    else:
        assert qp._violation(u_nom) > 0.0
        if res.status.name == "OPTIMAL":
            assert bits(res.residual) == bits(qp._violation(res.u))
    assert res.n_active == qp._n_active(res.u)
    u = res.u
    if cfg.mode is Mode.RISE:
        x_hat, xtn, d_hat = obs.x_hat.copy(), norm(obs.x_tilde), d_hat.copy()
        obs.advance(f + g @ u, h)
    else:
        x_hat, xtn = x.copy(), 0.0
    out = np.concatenate([u, x_hat, d_hat, np.array(f, dtype=float), np.asarray(b, dtype=float),
                          [d_ub, int(res.status), res.n_active, norm(u - u_nom), res.residual, res.slack, xtn]])
    return out, res.solver_status != "nominal feasible"


def lean_step(filt, t, x, u_nom, h):
    s = filt.step(t, x, u_nom, h)
    return np.concatenate([s.u, s.x_hat, s.d_hat, s.f_known, s.b, [s.d_ub, int(s.status), s.n_active, s.du_norm,
                                                                   s.residual, s.slack, s.x_tilde_norm]])


CASES = [
    ("paper.py", {"secondary_model": True}, FilterConfig()),
    ("paper.py", {"secondary_model": False}, FilterConfig(beta=6.0)),
    ("paper.py", {"secondary_model": False}, FilterConfig(mode="robust")),
    ("paper.py", {"secondary_model": True}, FilterConfig(mode="model")),
    ("robot.py", {}, None),
    ("robot.py", {}, FilterConfig(mode="robust")),
    ("acc.py", {}, None),
    ("pendulum.py", {}, None),
    ("linear.py", {}, None),
    ("timevarying.py", {}, None),
]


@pytest.mark.parametrize("case", CASES, ids=[f"{c[0][:-3]}-{(c[2] or FilterConfig()).mode.value}" for c in CASES])
def test_lean_step_equals_the_numpy_form_bit_for_bit(case):
    file, params, cfg = case
    system = load_description(DESCRIPTIONS_DIR / file)
    cfg = cfg or system.config
    lean = system.build_filter(params, cfg)
    ref = system.build_filter(params, cfg)     # its callbacks and a QP of its own
    qp = SafetyQP(ref.m, ref.barrier.r, k=ref.qp.k, box=ref.qp.box, residual_tol=cfg.residual_tol,
                  max_iter=cfg.qp_max_iter)
    obs = NumpyObserver(ref.n, cfg.alpha, cfg.k_d, cfg.beta)
    p = system.bound_params(params)
    rng = np.random.default_rng(RNG_SEED)
    lo, hi = system.sample_lower, system.sample_upper
    x = 0.5 * (lo + hi)
    h = 1e-3
    nominal = system.nominal or (lambda t, x, p: rng.uniform(-3.0, 3.0, system.m))
    solved = 0
    for k in range(1500):
        t = k * h
        if k % 300 == 150:   # jump to a random state near the boundary of the sample box
            x = lo + (hi - lo) * rng.uniform(0.0, 1.0, system.n)
        u_nom = np.asarray(nominal(t, x, p), dtype=float)
        got = lean_step(lean, t, x, u_nom, h)
        want, qp_solved = numpy_step(ref, qp, obs, 0.0, t, x, u_nom, h)
        assert np.array_equal(bits(got), bits(want)), (k, got.tolist(), want.tolist())
        solved += qp_solved
        # a crude plant: x follows the safe input plus a bounded drift, kept in the sample box
        x = np.clip(x + h * (np.resize(got[:system.m], system.n) + 0.3 * np.sin(x)), lo, hi)
    assert solved >= 20, f"only {solved} QP solves: the comparison did not reach the constrained case"
