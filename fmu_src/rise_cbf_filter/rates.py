"""Convergence rate (8), gain condition (7) and estimates of c1, c2 (Assumption 2)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def convergence_rate(alpha: float, k_d: float) -> float:
    """lambda = min(alpha - 1, k_d) / 2, eq. (8)."""
    return min(alpha - 1.0, k_d) / 2.0


def required_beta(c1: float, c2: float, alpha: float, k_d: float) -> float:
    """The lower bound on beta in (7): c1 + c2 / max(1, alpha - k_d)."""
    return c1 + c2 / max(1.0, alpha - k_d)


def gain_condition_met(beta: float, c1: float, c2: float, alpha: float, k_d: float) -> bool:
    """Whether beta satisfies (7) strictly: beta > c1 + c2 / max(1, alpha - k_d)."""
    return beta > required_beta(c1, c2, alpha, k_d)


@dataclass(frozen=True)
class DerivativeBounds:
    """Estimated bounds of Assumption 2 along one recorded trajectory.

    Attributes
    ----------
    c1 : float
        max_t ||d_dot(t)||.
    c2 : float
        max_t ||d_ddot(t)||.
    t_c1, t_c2 : float
        Times at which the maxima occur.
    spacing : float
        Time spacing of the finite differences actually used (stride * step).
    """

    c1: float
    c2: float
    t_c1: float
    t_c2: float
    spacing: float


def estimate_derivative_bounds(t: np.ndarray, d: np.ndarray, spacing: float = 0.01) -> DerivativeBounds:
    """Estimate c1 >= ||d_dot|| and c2 >= ||d_ddot|| from samples of d(x(t)).

    Central differences over a stride of s samples, s = round(spacing / step):
    ``d_dot_k = (d_{k+s} - d_{k-s}) / (2 s h)`` and
    ``d_ddot_k = (d_{k+s} - 2 d_k + d_{k-s}) / (s h)^2``.

    How step and noise matter: truncation error is O((s h)^2) on both estimates, while
    an error e on the samples (sensor noise, or the step-scale chatter a discrete RISE
    observer induces through u) is amplified to about e / (s h) in c1 and
    4 e / (s h)^2 in c2. With the paper's h = 1e-4 s a stride of one sample turns a
    1e-6 chatter into a c2 of about 400; the default spacing of 0.01 s (100 samples)
    brings that to 0.04 while smoothing real curvature only on a 10 ms scale. A kink in
    d (a jump of d_dot, e.g. when the QP's active set switches) shows in c2 as
    jump / (s h): it is a real violation of Assumption 2 at that scale.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Uniformly spaced sample times.
    d : ndarray, shape (N, n)
        Samples of the disturbance d(x(t)).
    spacing : float
        Time spacing of the differences; at least one sample.

    Returns
    -------
    DerivativeBounds
    """
    t = np.asarray(t, dtype=float)
    d = np.asarray(d, dtype=float)
    if d.ndim == 1:
        d = d[:, None]
    if t.ndim != 1 or d.shape[0] != t.shape[0]:
        raise ValueError(f"t and d: got shapes {t.shape} and {d.shape}, expected (N,) and (N, n)")
    if t.shape[0] < 3:
        raise ValueError(f"t: got {t.shape[0]} samples, expected at least 3")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(d))):
        raise ValueError("t, d: got non-finite samples, expected finite values")
    h = float(t[1] - t[0])
    if h <= 0.0 or not np.allclose(np.diff(t), h, rtol=1e-6, atol=1e-12):
        raise ValueError("t: got non-uniform or non-increasing samples, expected a uniform grid")
    if spacing <= 0.0:
        raise ValueError(f"spacing: got {spacing}, expected > 0")
    s = max(1, int(round(spacing / h)))
    if 2 * s >= t.shape[0]:
        s = max(1, (t.shape[0] - 1) // 2)
    ahead, mid, behind = d[2 * s:], d[s:-s], d[:-2 * s]
    d_dot = np.linalg.norm((ahead - behind) / (2.0 * s * h), axis=1)
    d_ddot = np.linalg.norm((ahead - 2.0 * mid + behind) / (s * h) ** 2, axis=1)
    i1, i2 = int(np.argmax(d_dot)), int(np.argmax(d_ddot))
    return DerivativeBounds(
        c1=float(d_dot[i1]), c2=float(d_ddot[i2]),
        t_c1=float(t[s + i1]), t_c2=float(t[s + i2]), spacing=s * h,
    )
