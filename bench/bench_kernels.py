"""numpy against Python floats on the 2-vectors of one control step: cost and equality.

Each kernel of the hot path is timed in its numpy form (what ``SafetyFilter.step`` did
before it was made lean) and in the form it has now, on the same inputs, and the two
results are compared bit for bit over many random inputs. The dot product is timed too,
although the filter keeps numpy's: numpy (OpenBLAS) may evaluate a0 b0 + a1 b1 with a
fused multiply-add, so the Python sum differs in the last bit in a fraction of the cases
(shown), and the filter's results would change.

Usage::

    python bench/bench_kernels.py [--samples N]

Timings are medians of 5 repeats of ``timeit`` (ns per call, one process, one after
the other); the machine's load changes them, not their ratios much.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import timeit
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_ROOT))  # the checkout, for bench.checkout
from bench.checkout import use_checkout  # noqa: E402

use_checkout(_ROOT)  # this checkout, installed or not

from rise_cbf.rise_cbf_filter.bounds import chi  # noqa: E402

LIMIT2 = 1e100 * 1e100


def _numpy_observer(x, x_hat, d0, integral, rate, alpha, k_d, beta, h):
    """estimate + advance of the observer with arrays (the former form)."""
    xt = x - x_hat
    d_hat = xt * k_d
    d_hat += d0
    d_hat += integral
    dx = rate + d_hat
    dx += xt * alpha
    dx *= h
    dx += x_hat
    di = xt * (k_d * alpha + 1.0)
    norm = float(np.sqrt(xt @ xt))
    di += (xt / norm) * beta if norm != 0.0 else 0.0
    di *= h
    di += integral
    return d_hat, dx, di


def _list_observer(x, x_hat, d0, integral, rate, alpha, k_d, beta, h, buf):
    """The same on lists of floats (the current form; ||x_tilde||^2 from numpy's dot)."""
    xt = [a - b for a, b in zip(x, x_hat)]
    d_hat = [(e * k_d + c) + i for e, c, i in zip(xt, d0, integral)]
    buf[:] = xt
    norm = math.sqrt(float(np.vdot(buf, buf)))
    dx = [((r + d) + e * alpha) * h + xh for r, d, e, xh in zip(rate, d_hat, xt, x_hat)]
    c = k_d * alpha + 1.0
    if norm != 0.0:
        di = [(e * c + (e / norm) * beta) * h + i for e, i in zip(xt, integral)]
    else:
        di = [(e * c + 0.0) * h + i for e, i in zip(xt, integral)]
    return d_hat, dx, di


def _list_chi(norms, gd, d_ub, d_bar):
    out = []
    for nrm, g in zip(norms, gd):
        lo, hi = d_bar * nrm, g + d_ub * nrm
        out.append(lo if (lo < hi or lo != lo) else hi)
    return out


def _time(fn, number):
    return float(np.median(timeit.repeat(fn, number=number, repeat=5))) / number * 1e9


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--samples", type=int, default=20000, help="random inputs for the equality checks")
    p.add_argument("--number", type=int, default=20000, help="calls per timing repeat")
    args = p.parse_args(argv)
    rng = np.random.default_rng(3)
    jac = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    jac_list = jac.tolist()
    norms = [math.sqrt(sum(v * v for v in row)) for row in jac_list]
    x, x_hat, d0, integral, rate = (rng.standard_normal(2) for _ in range(5))
    xl, xhl, d0l, il, rl = (v.tolist() for v in (x, x_hat, d0, integral, rate))
    buf = np.zeros(2)
    gains = (8.0, 2.0, 1.5, 1e-4)
    n = args.number
    rows = []

    def row(name, numpy_fn, python_fn, equal):
        a, b = _time(numpy_fn, n), _time(python_fn, n)
        rows.append((name, a, b, equal))

    # input check: ||v||^2 <= limit^2 (numpy's vdot) against math.hypot with a margin
    row("input check, 2 inputs (vdot vs hypot)", lambda: (float(np.vdot(x, x)) <= LIMIT2, float(np.vdot(rate, rate)) <= LIMIT2),
        lambda: (math.hypot(*xl) <= 1e100 * (1 - 1e-9), math.hypot(*rl) <= 1e100 * (1 - 1e-9)),
        "same decision (the exact check runs within 1e-9 of the limit)")

    # observer estimate + advance
    eq = 0
    for _ in range(args.samples):
        v = [rng.standard_normal(2) * 10.0 ** rng.uniform(-4, 2, 2) for _ in range(5)]
        a = _numpy_observer(*v, *gains)
        b = _list_observer(*(w.tolist() for w in v), *gains, buf)
        eq += all(np.array_equal(np.asarray(p_, float).view(np.uint64), np.asarray(q_, float).view(np.uint64))
                  for p_, q_ in zip(a, b))
    row("observer estimate + advance (n = 2)", lambda: _numpy_observer(x, x_hat, d0, integral, rate, *gains),
        lambda: _list_observer(xl, xhl, d0l, il, rl, *gains, buf), f"bitwise equal in {eq}/{args.samples}")

    # chi: bounds.chi against the list form with numpy's J @ d_hat
    eq = 0
    for _ in range(args.samples):
        d_hat = rng.standard_normal(2) * 10.0 ** rng.uniform(-4, 1, 2)
        d_ub = float(rng.uniform(0.0, 3.0))
        a = chi(jac, d_hat, d_ub, 3.0)
        b = _list_chi(norms, (jac @ d_hat).tolist(), d_ub, 3.0)
        eq += np.array_equal(a.view(np.uint64), np.asarray(b).view(np.uint64))
    row("chi, r = 4 (bounds.chi vs J @ d_hat + list)", lambda: chi(jac, x, 0.5, 3.0),
        lambda: _list_chi(norms, (jac @ x).tolist(), 0.5, 3.0), f"bitwise equal in {eq}/{args.samples}")

    # element-wise: x - x_hat
    row("element-wise difference of 2-vectors", lambda: x - x_hat, lambda: [a - b for a, b in zip(xl, xhl)],
        "always equal (the same IEEE operation)")

    # nominal feasibility of u_nom: max(A u - b) <= 0 etc. (numpy max) against one product + Python
    up = rng.uniform(0.5, 2.0, 4)
    upl = up.tolist()
    lo = np.full(4, -np.inf)
    lol = lo.tolist()

    def numpy_feasible():
        au = jac @ x
        above = float(np.max(au - up))
        below = float(np.max(lo - au))
        return max(above, below, 0.0) == 0.0, int(np.count_nonzero(np.abs(jac @ x - up) <= 1e-7)
                                                   + np.count_nonzero(np.abs(jac @ x - lo) <= 1e-7))

    def python_feasible():
        au = (jac @ x).tolist()
        ok = all(p_ - b_ <= 0.0 for p_, b_ in zip(au, upl)) and all(b_ - p_ <= 0.0 for p_, b_ in zip(au, lol))
        return ok, sum(1 for p_, b_ in zip(au, upl) if abs(p_ - b_) <= 1e-7) + sum(
            1 for p_, b_ in zip(au, lol) if abs(p_ - b_) <= 1e-7)

    row("QP: u_nom feasible? + active rows (r = 4)", numpy_feasible, python_feasible,
        "same decision and count (same products A u)")

    # the dot product: kept in numpy
    diff = 0
    for _ in range(args.samples):
        a_, b_ = rng.standard_normal(2) * 10.0 ** rng.uniform(-3, 3, 2), rng.standard_normal(2)
        diff += float(a_ @ b_) != a_[0] * b_[0] + a_[1] * b_[1]
    row("dot product of 2-vectors (kept in numpy)", lambda: float(x @ rate), lambda: xl[0] * rl[0] + xl[1] * rl[1],
        f"DIFFERS in {diff}/{args.samples} (fused multiply-add): not used")

    print(f"{'kernel':46s} {'numpy ns':>9s} {'python ns':>9s} {'ratio':>6s}  result")
    for name, a, b, equal in rows:
        print(f"{name:46s} {a:9.0f} {b:9.0f} {a / b:6.1f}  {equal}")
    print(f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
