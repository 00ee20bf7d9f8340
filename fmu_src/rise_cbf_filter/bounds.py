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
