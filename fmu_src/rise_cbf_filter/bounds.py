"""The estimation-error bound d_UB(t) and the bounds chi_i of Sec. III-B."""
from __future__ import annotations

import math

import numpy as np

from .config import BoundForm


def disturbance_bound(t: float, d_bar: float, rate: float, form: BoundForm = BoundForm.FLOORED,
                      floor: float = 0.01) -> float:
    """d_UB(t), an upper bound of ||d_tilde(t)||.

    Parameters
    ----------
    t : float
        Time since the observer started, >= 0.
    d_bar : float
        Bound of ||d|| over the safe set (Assumption 3).
    rate : float
        lambda of (8).
    form : BoundForm
        ``THEOREM``: 2 d_bar exp(-lambda t) (Sec. III-B, valid since ||d_tilde(0)|| <= 2 d_bar);
        ``FLOORED``: max(d_bar exp(-lambda t), floor) (what Sec. V simulates, the floor
        absorbing discretisation error).
    floor : float
        Floor of the ``FLOORED`` form.
    """
    decay = math.exp(-rate * t)
    if form is BoundForm.THEOREM:
        return 2.0 * d_bar * decay
    return max(d_bar * decay, floor)


def chi(grad_b: np.ndarray, d_hat: np.ndarray, d_ub: float, d_bar: float) -> np.ndarray:
    """chi_i(z) = min(d_bar ||grad B_i||, grad B_i^T d_hat + d_UB ||grad B_i||) for every i.

    Parameters
    ----------
    grad_b : ndarray, shape (r, n)
        Jacobian of B; row i is grad B_i^T.
    d_hat : ndarray, shape (n,)
        Disturbance estimate.
    d_ub : float
        Current bound d_UB(t).
    d_bar : float
        Worst-case bound.

    Returns
    -------
    ndarray, shape (r,)
    """
    norms = np.sqrt(np.einsum("ij,ij->i", grad_b, grad_b))
    return np.minimum(d_bar * norms, grad_b @ d_hat + d_ub * norms)


def sampled_bound(residual: float, reach: float, last_step: float, variation: float, span: float,
                  lipschitz_d: float, noise_bound: float) -> float:
    """e_k, the sampled-data bound of ||d(x_k) - d_hat_k|| (docs/sampled_bound.md).

    e_k = ||d_m - d_hat_k|| + L_d (reach + 2 eps) + L_d (||x_k - x_{k-1}|| + 2 eps)
          + variation + 2 eps / H

    with d_m the disturbance measured over the last W intervals (of total length H;
    :class:`~rise_cbf.rise_cbf_filter.increment.IncrementMeter`). The first L_d term moves d from
    where d_m measured it (the samples within ``reach`` of x_k) to x_k, the second covers
    the next interval's excursion; ``variation`` (the known dynamics' largest change over
    one interval) is the first-order error of the interval average when the plant is not
    an Euler plant; the eps terms are the measurement noise (each measured point is off
    by at most eps, an increment by 2 eps).

    Parameters
    ----------
    residual : float
        ||d_m - d_hat_k|| (measured).
    reach : float
        max_j ||x_k - x_j|| over the window (measured; ||x_k - x_{k-1}|| for W = 1).
    last_step : float
        ||x_k - x_{k-1}|| (measured).
    variation : float
        max over the window of ||F(x_j+1, u_j) - F(x_j, u_j)||, F = f + g u.
    span : float
        H, the window's length in time.
    lipschitz_d, noise_bound : float
        L_d and eps of :class:`~rise_cbf.rise_cbf_filter.config.FilterConfig`.
    """
    eps = noise_bound
    return (residual + lipschitz_d * (reach + 2.0 * eps) + lipschitz_d * (last_step + 2.0 * eps) + variation
            + 2.0 * eps / span)
