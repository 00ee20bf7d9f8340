"""Verdicts on one recorded closed loop: safety, identification, gain condition, QP health.

Pure numpy on arrays (no FMI), so every check is unit-testable on synthetic data.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Optional

import numpy as np

from rise_cbf.rise_cbf_filter.qp import QPStatus
from rise_cbf.rise_cbf_filter.rates import estimate_derivative_bounds, gain_condition_met, required_beta


@dataclass(frozen=True)
class SafetyVerdict:
    """max over t and i of B_i(x(t)); safe iff it is <= 0.

    Attributes
    ----------
    max_barrier : float
    t_max_barrier : float
    barrier_index : int
        Which component (1-based) attains it.
    safe : bool
    """

    max_barrier: float
    t_max_barrier: float
    barrier_index: int
    safe: bool


def safety_verdict(t: np.ndarray, b: np.ndarray) -> SafetyVerdict:
    """Safety from barrier samples.

    Parameters
    ----------
    t : ndarray (N,)
    b : ndarray (N, r)
        B(x(t_k)).
    """
    b = np.atleast_2d(np.asarray(b, dtype=float))
    if b.shape[0] != len(t) or len(t) == 0:
        raise ValueError(f"b: got shape {b.shape} for {len(t)} times, expected (N, r) with N = len(t) > 0")
    if not np.all(np.isfinite(b)):
        k = int(np.argmax(~np.all(np.isfinite(b), axis=1)))
        return SafetyVerdict(float("nan"), float(t[k]), 0, False)
    k, i = np.unravel_index(int(np.argmax(b)), b.shape)
    value = float(b[k, i])
    return SafetyVerdict(value, float(t[k]), int(i) + 1, value <= 0.0)


@dataclass(frozen=True)
class IdentificationVerdict:
    """Exponential identification of d: ||d_tilde(t)|| against ||d_tilde(0)|| exp(-lambda t).

    Attributes
    ----------
    rate : float
        lambda of (8).
    dtilde0, final_dtilde : float
        ||d_tilde|| at the first and last samples.
    dtilde_floor : float
        The level at which ||d_tilde|| stops decaying in discrete time: its maximum over
        the last ``tail_fraction`` of the run. The envelope can only hold down to it.
    envelope_until : float
        Time at which the envelope E(t) = ||d_tilde(0)|| exp(-lambda t) reaches the
        tolerance; the envelope is checked on [0, envelope_until].
    worst_envelope_ratio : float
        max of ||d_tilde(t)|| / E(t) on that interval (Theorem 1 holds iff <= 1).
    t_worst_ratio : float
    envelope_holds : bool
        worst_envelope_ratio <= 1 + envelope_rtol. The allowance is for discretisation: in
        the first samples x_tilde = 0 exactly, so dir() = 0 and d_tilde follows the O(h)
        change of d before the RISE term acts (seen: 1.0006 at h = 1e-4).
    worst_envelope_ratio_to_floor : float
        The same ratio, checked only while E(t) >= dtilde_floor: whether the envelope
        holds down to the discrete-time floor (it always can above it, never below).
    tolerance : float
    settle_time : float or None
        First time after which ||d_tilde|| stays <= tolerance (None if it never does).
    xtilde_worst_ratio : float
        Remark 6, measurable: max ||x_tilde(t)|| / E(t) on [0, envelope_until].
    xtilde_bound_met : bool
    identified : bool
        envelope_holds, settle_time is not None and dtilde_floor <= tolerance (the error
        is below the tolerance over the whole final ``tail_fraction`` of the run).
    """

    rate: float
    dtilde0: float
    final_dtilde: float
    dtilde_floor: float
    envelope_until: float
    worst_envelope_ratio: float
    t_worst_ratio: float
    envelope_holds: bool
    worst_envelope_ratio_to_floor: float
    envelope_rtol: float
    tolerance: float
    settle_time: Optional[float]
    xtilde_worst_ratio: float
    xtilde_bound_met: bool
    identified: bool


def settle_time(t: np.ndarray, norm: np.ndarray, tolerance: float) -> Optional[float]:
    """First t after which norm stays <= tolerance; None if the last sample exceeds it."""
    above = np.nonzero(norm > tolerance)[0]
    if len(above) == 0:
        return float(t[0])
    last = int(above[-1])
    return None if last == len(t) - 1 else float(t[last + 1])


def _worst_ratio(t, values, envelope, level):
    """(max of values / envelope while envelope >= level, its time, end of that interval)."""
    region = envelope >= level
    if not np.any(region):
        return 0.0, float(t[0]), float(t[0])
    last = int(np.nonzero(region)[0][-1])
    ratio = values[:last + 1] / envelope[:last + 1]
    k = int(np.argmax(ratio))
    return float(ratio[k]), float(t[k]), float(t[last])


def _norms(t, vectors, x_tilde_norm, tolerance: float, tail_fraction: float, what: str) -> tuple:
    """(t, ||vectors|| per sample, ||x_tilde||) as arrays, with the settings and shapes checked."""
    if not 0.0 < tail_fraction < 1.0:
        raise ValueError(f"tail_fraction: got {tail_fraction}, expected 0 < tail_fraction < 1")
    if not tolerance > 0.0:
        raise ValueError(f"tolerance: got {tolerance}, expected > 0")
    t = np.asarray(t, dtype=float)
    norm = np.linalg.norm(np.atleast_2d(vectors), axis=1)
    xt = np.asarray(x_tilde_norm, dtype=float)
    if norm.shape != t.shape or xt.shape != t.shape:
        raise ValueError(f"{what}, x_tilde_norm: got {norm.shape}, {xt.shape} samples, expected {t.shape}")
    return t, norm, xt


def identification_verdict(t: np.ndarray, d_tilde: np.ndarray, x_tilde_norm: np.ndarray, rate: float,
                           tolerance: float = 0.01, tail_fraction: float = 0.25,
                           envelope_rtol: float = 0.01) -> IdentificationVerdict:
    """Check Theorem 1's envelope and Remark 6's measurable bound on a recorded run.

    Parameters
    ----------
    t : ndarray (N,)
    d_tilde : ndarray (N, n)
        d(x(t)) - d_hat(t), from the plant's ground truth.
    x_tilde_norm : ndarray (N,)
        ||x(t) - x_hat(t)||.
    rate : float
        lambda.
    tolerance : float
        The envelope is checked until it reaches this level, and the settle time is
        measured against it (0.01 in the paper's Sec. V-C).
    tail_fraction : float
        Share of the run, at its end, over which the floor is measured.
    envelope_rtol : float
        Allowance on the ratio for discretisation (see the class docstring).
    """
    t, norm, xt = _norms(t, d_tilde, x_tilde_norm, tolerance, tail_fraction, "d_tilde")
    d0 = float(norm[0])
    tail = norm[int(len(norm) * (1.0 - tail_fraction)):]
    floor = float(np.max(tail)) if len(tail) else float(norm[-1])
    settle = settle_time(t, norm, tolerance)
    if d0 == 0.0:  # nothing to identify: only the settle time says anything
        return IdentificationVerdict(float(rate), 0.0, float(norm[-1]), floor, float(t[0]), 0.0, float(t[0]), True,
                                     0.0, float(envelope_rtol), float(tolerance), settle, 0.0, True,
                                     settle is not None and floor <= tolerance)
    envelope = d0 * np.exp(-rate * (t - t[0]))
    worst, t_worst, until = _worst_ratio(t, norm, envelope, tolerance)
    to_floor = _worst_ratio(t, norm, envelope, floor)[0]
    xworst = _worst_ratio(t, xt, envelope, tolerance)[0]
    holds = bool(worst <= 1.0 + envelope_rtol)
    return IdentificationVerdict(
        rate=float(rate), dtilde0=d0, final_dtilde=float(norm[-1]), dtilde_floor=floor, envelope_until=until,
        worst_envelope_ratio=worst, t_worst_ratio=t_worst, envelope_holds=holds,
        worst_envelope_ratio_to_floor=to_floor, envelope_rtol=float(envelope_rtol), tolerance=float(tolerance),
        settle_time=settle, xtilde_worst_ratio=xworst, xtilde_bound_met=bool(xworst <= 1.0 + envelope_rtol),
        identified=bool(holds and settle is not None and floor <= tolerance),
    )


def increment_estimate(t: np.ndarray, x: np.ndarray, u: np.ndarray, f_hat: np.ndarray, gains,
                       u_before: Optional[np.ndarray] = None) -> np.ndarray:
    """d estimated from the recorded state increments, with no ground truth:
    (x_{k+1} - x_k) / h_k - f_hat_k - g(x_k) u_applied,k (the last sample repeats the one before).

    Parameters
    ----------
    t : ndarray (N,)
    x : ndarray (N, n)
        The plant's recorded state.
    u : ndarray (N, m)
        The controller's output at each row.
    f_hat : ndarray (N, n)
        The controller's known part of the dynamics (its ``f_hat`` output: drift, plus
        the secondary model when on), so the estimate is of the d the observer identifies.
    gains : sequence of ndarray (n, m)
        g(x_k).
    u_before : ndarray (m,), optional
        Jacobi coupling: the controller's u as read after initialization (its value at t0,
        :attr:`rise_cbf.harness.engines.master.Record.initial`); over step k the plant applied the u
        read before that step: u_{k-1}, and ``u_before`` over step 0. None: Gauss-Seidel (over
        step k the plant applied u_k).

    Returns
    -------
    ndarray (N, n)
        The mean of d over each step: it differs from d(x_k) by O(h ||d_dot||), plus
        the plant's own integration error (none for an exact or Euler plant).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if len(t) < 2:
        return np.zeros_like(x)
    u = np.asarray(u, dtype=float)
    applied = u if u_before is None else np.vstack([np.reshape(u_before, (1, -1)), u[:-1]])
    g = np.asarray(gains, dtype=float).reshape(len(t), x.shape[1], -1)
    gu = np.einsum("kij,kj->ki", g, applied) if applied.size else np.zeros_like(x)
    out = np.empty_like(x)
    out[:-1] = np.diff(x, axis=0) / np.diff(t)[:, None] - f_hat[:-1] - gu[:-1]
    out[-1] = out[-2]
    return out


@dataclass(frozen=True)
class MeasuredIdentification:
    """Identification judged from measurable signals only (a plant without ``d_true``).

    Attributes
    ----------
    rate : float
        lambda of (8).
    dtilde0_bound : float
        d_bar + ||d_hat(0)||: a bound on ||d_tilde(0)|| under Assumption 3 (the true
        value is not measurable).
    xtilde_worst_ratio : float
        Remark 6: max ||x_tilde(t)|| / (dtilde0_bound exp(-lambda t)) while that envelope
        is above ``tolerance``; <= 1 (with the allowance ``envelope_rtol``) is consistent
        with Theorem 1.
    xtilde_bound_met : bool
    xtilde_floor : float
        max ||x_tilde|| over the final ``tail_fraction`` of the run.
    d_residual_floor : float
        max ||d_estimate - d_hat|| over the final ``tail_fraction`` (d_estimate: the
        increment estimate, :func:`increment_estimate`); an estimate of the d_tilde floor,
        including the estimate's own O(h) error.
    d_residual_settle_time : float or None
        First time after which ||d_estimate - d_hat|| stays <= tolerance.
    tolerance : float
    envelope_rtol : float
    identified : bool
        xtilde_bound_met, and the residual settles and stays below the tolerance.
    """

    rate: float
    dtilde0_bound: float
    xtilde_worst_ratio: float
    xtilde_bound_met: bool
    xtilde_floor: float
    d_residual_floor: float
    d_residual_settle_time: Optional[float]
    tolerance: float
    envelope_rtol: float
    identified: bool


def measured_identification(t: np.ndarray, d_residual: np.ndarray, d_hat: np.ndarray, x_tilde_norm: np.ndarray,
                            rate: float, d_bar: float, tolerance: float = 0.01, tail_fraction: float = 0.25,
                            envelope_rtol: float = 0.01) -> MeasuredIdentification:
    """Remark 6's envelope on ||x_tilde|| and the residual of d_hat against the increment
    estimate (see :class:`MeasuredIdentification`).

    Parameters
    ----------
    t : ndarray (N,)
    d_residual : ndarray (N, n)
        d_estimate - d_hat.
    d_hat : ndarray (N, n)
    x_tilde_norm : ndarray (N,)
    rate : float
    d_bar : float
        Assumption 3's bound on ||d|| over S.
    tolerance, tail_fraction, envelope_rtol : float
        As in :func:`identification_verdict`.
    """
    t, residual, xt = _norms(t, d_residual, x_tilde_norm, tolerance, tail_fraction, "d_residual")
    bound = float(d_bar + np.linalg.norm(np.atleast_2d(d_hat)[0]))
    tail = slice(int(len(t) * (1.0 - tail_fraction)), None)
    if bound > 0.0:
        worst = _worst_ratio(t, xt, bound * np.exp(-rate * (t - t[0])), tolerance)[0]
    else:
        worst = 0.0 if not np.any(xt > 0) else float("inf")
    settle = settle_time(t, residual, tolerance)
    floor = float(np.max(residual[tail]))
    met = bool(worst <= 1.0 + envelope_rtol)
    return MeasuredIdentification(float(rate), bound, float(worst), met, float(np.max(xt[tail])), floor, settle,
                                  float(tolerance), float(envelope_rtol),
                                  bool(met and settle is not None and floor <= tolerance))


@dataclass(frozen=True)
class GainVerdict:
    """Condition (7) with c1, c2 estimated from the run's d(x(t)).

    Attributes
    ----------
    c1, c2 : float
    derivative_spacing : float
        Finite-difference spacing used for c1, c2 (see
        :func:`rise_cbf.rise_cbf_filter.rates.estimate_derivative_bounds`).
    beta_required : float
        c1 + c2 / max(1, alpha - k_d).
    gain_condition_met : bool or None
        beta > beta_required; None when the observer does not run.
    """

    c1: float
    c2: float
    derivative_spacing: float
    beta_required: float
    gain_condition_met: Optional[bool]


def gain_verdict(t: np.ndarray, d: np.ndarray, alpha: float, k_d: float, beta: float, observer_runs: bool = True,
                 spacing: float = 0.01) -> GainVerdict:
    """Estimate c1, c2 from d samples and check (7)."""
    bounds = estimate_derivative_bounds(t, d, spacing)
    req = required_beta(bounds.c1, bounds.c2, alpha, k_d)
    met = gain_condition_met(beta, bounds.c1, bounds.c2, alpha, k_d) if observer_runs else None
    return GainVerdict(bounds.c1, bounds.c2, bounds.spacing, req, met)


@dataclass(frozen=True)
class QPHealth:
    """Counts of non-optimal solves and the worst constraint residual.

    Attributes
    ----------
    qp_failures : int
        Steps whose qp_status was not OPTIMAL.
    qp_status_counts : dict
        {status name: steps}.
    qp_max_residual : float
    max_slack : float
    """

    qp_failures: int
    qp_status_counts: dict
    qp_max_residual: float
    max_slack: float


def qp_health(status: np.ndarray, residual: np.ndarray, slack: np.ndarray) -> QPHealth:
    status = np.asarray(status).astype(int)
    counts = {QPStatus(s).name.lower(): int(np.count_nonzero(status == s)) for s in np.unique(status)}
    return QPHealth(int(np.count_nonzero(status != int(QPStatus.OPTIMAL))), counts,
                    float(np.max(residual)) if len(residual) else 0.0,
                    float(np.max(slack)) if len(slack) else 0.0)


def as_dict(*verdicts) -> dict:
    """Merge verdict dataclasses into one flat dict."""
    out = {}
    for v in verdicts:
        out.update(asdict(v))
    return out
