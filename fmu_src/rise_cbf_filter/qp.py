"""The CBF-QP (14) solved with OSQP (or DAQP, see below): set up once, updated at every step.

    min_u ||u - u_nom||^2   s.t.  A_bar u <= b_bar   (barrier rows, Gamma_bar <= -gamma)
                                  A_u u <= b_u       (input rows, psi <= 0)
                                  lower <= u <= upper

OSQP's defaults (eps 1e-3) are far too loose for a safety filter checked against
barrier margins of 1e-3, so the solver runs with eps 1e-10, and every returned u is
checked against the constraints: a violation above ``residual_tol`` is never reported
as optimal. Polishing is off: OSQP 1.x prints "Polishing not needed" to stdout whenever
no constraint is active, whatever ``verbose`` says; at eps 1e-10 the ADMM iterate alone
meets the constraints to ~1e-10. When u_nom already satisfies every row it is the exact
optimum and OSQP is not called.

Failure policy (documented for the FMU too):

* ``OPTIMAL``: the QP was solved and u satisfies every row to ``residual_tol``.
* ``INFEASIBLE``: OSQP proved the QP primal infeasible. u is the solution of the
  slack-relaxed QP ``min ||u - u_nom||^2 + rho ||s||^2, A_bar u - s <= b_bar, s >= 0`` (rho = 1e3)
  with the input constraints kept hard; ``slack`` is max_i s_i > 0 (how far the barrier
  rows are violated).
* ``INACCURATE``: OSQP stopped without converging (or with a solution violating a row
  by more than ``residual_tol``). If its last iterate meets every row to
  ``residual_tol``, that iterate is returned (safe, perhaps not optimal; slack 0);
  otherwise u is the relaxed QP's solution, as above.
* Before either fallback, a solve that missed ``residual_tol`` (or claimed infeasibility)
  is repeated once, cold, with every row divided by its norm (the same feasible set):
  rows of very different norms, e.g. a barrier gradient of 5e-5 beside rows of norm 1,
  otherwise meet OSQP's tolerances on the scaled problem while the small row is violated
  (hypothesis found one: ``INACCURATE`` with a violation of 2e-4 on a problem with an LP
  margin of 5e-5). When that solve meets every row it is the result (``OPTIMAL``).
  If not, the exact dense active-set solver DAQP (MIT, a dependency; optional in an FMU's
  host) decides: its solution when it meets every row (``OPTIMAL``), or ``INFEASIBLE``
  when it proves infeasibility. ADMM can stall at a degenerate vertex (two rows meeting at
  an acute angle: max_iter at eps 1e-10, hypothesis found a violation of 0.0105 returned).
* ``FAILED``: the relaxed QP failed too (or the input bounds contradict each
  other, lower > upper); u is the previous u (held; 0 before the first solve). Raised
  as :class:`QPFailedError` when ``raise_on_failure`` is set.

Solver choice (``solver`` / the configuration's ``qp_solver``, docs/qp_scaling.md): ``"osqp"``
is the path above. ``"daqp"`` solves the QP first with DAQP (a dense dual active-set method,
exact to rounding, cold-started at every solve so the state stays history-free): its u is
``OPTIMAL`` when it meets every row to ``residual_tol``; a proof of infeasibility gives
``INFEASIBLE`` with the same slack-relaxed u as above; anything else (cycling, iteration
limit, a u missing ``residual_tol``) hands the step to OSQP's path. ``"auto"`` is OSQP for
m < ``AUTO_DAQP_MIN_M`` (every recorded result, bit for bit) and DAQP from there on when it
is installed (measured: bench/bench_qp_scaling.py).

Data the solver cannot be trusted with raise :class:`QPDataError` before OSQP is
called (nothing is changed): a NaN or infinite entry in A_bar, b_bar, A_u or u_nom,
a NaN bound, or a finite entry larger in magnitude than ``QP_DATA_LIMIT`` (1e20:
OSQP treats 1e30 as infinity, rejects some data beyond it with nothing but a line on
stdout, and its cost scaling breaks down for |q| ~ 1e50).

Reproducibility: every solve depends only on the data, on the previous solution (the
explicit warm start) and on the ADMM step rho, all three held in :meth:`get_state`.
OSQP recomputes its Ruiz scaling on every matrix update from the stored data, which
still carries the previous step's q (the cost scaling uses ||q||) and the previous
scaling's rounding; :meth:`solve` therefore writes q = 0 and P, A exactly before the
scaling is recomputed, and only then the new q, l, u, so that the scaling is a
function of the current data alone (when A has not changed since the last solve, e.g. a
constant Jacobian, the matrix update is skipped: it would recompute that same scaling
and factorization). rho adapts by iteration count (every
``adaptive_rho_interval`` = 50 iterations, never by time). After a solve that did not
succeed, the warm start is zero and rho back at its setup value (an infeasible QP
leaves a dual of ~1e9 and rho ~1e6 behind, which made every later solve run into
max_iter). A restored state hence reproduces the following solves bit for bit, also
in a fresh instance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

import numpy as np
import osqp
import scipy.sparse as sp

#: Solvers of the QP (14) (the configuration's ``qp_solver``): OSQP (ADMM, the recorded results'),
#: DAQP (an exact dual active-set method on the dense problem), or the choice by size.
QP_SOLVERS = ("auto", "osqp", "daqp")

#: ``"auto"`` solves with DAQP when the input dimension m is at least this and with OSQP
#: below it (measured with bench/bench_qp_scaling.py, docs/qp_scaling.md: OSQP is as fast
#: as DAQP or faster only at m <= 2, and every recorded golden has m <= 2, so they keep OSQP's bits).
AUTO_DAQP_MIN_M = 3

#: DAQP's settings on the main QP: a primal tolerance far below any ``residual_tol``.
DAQP_PRIMAL_TOL = 1e-12

#: OSQP settings that make u meet the constraints to ~1e-10 without printing anything
#: (polishing prints to stdout even with verbose=False, see the module docstring).
OSQP_SETTINGS = dict(
    verbose=False, eps_abs=1e-10, eps_rel=1e-10, eps_prim_inf=1e-9, eps_dual_inf=1e-9,
    polishing=False, max_iter=20000, warm_starting=True, adaptive_rho_interval=50,
)

#: Iteration budget of the QP by default (the relaxed QP gets RELAXED_ITER_FACTOR times it).
DEFAULT_MAX_ITER = 20000
RELAXED_ITER_FACTOR = 5

#: Largest magnitude of a finite QP entry handed to OSQP (see the module docstring).
QP_DATA_LIMIT = 1e20

#: The fast data check accepts norms up to this (the exact check decides above it).
_FAST_DATA_LIMIT = QP_DATA_LIMIT * (1.0 - 1e-9)

#: OSQP's ADMM step at setup (its default); the relaxed QP starts every solve from it.
RHO_SETUP = 0.1

#: Penalty on the squared slack of the relaxed QP. Larger values make the ADMM iteration
#: crawl on this degenerate problem (1e4: ~40,000 iterations); 1e3 converges in a few
#: thousand, and the relaxed u then trades at most ~||u - u_nom|| / 1e3 of extra slack.
SLACK_PENALTY = 1e3

#: Newton steps of the relaxed QP by DAQP (:meth:`SafetyQP._solve_relaxed_newton`) before OSQP takes over.
RELAXED_NEWTON_STEPS = 50
#: A Newton step this small (relative to 1 + max |u|) ends the relaxed QP's Newton method (rounding).
RELAXED_NEWTON_TOL = 1e-12

#: What DAQP is given for an infinite bound.
DAQP_INFINITY = 1e30

#: The relaxed QP runs only on failure steps; it may take more iterations.
RELAXED_SETTINGS = dict(OSQP_SETTINGS, eps_abs=1e-9, eps_rel=1e-9, max_iter=100000)

_DAQP_FLAGS = {1: "optimal", 2: "soft optimal", -1: "primal infeasible", -2: "cycling", -3: "unbounded",
               -4: "iteration limit", -5: "nonconvex", -6: "overdetermined initial active set",
               -7: "time limit"}


def daqp_available() -> bool:
    """True when the DAQP package can be imported (a dependency; optional in an FMU's host)."""
    try:
        import daqp  # noqa: F401  (optional dependency: optional in an FMU's host)
    except ImportError:
        return False
    return True


def resolve_solver(solver: str, m: int) -> str:
    """The solver that runs for ``solver`` in :data:`QP_SOLVERS` and m inputs: ``"osqp"`` or ``"daqp"``.

    ``"auto"`` is DAQP for m >= :data:`AUTO_DAQP_MIN_M` when DAQP is installed, OSQP otherwise.

    Raises
    ------
    ValueError
        ``solver`` not in :data:`QP_SOLVERS`, or ``"daqp"`` without DAQP installed.
    """
    if not isinstance(solver, str) or solver not in QP_SOLVERS:
        raise ValueError(f"qp_solver: got {solver!r}, expected one of " + ", ".join(repr(s) for s in QP_SOLVERS))
    if solver == "osqp":
        return "osqp"
    if solver == "daqp":
        if not daqp_available():
            raise ValueError("qp_solver: got 'daqp', expected 'auto' or 'osqp' (the DAQP package is not "
                             "installed here: pip install daqp==0.11.0)")
        return "daqp"
    return "daqp" if int(m) >= AUTO_DAQP_MIN_M and daqp_available() else "osqp"


_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_INFEASIBLE = (int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE),
               int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE))


class QPStatus(IntEnum):
    """Outcome of one safety-filter solve (the FMU's ``qp_status`` output)."""

    OPTIMAL = 1
    INFEASIBLE = 2
    INACCURATE = 3
    FAILED = 4


class QPFailedError(RuntimeError):
    """The QP and its relaxation both failed (only with ``raise_on_failure``)."""


class QPDataError(ValueError):
    """QP data that OSQP cannot be trusted with: non-finite, or beyond ``QP_DATA_LIMIT``.

    Attributes
    ----------
    what : str
        Which entry, e.g. ``b_bar[2]`` (barrier row 2) or ``A_bar[1, 2]``.
    value : float
    """

    def __init__(self, what: str, value: float, limit: float = QP_DATA_LIMIT):
        self.what, self.value = what, value
        expected = f"|{what}| <= {limit:g}" if math.isfinite(value) else "a finite number"
        super().__init__(f"QP data '{what}': got {value!r}, expected {expected}")


class QPValues(NamedTuple):
    """What :meth:`SafetyQP.solve_values` returns on the hot path: :class:`QPResult`'s fields
    with the input as an array and as a list of floats (a tuple, built without copies)."""

    u: np.ndarray
    u_list: list
    status: "QPStatus"
    residual: float
    n_active: int
    slack: float
    solver_status: str


#: Builds a named tuple from a plain one in C (a NamedTuple's own __new__ is a Python call).
_new_tuple = tuple.__new__


@dataclass
class QPResult:
    """One solve.

    Attributes
    ----------
    u : ndarray, shape (m,)
        The returned input (see the module's failure policy).
    status : QPStatus
    residual : float
        max over all rows of the constraint violation of u in the *original* QP.
    n_active : int
        Rows of the original QP active at u (within ``active_tol``).
    slack : float
        Largest slack of the relaxed QP; 0 when OPTIMAL.
    solver_status : str
        OSQP's own status string of the original QP.
    """

    u: np.ndarray
    status: QPStatus
    residual: float
    n_active: int
    slack: float
    solver_status: str


def _compiled(solver: osqp.OSQP):
    """The compiled OSQPSolver inside an ``osqp.OSQP`` (osqp 1.x), checked for what we call."""
    ext = getattr(solver, "_solver", None)
    needed = ("update_data_vec", "update_data_mat", "warm_start", "solve", "update_rho", "get_settings", "info",
              "solution")
    missing = [name for name in needed if not hasattr(ext, name)]
    if missing:
        raise RuntimeError(f"osqp {osqp.__version__}: its OSQP object has no compiled solver with {missing} "
                           "(expected osqp 1.x, as pyproject.toml requires)")
    return ext


def _exact_line_search(e: np.ndarray, step: np.ndarray, alpha: np.ndarray, beta: np.ndarray, rho: float) -> float:
    """argmin over t in [0, 1] of ||e + t step||^2 + rho sum_i max(0, alpha_i + t beta_i)^2 (convex,
    piecewise quadratic in t): the zero of its nondecreasing, piecewise linear derivative
    g(t) / 2 = e.step + t step.step + rho sum_{i active at t} (alpha_i beta_i + t beta_i^2),
    exactly. Row i is active where alpha_i + t beta_i > 0; the active set changes at the
    breakpoints -alpha_i / beta_i in (0, 1), whose sorted cumulative sums give g on every
    piece (vectorized: O(r log r))."""
    c0, c1 = float(np.dot(e, step)), float(np.dot(step, step))
    ab, bb = alpha * beta, beta * beta
    start = (alpha > 0.0) | ((alpha == 0.0) & (beta > 0.0))
    a_sum, b_sum = float(np.sum(ab[start])), float(np.sum(bb[start]))

    def slope(t, a_s, b_s):
        return c0 + t * c1 + rho * (a_s + t * b_s)

    if slope(0.0, a_sum, b_sum) >= 0.0:
        return 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        cut = -alpha / beta
    enter = (beta > 0.0) & (alpha < 0.0) & (cut < 1.0)
    leave = (beta < 0.0) & (alpha > 0.0) & (cut < 1.0)
    events = np.flatnonzero(enter | leave)
    if events.size == 0:
        ends_a, ends_b = a_sum, b_sum
    else:
        order = events[np.argsort(cut[events], kind="stable")]
        sign = np.where(enter[order], 1.0, -1.0)
        t_ev = cut[order]
        # g just before each event (the coefficients of the piece that ends there)
        cum_a = a_sum + np.concatenate([[0.0], np.cumsum(sign * ab[order])])
        cum_b = b_sum + np.concatenate([[0.0], np.cumsum(sign * bb[order])])
        g_ev = c0 + t_ev * c1 + rho * (cum_a[:-1] + t_ev * cum_b[:-1])
        hit = np.flatnonzero(g_ev >= 0.0)
        if hit.size:
            k = int(hit[0])
            a_s, b_s = float(cum_a[k]), float(cum_b[k])
            lo = float(t_ev[k - 1]) if k > 0 else 0.0
            den = c1 + rho * b_s
            t = -(c0 + rho * a_s) / den if den > 0.0 else float(t_ev[k])
            return min(float(t_ev[k]), max(lo, t))
        ends_a, ends_b = float(cum_a[-1]), float(cum_b[-1])
    if slope(1.0, ends_a, ends_b) <= 0.0:
        return 1.0
    den = c1 + rho * ends_b
    lo = float(cut[events].max()) if events.size else 0.0
    t = -(c0 + rho * ends_a) / den if den > 0.0 else 1.0
    return min(1.0, max(lo, t))


def _dense_csc(rows: int, cols: int) -> sp.csc_matrix:
    """A csc matrix with every entry structurally nonzero (so Ax updates keep the pattern)."""
    data = np.ones(rows * cols)
    indices = np.tile(np.arange(rows), cols)
    indptr = np.arange(0, rows * cols + 1, rows)
    return sp.csc_matrix((data, indices, indptr), shape=(rows, cols))


class SafetyQP:
    """OSQP instance for (14) with r barrier rows, k input rows and optional box bounds.

    Parameters
    ----------
    m : int
        Input dimension.
    r : int
        Number of barrier rows.
    k : int
        Number of general linear input rows.
    box : bool
        Whether lower <= u <= upper rows are present.
    residual_tol : float
        Largest accepted constraint violation.
    raise_on_failure : bool
        Raise :class:`QPFailedError` instead of returning ``FAILED``.
    active_tol : float
        A row counts as active within this distance of its bound.
    max_iter : int
        Iteration budget of one solve, OSQP's and DAQP's (the relaxed QP gets
        ``RELAXED_ITER_FACTOR`` times it).
    solver : str
        One of :data:`QP_SOLVERS`: ``"osqp"`` (default here; ADMM as described above),
        ``"daqp"`` (the dense active-set solver DAQP first, see :meth:`_solve_daqp`), or
        ``"auto"`` (:func:`resolve_solver`: DAQP from m = :data:`AUTO_DAQP_MIN_M` on).
        :attr:`solver` is the one that runs.
    """

    def __init__(self, m: int, r: int, k: int = 0, box: bool = False, residual_tol: float = 1e-8,
                 raise_on_failure: bool = False, active_tol: float = 1e-7, max_iter: int = DEFAULT_MAX_ITER,
                 solver: str = "osqp"):
        self.m, self.r, self.k, self.box = int(m), int(r), int(k), bool(box)
        self.solver = resolve_solver(solver, self.m)
        self.residual_tol = float(residual_tol)
        self.active_tol = float(active_tol)
        self.raise_on_failure = bool(raise_on_failure)
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
            raise ValueError(f"max_iter: got {max_iter!r}, expected an integer >= 1")
        self.max_iter = int(max_iter)
        nb = self.m if self.box else 0
        self.n_rows = self.r + self.k + nb
        self._a = np.zeros((self.n_rows, self.m))
        if self.box:
            self._a[self.r + self.k:] = np.eye(self.m)
        self._a_flat = self._a.reshape(-1)          # a view: data checks without a copy
        self._upper = np.full(self.n_rows, np.inf)
        self._b_bar_view = self._upper[:self.r]
        self._lower = np.full(self.n_rows, -np.inf)
        self._q = np.zeros(self.m)
        self._q_zero = np.zeros(self.m)
        self._p_diag = np.full(self.m, 2.0)
        self._u_prev = np.zeros(self.m)
        # the warm start of the next solve: the previous solution (primal, dual)
        self._ws_x = np.zeros(self.m)
        self._ws_y = np.zeros(self.n_rows)

        # the builtin algebra, always: OSQP() without it tries to import osqp_cuda and osqp_mkl
        # on every construction (each failed import scans all of sys.path), and a host with
        # one of them installed would get other bits
        self._solver = osqp.OSQP(algebra="builtin")
        self._solver.setup(sp.csc_matrix(2.0 * np.eye(self.m)), self._q, _dense_csc(self.n_rows, self.m),
                           self._lower, np.zeros(self.n_rows), **dict(OSQP_SETTINGS, max_iter=self.max_iter))
        # the relaxed QP's OSQP instance (lifted, dense: (r + m) x (2r + m)) is set up on first
        # use (_setup_lifted): at r = 1,325 its setup alone factorizes ~4 million entries, and with
        # DAQP the relaxed QP is solved without it (_solve_relaxed_newton)
        self._ext_relaxed = None
        # the compiled solver, driven directly (the Python wrapper's update/solve cost ~15 us more)
        self._ext = _compiled(self._solver)
        self._infinity = float(self._solver.constant("OSQP_INFTY"))
        self._lo_buf, self._up_buf = np.zeros(self.n_rows), np.zeros(self.n_rows)
        self._rho_setup = self.rho
        # the bounds as Python floats (mirrors of _upper, _lower) and the held constant A rows
        self._up_list = self._upper.tolist()
        self._lo_list = self._lower.tolist()
        self._a_bar_held = None
        self._a_ok = None
        self._a_loaded = False  # True while OSQP holds the current A (see _run)
        self._daqp = None
        if self.solver == "daqp":
            self._setup_daqp()

    # --- OSQP's hidden state ------------------------------------------------------------
    @property
    def rho(self) -> float:
        """OSQP's current ADMM step rho of the main QP (adapted during solves)."""
        return float(self._ext.get_settings().rho)

    def reset(self) -> None:
        """Back to the state after construction: no held input, no warm start, rho at setup."""
        self._u_prev[:] = 0.0
        self._ws_x[:] = 0.0
        self._ws_y[:] = 0.0
        self._ext.update_rho(self._rho_setup)

    # --- solving ------------------------------------------------------------------------
    def solve(self, u_nom: np.ndarray, a_bar: np.ndarray, b_bar: np.ndarray,
              a_u: np.ndarray | None = None, b_u: np.ndarray | None = None,
              lower: np.ndarray | None = None, upper: np.ndarray | None = None) -> QPResult:
        """Solve (14) for one step.

        Parameters
        ----------
        u_nom : ndarray, shape (m,)
        a_bar : ndarray, shape (r, m)
            Barrier rows grad B_i^T g(x).
        b_bar : ndarray, shape (r,)
            -gamma_i - grad B_i^T f - chi_i.
        a_u, b_u : ndarray, shapes (k, m), (k,), optional
        lower, upper : ndarray, shape (m,), optional
            Box bounds (required when the QP was built with ``box=True``).

        Returns
        -------
        QPResult

        Raises
        ------
        QPDataError
            A non-finite entry, or a finite one beyond ``QP_DATA_LIMIT`` (nothing is changed).
        QPFailedError
            Only with ``raise_on_failure``, when the result would be ``FAILED``.
        """
        u_nom = np.asarray(u_nom, dtype=float)
        res = self.solve_values(u_nom, u_nom.tolist(), a_bar, np.asarray(b_bar, dtype=float).tolist(),
                                a_u, b_u, lower, upper)
        return QPResult(u=res.u, status=res.status, residual=res.residual, n_active=res.n_active,
                        slack=res.slack, solver_status=res.solver_status)

    def solve_values(self, u_nom: np.ndarray, u_nom_list: list, a_bar: np.ndarray, b_bar: list,
                    a_u=None, b_u=None, lower=None, upper=None, a_bar_constant: bool = False) -> QPValues:
        """:meth:`solve` on the hot path: the vectors as lists of floats as well.

        Parameters
        ----------
        u_nom : ndarray (m,) and u_nom_list : list, the same values
        a_bar : ndarray (r, m)
        b_bar : list of r floats
        a_u, b_u, lower, upper : as for :meth:`solve`
        a_bar_constant : bool
            True when ``a_bar`` is the same read-only array as at the previous call (the
            caller's cache of a constant Jacobian): its copy and its data check are reused.

        Returns
        -------
        QPValues
            ``u`` a new array, ``u_list`` its values; the rest as in :class:`QPResult`.

        Notes
        -----
        Every number is the one :meth:`solve` computed before this path existed: the
        constraint products A u are numpy's (they may use fused multiply-adds), every
        comparison is made on those values, and a check that Python floats cannot decide
        exactly (a norm within 1e-9 of a limit, a NaN) falls back to the numpy check.
        """
        r, k = self.r, self.k
        a, up, lo = self._a, self._upper, self._lower
        if not (a_bar_constant and a_bar is self._a_bar_held):
            a[:r] = a_bar
            self._a_bar_held = a_bar if a_bar_constant else None
            self._a_ok = None
            self._a_loaded = False
            self._daqp_a_loaded = False
        up[:r] = b_bar
        up_l = self._up_list
        up_l[:r] = b_bar
        if k:
            a[r:r + k] = a_u
            up[r:r + k] = b_u
            up_l[r:r + k] = up[r:r + k].tolist()
            self._a_bar_held, self._a_ok, self._a_loaded = None, None, False
            self._daqp_a_loaded = False
        lo_l = self._lo_list
        if self.box:
            lo[r + k:] = lower
            up[r + k:] = upper
            lo_l[r + k:] = lo[r + k:].tolist()
            up_l[r + k:] = up[r + k:].tolist()
        if not self._data_ok(u_nom_list, b_bar, up_l, lo_l):
            self._check_data(u_nom)  # the exact check: raises QPDataError, or the data is fine after all
        if self.box and not all(l_ <= u_ for l_, u_ in zip(lo_l[r + k:], up_l[r + k:])):
            res = self._failed(u_nom, "inconsistent input bounds (lower > upper)")
            return _new_tuple(QPValues, (res.u, res.u.tolist(), res.status, res.residual, res.n_active, res.slack,
                                             res.solver_status))
        au = (a @ u_nom).tolist()
        if self._feasible(au, up_l, lo_l):
            # the unconstrained minimiser is feasible: it is the exact optimum
            u = np.array(u_nom, dtype=float)
            self._u_prev[:] = u
            return _new_tuple(QPValues, (u, list(u_nom_list), QPStatus.OPTIMAL, 0.0, self._count_active(au, up_l, lo_l),
                                         0.0, "nominal feasible"))
        daqp_tried = False
        if self._daqp is not None:
            res = self._solve_daqp(u_nom, up_l, lo_l)
            if isinstance(res, QPValues):
                return res
            daqp_tried, daqp_text = True, res  # DAQP did not decide: OSQP's path below
        np.multiply(u_nom, -2.0, out=self._q)
        status_val, solver_status, x, y = self._run(
            self._ext, self._q_zero, self._p_diag, None if self._a_loaded else a.ravel(order="F"), self._q, lo, up,
            self._ws_x, self._ws_y, self._lo_buf, self._up_buf, self._infinity)
        self._a_loaded = True  # OSQP holds A (and its scaling, computed with q = 0) of these rows
        if status_val == _SOLVED:
            self._ws_x[:] = x
            self._ws_y[:] = y
        else:
            # an unsolved iterate (an infeasibility certificate's dual ~1e9, a rho adapted
            # to 1e6) would slow every following solve down to max_iter: start afresh
            self._ws_x[:] = 0.0
            self._ws_y[:] = 0.0
            self._ext.update_rho(self._rho_setup)
        status = QPStatus.OPTIMAL
        slack = 0.0
        u = x
        infeasible = status_val in _INFEASIBLE
        if infeasible:
            residual = np.inf
        else:
            au = (a @ u).tolist()
            residual = self._violation_of(au, up_l, lo_l, u)
        if not residual <= self.residual_tol:
            # rows of very different norms (a gradient ~1e-5 beside ones ~1) defeat OSQP's
            # tolerances on the original rows: solve once more with every row scaled to norm 1
            x_eq = self._solve_equilibrated()
            if x_eq is not None:
                au_eq = (a @ x_eq).tolist()
                residual_eq = self._violation_of(au_eq, up_l, lo_l, x_eq)
                if residual_eq <= self.residual_tol:
                    u, au, residual, status_val, infeasible = x_eq, au_eq, residual_eq, _SOLVED, False
                    solver_status = "solved (rows scaled to norm 1)"
        if daqp_tried:
            solver_status = f"{solver_status} (DAQP first: {daqp_text})"
        elif not residual <= self.residual_tol:
            # OSQP's ADMM can stall at a degenerate vertex (max_iter at eps 1e-10): the exact
            # dense active-set solver decides (optimal, or infeasible) when it is installed
            exact, verdict = self._solve_exact(u_nom)
            if verdict == "optimal":
                au_ex = (a @ exact).tolist()
                residual_ex = self._violation_of(au_ex, up_l, lo_l, exact)
                if residual_ex <= self.residual_tol:
                    u, au, residual, status_val, infeasible = exact, au_ex, residual_ex, _SOLVED, False
                    solver_status = f"solved by DAQP (OSQP: {solver_status})"
            elif verdict == "infeasible":
                infeasible = True
                solver_status = f"primal infeasible (DAQP; OSQP: {solver_status})"
        if status_val != _SOLVED and residual <= self.residual_tol:
            # not converged, but the last iterate meets every row: safe, perhaps not optimal
            status = QPStatus.INACCURATE
        elif not residual <= self.residual_tol:
            status = QPStatus.INFEASIBLE if infeasible else QPStatus.INACCURATE
            u, slack = self._solve_relaxed(u_nom)
            if u is None:
                res = self._failed(u_nom, solver_status)
                return _new_tuple(QPValues, (res.u, res.u.tolist(), res.status, res.residual, res.n_active, res.slack,
                                             res.solver_status))
            residual = self._violation(u)
            au = (a @ u).tolist()
        u = np.array(u, dtype=float)
        self._u_prev[:] = u
        return _new_tuple(QPValues, (u, u.tolist(), status, float(residual), self._count_active(au, up_l, lo_l),
                                     float(slack), solver_status))

    def _data_ok(self, u_nom: list, b_bar: list, up: list, lo: list) -> bool:
        """True when :meth:`_check_data` would certainly pass: every norm below the limit
        by a margin (math.hypot is accurate to ~1 ulp, numpy's sums of squares to ~n ulp)
        and no NaN bound. False means "run the exact check" (NaN, inf, near the limit)."""
        lim = _FAST_DATA_LIMIT
        a_ok = self._a_ok
        if a_ok is None:
            a_ok = math.hypot(*self._a_flat.tolist()) <= lim
            if self._a_bar_held is not None:
                self._a_ok = a_ok
        if not (a_ok and math.hypot(*b_bar) <= lim and 2.0 * math.hypot(*u_nom) <= lim):
            return False
        if self.box or self.k:
            r = self.r
            for v in up[r:]:
                if v != v:
                    return False
            for v in lo[r:]:
                if v != v:
                    return False
        return True

    @staticmethod
    def _feasible(au: list, up: list, lo: list) -> bool:
        """``_violation(u) == 0.0`` from the products au = A u: every row met, no NaN."""
        for p, b in zip(au, up):
            if not p - b <= 0.0:
                return False
        for p, b in zip(au, lo):
            if not b - p <= 0.0:
                return False
        return True

    def _violation_of(self, au: list, up: list, lo: list, u: np.ndarray) -> float:
        """:meth:`_violation` from the products au = A u (the same value; an exact zero
        is taken from numpy, whose max decides the sign of a zero)."""
        above = max(p - b for p, b in zip(au, up))
        below = max(b - p for p, b in zip(au, lo))
        if above != above or below != below:
            return self._violation(u)  # NaN somewhere: numpy's max propagates it
        v = max(above, below, 0.0)
        if v == 0.0 and (above == 0.0 or below == 0.0):
            return self._violation(u)
        return v

    def _count_active(self, au: list, up: list, lo: list) -> int:
        """:meth:`_n_active` from the products au = A u."""
        tol = self.active_tol
        n = 0
        for p, b in zip(au, up):
            if abs(p - b) <= tol:
                n += 1
        for p, b in zip(au, lo):
            if abs(p - b) <= tol:
                n += 1
        return n

    @staticmethod
    def _run(ext, q_zero, p_diag, a_values, q, lower, upper, ws_x, ws_y, lo_buf, up_buf, infinity):
        """One OSQP solve whose outcome depends only on the arguments (module docstring).

        q = 0 before the matrix update makes the recomputed cost scaling independent of
        the previous q; P and A are written exactly (not unscaled and rescaled); the
        bounds are clipped to OSQP's infinity, as its Python wrapper does.
        ``a_values`` None: the solver already holds exactly these P and A, loaded this
        way (with q = 0) by an earlier call; loading them again would compute the same
        scaling and the same factorization, so only q and the bounds are written.

        Returns
        -------
        (int, str, ndarray, ndarray)
            OSQP's status value and text, the primal (n_u,) and dual (rows,) solution.
        """
        if a_values is not None:
            ext.update_data_vec(q_zero, None, None)
            ext.update_data_mat(p_diag, None, a_values, None)
        np.maximum(lower, -infinity, out=lo_buf)
        np.minimum(upper, infinity, out=up_buf)
        ext.update_data_vec(q, lo_buf, up_buf)
        ext.warm_start(ws_x, ws_y)
        ext.solve()
        info, solution = ext.info, ext.solution
        return info.status_val, info.status, solution.x, solution.y

    def _failed(self, u_nom, solver_status: str) -> QPResult:
        if self.raise_on_failure:
            raise QPFailedError(f"QP and its relaxation failed (OSQP: {solver_status})")
        u = self._u_prev.copy()
        return QPResult(u=u, status=QPStatus.FAILED, residual=float(self._violation(u)),
                        n_active=self._n_active(u), slack=self._barrier_violation(u), solver_status=solver_status)

    def _check_data(self, u_nom: np.ndarray) -> None:
        """Raise QPDataError unless ||A||_F, ||b_bar|| and ||2 u_nom|| are <= QP_DATA_LIMIT
        and no bound is NaN (three dot products when all is well)."""
        lim, r, k = QP_DATA_LIMIT, self.r, self.k
        sa = float(np.vdot(self._a_flat, self._a_flat))  # vdot: inf on overflow, no RuntimeWarning
        sb = float(np.vdot(self._b_bar_view, self._b_bar_view))
        su = 4.0 * float(np.vdot(u_nom, u_nom))
        if sa <= lim * lim and sb <= lim * lim and su <= lim * lim:
            if not (self.box or k) or not (np.any(np.isnan(self._upper[r:])) or np.any(np.isnan(self._lower[r:]))):
                return
        for i in range(self.n_rows):
            for j in range(self.m):
                v = float(self._a[i, j])
                if not abs(v) <= lim:
                    raise QPDataError(f"A_bar[{i + 1}, {j + 1}]" if i < r else f"A_u[{i - r + 1}, {j + 1}]", v)
        for i in range(r):
            v = float(self._upper[i])
            if not abs(v) <= lim:
                raise QPDataError(f"b_bar[{i + 1}]", v)
        for j in range(self.m):
            v = float(u_nom[j])
            if not abs(v) <= 0.5 * lim:
                raise QPDataError(f"u_nom[{j + 1}]", v, 0.5 * lim)
        for i in range(r, self.n_rows):
            for name, v in (("upper", self._upper[i]), ("lower", self._lower[i])):
                if math.isnan(v):
                    raise QPDataError(f"b_u[{i - r + 1}]" if i < r + k else f"{name}[{i - r - k + 1}]", float(v))
        # every entry in range, but a norm is not (the limit is on norms)
        for what, s2 in (("||A_bar||", sa), ("||b_bar||", sb), ("||2 u_nom||", su)):
            if not s2 <= lim * lim:
                raise QPDataError(what, float(np.sqrt(s2)))

    def _solve_equilibrated(self):
        """The QP of the current data (q already written) with each constraint row divided by
        its norm (the same feasible set), cold-started; its primal solution, or None when
        OSQP does not solve it. Runs only on steps whose first solve missed ``residual_tol``;
        the next solve loads the unscaled rows again."""
        n = self.r + self.k
        norms = np.sqrt(np.einsum("ij,ij->i", self._a[:n], self._a[:n]))
        scale = np.where(norms > 0.0, 1.0 / np.where(norms > 0.0, norms, 1.0), 1.0)
        # a row whose scaled bound would leave the data range (a norm ~1e-300) keeps its scale
        bounds = np.maximum(np.abs(np.nan_to_num(self._upper[:n], posinf=0.0, neginf=0.0)),
                            np.abs(np.nan_to_num(self._lower[:n], posinf=0.0, neginf=0.0)))
        scale[~(bounds * scale <= QP_DATA_LIMIT)] = 1.0
        a_eq = self._a.copy()
        a_eq[:n] *= scale[:, None]
        up_eq, lo_eq = self._upper.copy(), self._lower.copy()
        up_eq[:n] *= scale
        lo_eq[:n] *= scale
        self._ext.update_rho(self._rho_setup)
        status_val, _, x, _ = self._run(self._ext, self._q_zero, self._p_diag, a_eq.ravel(order="F"), self._q,
                                        lo_eq, up_eq, np.zeros_like(self._ws_x), np.zeros_like(self._ws_y),
                                        self._lo_buf, self._up_buf, self._infinity)
        self._a_loaded = False  # the solver holds the scaled rows now
        self._ext.update_rho(self._rho_setup)
        if status_val != _SOLVED or not np.all(np.isfinite(x)):
            return None
        return np.array(x, dtype=float)

    def _setup_daqp(self) -> None:
        """One DAQP workspace for the main QP (``solver="daqp"``): H = 2 I, the r + k general
        rows, the box as DAQP's simple bounds (they come first in its bound vectors)."""
        # optional dependency (solver="daqp" was checked against daqp_available); outside a
        # try, so that the FMU's build lists it among its runtime requirements
        import daqp
        n, m = self.r + self.k, self.m
        self._daqp_n_bounds = (m if self.box else 0) + n
        self._daqp_sense = np.zeros(self._daqp_n_bounds, dtype=np.int32)
        self._daqp = daqp.Model()
        flag, _ = self._daqp.setup(2.0 * np.eye(m), np.zeros(m), np.zeros((n, m)),
                                   np.ones(self._daqp_n_bounds), -np.ones(self._daqp_n_bounds))
        if flag < 0:
            raise RuntimeError(f"DAQP setup failed (exit flag {flag}) for m = {m}, {n} rows")
        self._daqp.settings = {"primal_tol": DAQP_PRIMAL_TOL, "iter_limit": self.max_iter}
        self._daqp_a_loaded = False

    def _solve_daqp(self, u_nom: np.ndarray, up_l: list, lo_l: list):
        """The main QP by DAQP (``solver="daqp"``), cold: every solve starts from an empty
        active set, so it depends on the current data alone (nothing to save in
        :meth:`get_state`). The bounds are clipped to +-:data:`DAQP_INFINITY`.

        Returns
        -------
        QPValues or str
            The step's result when DAQP decides: ``OPTIMAL`` (its u meets every row to
            ``residual_tol``), or, when it proves the QP infeasible, ``INFEASIBLE`` with the
            slack-relaxed QP's u (the same relaxation as OSQP's path; ``FAILED`` when that
            fails too). Otherwise (cycling, iteration limit, a u missing ``residual_tol``)
            the text of what DAQP did; the caller then runs OSQP's path.
        """
        n = self.r + self.k
        a, up, lo = self._a, self._upper, self._lower
        model = self._daqp
        if self.box:
            upper = np.concatenate([up[n:], up[:n]])
            lower = np.concatenate([lo[n:], lo[:n]])
        else:
            upper, lower = up.copy(), lo.copy()
        np.minimum(upper, DAQP_INFINITY, out=upper)
        np.maximum(lower, -DAQP_INFINITY, out=lower)
        self._daqp_sense[:] = 0  # cold: no working set carried over from the last solve
        if self._daqp_a_loaded:
            model.update(f=-2.0 * u_nom, bupper=upper, blower=lower, sense=self._daqp_sense)
        else:
            model.update(f=-2.0 * u_nom, A=np.array(a[:n]), bupper=upper, blower=lower, sense=self._daqp_sense)
            self._daqp_a_loaded = True
        x, _, flag, info = model.solve()
        text = _DAQP_FLAGS.get(int(flag), f"exit flag {int(flag)}")
        if flag == 1 and np.all(np.isfinite(x)):
            u = np.array(x, dtype=float)
            au = (a @ u).tolist()
            residual = self._violation_of(au, up_l, lo_l, u)
            if residual <= self.residual_tol:
                self._u_prev[:] = u
                return _new_tuple(QPValues, (u, u.tolist(), QPStatus.OPTIMAL, float(residual),
                                             self._count_active(au, up_l, lo_l), 0.0, "solved (DAQP)"))
            return f"optimal, but a row violated by {residual:.3g}"
        if flag == -1:
            solver_status = "primal infeasible (DAQP)"
            u, slack = self._solve_relaxed(u_nom)
            if u is None:
                res = self._failed(u_nom, solver_status)
                return QPValues(res.u, res.u.tolist(), res.status, res.residual, res.n_active, res.slack,
                                res.solver_status)
            u = np.array(u, dtype=float)
            au = (a @ u).tolist()
            self._u_prev[:] = u
            return QPValues(u, u.tolist(), QPStatus.INFEASIBLE, float(self._violation(u)),
                            self._count_active(au, up_l, lo_l), float(slack), solver_status)
        return text

    def _solve_exact(self, u_nom) -> tuple:
        """DAQP (a dual active-set method, exact to rounding) on the current data:
        (u, 'optimal'), (None, 'infeasible'), or (None, None) when DAQP is not installed or
        does not decide. Runs only on steps OSQP did not solve to ``residual_tol``."""
        try:
            import daqp  # optional dependency, see the except clause
        except ImportError:  # optional in an FMU's host: OSQP's own fallbacks still apply
            return None, None
        n, m = self.r + self.k, self.m
        rows = np.ascontiguousarray(self._a[:n])
        upper = np.minimum(self._upper[:n], DAQP_INFINITY)
        lower = np.maximum(self._lower[:n], -DAQP_INFINITY)
        if self.box:  # DAQP takes the first m bounds as simple bounds on u
            upper = np.concatenate([np.minimum(self._upper[n:], DAQP_INFINITY), upper])
            lower = np.concatenate([np.maximum(self._lower[n:], -DAQP_INFINITY), lower])
        # the iteration budget (``max_iter``, the FMU's qp_max_iter) holds for this solver too
        x, _, flag, _ = daqp.solve(2.0 * np.eye(m), -2.0 * np.asarray(u_nom, dtype=float), rows, upper, lower,
                                   primal_tol=1e-12, iter_limit=self.max_iter)
        if flag == 1 and np.all(np.isfinite(x)):
            return np.array(x, dtype=float), "optimal"
        if flag == -1:
            return None, "infeasible"
        return None, None

    def _solve_relaxed(self, u_nom):
        """The slack-relaxed QP (module docstring): (u, slack), or (None, inf) when it fails.

        With ``solver="daqp"`` (``"auto"`` from m = :data:`AUTO_DAQP_MIN_M`) it is solved
        in u alone by :meth:`_solve_relaxed_newton`; when that does not converge, and for
        ``"osqp"``, OSQP solves it lifted in (u, s) (dense data: at r = 1,325 rows one solve
        took 80 s, issue 23)."""
        if self._daqp is not None:
            u = self._solve_relaxed_newton(u_nom)
            if u is not None:
                return u, self._barrier_violation(u)
        return self._solve_relaxed_lifted(u_nom)

    def _relaxed_hard(self):
        """(rows (k, m), upper, lower) of the hard rows of the relaxed QP for DAQP: the box
        first (simple bounds), then the general input rows; infinite bounds clipped."""
        r, k, m = self.r, self.k, self.m
        rows = np.ascontiguousarray(self._a[r:r + k])
        upper = np.minimum(self._upper[r:r + k], DAQP_INFINITY)
        lower = np.maximum(self._lower[r:r + k], -DAQP_INFINITY)
        if self.box:
            upper = np.concatenate([np.minimum(self._upper[r + k:], DAQP_INFINITY), upper])
            lower = np.concatenate([np.maximum(self._lower[r + k:], -DAQP_INFINITY), lower])
        return rows, upper, lower

    def _solve_relaxed_newton(self, u_nom):
        """The relaxed QP in u alone: min phi(u) = ||u - u_nom||^2 + rho sum_i max(0, a_i u - b_i)^2
        over the hard rows (the input rows and the box), which is the lifted QP with s_i =
        max(0, a_i u - b_i) eliminated (rho = :data:`SLACK_PENALTY`). phi is convex with a
        piecewise linear gradient: a Newton method on the set V of violated barrier rows
        (Mangasarian's finite Newton method): each step solves, by DAQP, the dense m x m QP
        min ||u - u_nom||^2 + rho ||A_V u - b_V||^2 over the hard rows and moves to its
        solution by an exact line search on phi; it stops when the step leaves V
        unchanged after a full step, or when the step is below :data:`RELAXED_NEWTON_TOL`
        (u minimises that QP: grad phi is the gradient of its objective, so u is the exact
        optimum, to rounding). The data are the QP's rows (r x m), never the
        (r + m) x (2r + m) lifted problem. Cold, history-free. None when DAQP fails or
        :data:`RELAXED_NEWTON_STEPS` steps do not converge (the caller then runs OSQP).
        """
        import daqp  # optional dependency (self._daqp exists, so it is installed)
        m, r = self.m, self.r
        a, b = self._a[:r], self._upper[:r]
        finite = np.isfinite(b)
        rows, upper, lower = self._relaxed_hard()
        sense = np.zeros(len(upper), dtype=np.int32)
        u0 = np.asarray(u_nom, dtype=float)
        eye2 = 2.0 * np.eye(m)
        rho = SLACK_PENALTY
        u, active = None, None
        all_finite = bool(np.all(finite))
        if all_finite:
            a_f, b_f = a, b
        else:
            a_f, b_f = a[finite], b[finite]
        for _ in range(RELAXED_NEWTON_STEPS):
            if u is None and not self.k:
                # no general input rows: the start (the projection of u_nom) is a clip to the box
                u = np.clip(u0, self._lower[r:], self._upper[r:]) if self.box else u0.copy()
                active = finite & (a @ u - b > 0.0)
                continue
            if u is None:
                hess, grad = eye2, -2.0 * u0
            else:
                av, bv = a[active], b[active]
                hess = eye2 + (2.0 * rho) * (av.T @ av)
                grad = -2.0 * u0 - (2.0 * rho) * (av.T @ bv)
            x, _, flag, _ = daqp.solve(hess, grad, rows, upper, lower, sense, primal_tol=DAQP_PRIMAL_TOL,
                                       iter_limit=self.max_iter)
            if flag != 1 or not np.all(np.isfinite(x)):
                return None
            x = np.array(x, dtype=float)
            if u is None:
                u = x
            else:
                step = x - u
                if float(np.max(np.abs(step))) <= RELAXED_NEWTON_TOL * (1.0 + float(np.max(np.abs(x)))):
                    return x  # the minimiser of the model of phi on V is u itself, to rounding: optimal
                t = _exact_line_search(u - u0, step, a_f @ u - b_f, a_f @ step, rho)
                u = u + t * step
            new_active = finite & (a @ u - b > 0.0)
            if active is not None and np.array_equal(new_active, active) and t == 1.0:
                # the same V twice with a full step: u minimises that QP, i.e. phi
                return u
            active = new_active
        return None

    def _setup_lifted(self) -> None:
        """The OSQP instance of the lifted relaxed QP in (u, s): rows [A_bar -I; A_u 0; I 0 (box);
        0 I (s >= 0)], set up once, on the first lifted solve (the same setup whenever it is
        made: every lifted solve starts cold from rho = RHO_SETUP, so its result does not
        depend on when)."""
        self._ar = np.zeros((self.n_rows + self.r, self.m + self.r))
        self._ar[:self.r, self.m:] = -np.eye(self.r)
        self._ar[self.n_rows:, self.m:] = np.eye(self.r)
        self._ar_pattern = _dense_csc(*self._ar.shape)
        self._pr_diag = np.r_[np.full(self.m, 2.0), np.full(self.r, 2.0 * SLACK_PENALTY)]
        p_relaxed = sp.diags(self._pr_diag).tocsc()
        self._qr = np.zeros(self.m + self.r)
        self._qr_zero = np.zeros(self.m + self.r)
        self._zr_x = np.zeros(self.m + self.r)
        self._zr_y = np.zeros(self.n_rows + self.r)
        self._lr = np.r_[np.full(self.n_rows, -np.inf), np.zeros(self.r)]
        self._ur = np.r_[np.zeros(self.n_rows), np.full(self.r, np.inf)]
        self._relaxed = osqp.OSQP(algebra="builtin")
        self._relaxed.setup(p_relaxed, self._qr, self._ar_pattern, self._lr, self._ur,
                            **dict(RELAXED_SETTINGS, max_iter=RELAXED_ITER_FACTOR * self.max_iter))
        self._ext_relaxed = _compiled(self._relaxed)
        self._lr_buf, self._ur_buf = np.zeros(self.n_rows + self.r), np.zeros(self.n_rows + self.r)

    def _solve_relaxed_lifted(self, u_nom):
        if self._ext_relaxed is None:
            self._setup_lifted()
        m, r, n = self.m, self.r, self.n_rows
        ar = self._ar
        ar[:n, :m] = self._a
        self._qr[:m] = -2.0 * u_nom
        self._lr[:n] = self._lower
        self._ur[:n] = self._upper
        # history-free: rho back to its setup value, cold start
        self._ext_relaxed.update_rho(RHO_SETUP)
        status_val, _, z, _ = self._run(self._ext_relaxed, self._qr_zero, self._pr_diag, ar.ravel(order="F"),
                                        self._qr, self._lr, self._ur, self._zr_x, self._zr_y, self._lr_buf,
                                        self._ur_buf, self._infinity)
        if status_val != _SOLVED or not np.all(np.isfinite(z)):
            return None, np.inf
        viol = ar @ z
        tol = self.residual_tol
        if np.any(viol[r:n] - self._ur[r:n] > tol) or np.any(self._lr[r:n] - viol[r:n] > tol):
            return None, np.inf
        u = z[:m].copy()
        return u, self._barrier_violation(u)

    def _barrier_violation(self, u: np.ndarray) -> float:
        """max(0, max_i (A_bar u - b_bar)_i): how far u violates the barrier rows (the slack)."""
        v = float(np.max(self._a[:self.r] @ u - self._upper[:self.r]))
        return max(v, 0.0) if v == v else np.inf

    def _violation(self, u: np.ndarray) -> float:
        """max over all rows of the violation of u; inf if any row gives NaN (a non-finite u)."""
        au = self._a @ u
        above = float(np.max(au - self._upper))
        below = float(np.max(self._lower - au))
        if above != above or below != below:  # NaN: numpy's max propagates it, Python's max would drop it
            return np.inf
        return max(above, below, 0.0)

    def _n_active(self, u: np.ndarray) -> int:
        au = self._a @ u
        return int(np.count_nonzero(np.abs(au - self._upper) <= self.active_tol)
                   + np.count_nonzero(np.abs(au - self._lower) <= self.active_tol))

    # --- state --------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything the next solves depend on, as plain lists and floats (JSON).

        Returns
        -------
        dict
            ``u_prev`` (m,): the held input; ``warm_x`` (m,), ``warm_y`` (rows,): the
            previous solution, the next warm start; ``rho``: OSQP's current ADMM step.
        """
        return {"u_prev": self._u_prev.tolist(), "warm_x": self._ws_x.tolist(), "warm_y": self._ws_y.tolist(),
                "rho": self.rho}

    def set_state(self, state: dict) -> None:
        """Restore a state produced by :meth:`get_state` (of a QP of the same shape).

        Raises
        ------
        ValueError
            A state of another shape (the message says which entry and both shapes).
        """
        for key, buf in (("u_prev", self._u_prev), ("warm_x", self._ws_x), ("warm_y", self._ws_y)):
            value = np.asarray(state[key], dtype=float)
            if value.shape != buf.shape:
                raise ValueError(f"QP state '{key}': got shape {value.shape}, expected {buf.shape}")
            buf[:] = value
        rho = float(state["rho"])
        if not (math.isfinite(rho) and rho > 0.0):
            raise ValueError(f"QP state 'rho': got {rho!r}, expected a finite rho > 0")
        self._ext.update_rho(rho)
