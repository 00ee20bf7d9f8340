"""The CBF-QP (14) solved with OSQP: set up once, updated at every step.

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
* ``INACCURATE``: OSQP stopped without a solution meeting ``residual_tol``; u is the
  relaxed QP's solution, as above.
* ``FAILED``: the relaxed QP failed too; u is the previous u (held). Raised as
  :class:`QPFailedError` when ``raise_on_failure`` is set.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import osqp
import scipy.sparse as sp

#: OSQP settings that make u meet the constraints to ~1e-10 without printing anything
#: (polishing prints to stdout even with verbose=False, see the module docstring).
OSQP_SETTINGS = dict(
    verbose=False, eps_abs=1e-10, eps_rel=1e-10, eps_prim_inf=1e-9, eps_dual_inf=1e-9,
    polishing=False, max_iter=20000, warm_starting=True,
)

#: Penalty on the squared slack of the relaxed QP. Larger values make the ADMM iteration
#: crawl on this degenerate problem (1e4: ~40,000 iterations); 1e3 converges in a few
#: thousand, and the relaxed u then trades at most ~||u - u_nom|| / 1e3 of extra slack.
SLACK_PENALTY = 1e3

#: The relaxed QP runs only on failure steps; it may take more iterations.
RELAXED_SETTINGS = dict(OSQP_SETTINGS, eps_abs=1e-9, eps_rel=1e-9, max_iter=100000)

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
    """

    def __init__(self, m: int, r: int, k: int = 0, box: bool = False, residual_tol: float = 1e-8,
                 raise_on_failure: bool = False, active_tol: float = 1e-7):
        self.m, self.r, self.k, self.box = int(m), int(r), int(k), bool(box)
        self.residual_tol = float(residual_tol)
        self.active_tol = float(active_tol)
        self.raise_on_failure = bool(raise_on_failure)
        nb = self.m if self.box else 0
        self.n_rows = self.r + self.k + nb
        self._a = np.zeros((self.n_rows, self.m))
        if self.box:
            self._a[self.r + self.k:] = np.eye(self.m)
        self._upper = np.full(self.n_rows, np.inf)
        self._lower = np.full(self.n_rows, -np.inf)
        self._q = np.zeros(self.m)
        self._u_prev = np.zeros(self.m)

        self._solver = osqp.OSQP()
        self._solver.setup(sp.csc_matrix(2.0 * np.eye(self.m)), self._q, _dense_csc(self.n_rows, self.m),
                           self._lower, np.zeros(self.n_rows), **OSQP_SETTINGS)
        # relaxed QP in (u, s): rows [A_bar -I; A_u 0; I 0 (box); 0 I (s >= 0)]
        self._ar = np.zeros((self.n_rows + self.r, self.m + self.r))
        self._ar[:self.r, self.m:] = -np.eye(self.r)
        self._ar[self.n_rows:, self.m:] = np.eye(self.r)
        self._ar_pattern = _dense_csc(*self._ar.shape)
        p_relaxed = sp.diags(np.r_[np.full(self.m, 2.0), np.full(self.r, 2.0 * SLACK_PENALTY)]).tocsc()
        self._qr = np.zeros(self.m + self.r)
        self._lr = np.r_[self._lower, np.zeros(self.r)]
        self._ur = np.r_[np.zeros(self.n_rows), np.full(self.r, np.inf)]
        self._relaxed = osqp.OSQP()
        self._relaxed.setup(p_relaxed, self._qr, self._ar_pattern, self._lr, self._ur, **RELAXED_SETTINGS)

    def reset(self) -> None:
        """Forget the held input (warm starts are harmless and kept)."""
        self._u_prev[:] = 0.0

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
        """
        r, k = self.r, self.k
        a, up, lo = self._a, self._upper, self._lower
        a[:r] = a_bar
        up[:r] = b_bar
        if k:
            a[r:r + k] = a_u
            up[r:r + k] = b_u
        if self.box:
            lo[r + k:] = lower
            up[r + k:] = upper
        if self._violation(u_nom) == 0.0:
            # the unconstrained minimiser is feasible: it is the exact optimum
            u = np.array(u_nom, dtype=float)
            self._u_prev[:] = u
            return QPResult(u=u, status=QPStatus.OPTIMAL, residual=0.0, n_active=self._n_active(u),
                            slack=0.0, solver_status="nominal feasible")
        np.multiply(u_nom, -2.0, out=self._q)
        self._solver.update(q=self._q, l=lo, u=up, Ax=a.ravel(order="F"))
        res = self._solver.solve(raise_error=False)
        solver_status = res.info.status
        status = QPStatus.OPTIMAL
        slack = 0.0
        u = res.x
        residual = self._violation(u) if res.info.status_val == _SOLVED else np.inf
        if not residual <= self.residual_tol:
            status = QPStatus.INFEASIBLE if res.info.status_val in _INFEASIBLE else QPStatus.INACCURATE
            u, slack = self._solve_relaxed(u_nom)
            if u is None:
                status = QPStatus.FAILED
                if self.raise_on_failure:
                    raise QPFailedError(f"QP and its relaxation failed (OSQP: {solver_status})")
                u = self._u_prev.copy()
            residual = self._violation(u)
        u = np.array(u, dtype=float)
        self._u_prev[:] = u
        return QPResult(u=u, status=status, residual=float(residual), n_active=self._n_active(u),
                        slack=float(slack), solver_status=solver_status)

    def _solve_relaxed(self, u_nom):
        m, r, n = self.m, self.r, self.n_rows
        ar = self._ar
        ar[:n, :m] = self._a
        self._qr[:m] = -2.0 * u_nom
        self._lr[:n] = self._lower
        self._ur[:n] = self._upper
        self._relaxed.update(q=self._qr, l=self._lr, u=self._ur, Ax=ar.ravel(order="F"))
        res = self._relaxed.solve(raise_error=False)
        if res.info.status_val != _SOLVED or not np.all(np.isfinite(res.x)):
            return None, np.inf
        z = res.x
        viol = ar @ z
        tol = self.residual_tol
        if np.any(viol[r:n] - self._ur[r:n] > tol) or np.any(self._lr[r:n] - viol[r:n] > tol):
            return None, np.inf
        return z[:m].copy(), float(max(0.0, np.max(self._a[:r] @ z[:m] - self._upper[:r])))

    def _violation(self, u: np.ndarray) -> float:
        if u is None or not np.all(np.isfinite(u)):
            return np.inf
        au = self._a @ u
        return float(max(0.0, np.max(au - self._upper), np.max(self._lower - au)))

    def _n_active(self, u: np.ndarray) -> int:
        au = self._a @ u
        return int(np.count_nonzero(np.abs(au - self._upper) <= self.active_tol)
                   + np.count_nonzero(np.abs(au - self._lower) <= self.active_tol))

    def get_state(self) -> dict:
        """Held input (OSQP's warm start is not part of the observable state)."""
        return {"u_prev": self._u_prev.tolist()}

    def set_state(self, state: dict) -> None:
        self._u_prev[:] = state["u_prev"]
