"""The controller's side of the linear scenarios: an LQR-filtered description of
xdot = A x + B u + d(x) (:func:`make_linear_description`) and the relative-degree-one
surrogate of a position limit (:func:`ecbf_position_rows`; why, in :mod:`rise_cbf.plants.models.linear`).
"""
from __future__ import annotations

import dataclasses

import control
import numpy as np

from rise_cbf.plants.models.linear import state_space_matrices
from rise_cbf.rise_cbf_filter.config import FilterConfig
from rise_cbf.rise_cbf_filter.system import DescriptionError, SystemDescription


def ecbf_position_rows(n: int, position: int, velocity: int, k: float, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows (C_b (2, n), c_b (2,)) of the relative-degree-one surrogate of |x_pos| <= limit.

    B = (x_pos + k x_vel - limit, -x_pos - k x_vel - limit) <= 0 (see the module docstring).

    Parameters
    ----------
    n : int
        State dimension.
    position, velocity : int
        0-based indices of the position and of its derivative.
    k : float
        Look-ahead time, s (> 0).
    limit : float
        Position limit (> 0).
    """
    if not (k > 0.0 and np.isfinite(k)):
        raise ValueError(f"k: got {k!r}, expected a finite look-ahead time > 0")
    if not (limit > 0.0 and np.isfinite(limit)):
        raise ValueError(f"limit: got {limit!r}, expected a finite position limit > 0")
    for key, idx in (("position", position), ("velocity", velocity)):
        if not 0 <= idx < n:
            raise ValueError(f"{key}: got index {idx}, expected 0 <= index < {n}")
    rows = np.zeros((2, n))
    rows[0, position], rows[0, velocity] = 1.0, k
    rows[1] = -rows[0]
    return rows, np.array([limit, limit])


def make_linear_description(sys, Q, R, barrier_rows, barrier_offsets, x_ref, d_bar: float, sample_lower,
                            sample_upper, config=None, input_lower=None, input_upper=None, name: str = "Linear",
                            state_names=None, input_names=None, barrier_names=None, description: str = "",
                            units=None):
    """The controller's description of xdot = A x + B u + d(x) with an LQR nominal law.

    Parameters
    ----------
    sys : control.StateSpace
        Continuous-time model (A, B used).
    Q : array_like (n, n)
    R : array_like (m, m) or float
        LQR weights: K = ``control.lqr(sys, Q, R)[0]``, u_nom = clip(-K (x - x_ref),
        input_lower, input_upper).
    barrier_rows : array_like (r, n)
    barrier_offsets : array_like (r,)
        B(x) = barrier_rows @ x - barrier_offsets; every row must have
        (barrier_rows @ B)_i != 0 (relative degree one).
    x_ref : array_like (n,)
        LQR set point (may lie outside S: the filter keeps the state in S).
    d_bar : float
        Bound of ||d(x)|| on S (goes into the config).
    sample_lower, sample_upper : array_like (n,)
        Box containing S (or its operating part).
    config : FilterConfig, optional
        Gains; ``FilterConfig(d_bar=d_bar)`` when None, else its d_bar is replaced.
    input_lower, input_upper : array_like (m,), optional
        Box bounds on u.
    name, state_names, input_names, barrier_names, description, units
        As in :class:`~rise_cbf.rise_cbf_filter.system.SystemDescription` (``units`` may name the
        states, the inputs and the barrier components ``B[i]``).

    Returns
    -------
    SystemDescription

    Raises
    ------
    rise_cbf.rise_cbf_filter.system.DescriptionError
        If a shape is wrong or a barrier row has relative degree > 1.
    """
    try:
        a, b = state_space_matrices(sys)
    except ValueError as err:
        raise DescriptionError(str(err)) from None
    n, m = b.shape
    q = np.atleast_2d(np.asarray(Q, dtype=float))
    r_w = np.atleast_2d(np.asarray(R, dtype=float))
    if q.shape != (n, n) or r_w.shape != (m, m):
        raise DescriptionError(f"Q, R: got shapes {q.shape}, {r_w.shape}, expected ({n}, {n}) and ({m}, {m})")
    c_b = np.atleast_2d(np.asarray(barrier_rows, dtype=float))
    off = np.asarray(barrier_offsets, dtype=float).ravel()
    if c_b.shape[1] != n or off.shape != (c_b.shape[0],):
        raise DescriptionError(f"barrier_rows, barrier_offsets: got shapes {c_b.shape}, {off.shape}, "
                               f"expected (r, {n}) and (r,)")
    rel = np.abs(c_b @ b).max(axis=1)
    if np.any(rel <= 1e-12 * np.maximum(1.0, np.abs(c_b).max(axis=1))):
        i = int(np.argmin(rel))
        raise DescriptionError(f"barrier row {i + 1}: got grad B^T g = {(c_b @ b)[i].tolist()}, expected a nonzero "
                               "entry (relative degree one); for a position limit use ecbf_position_rows")
    x_ref = np.asarray(x_ref, dtype=float).ravel()
    if x_ref.shape != (n,):
        raise DescriptionError(f"x_ref: got shape {x_ref.shape}, expected ({n},)")
    k_lqr = np.atleast_2d(np.asarray(control.lqr(a, b, q, r_w)[0], dtype=float))
    lo = np.full(m, -np.inf) if input_lower is None else np.asarray(input_lower, dtype=float)
    hi = np.full(m, np.inf) if input_upper is None else np.asarray(input_upper, dtype=float)
    cfg = FilterConfig(d_bar=d_bar) if config is None else dataclasses.replace(config, d_bar=d_bar)
    for arr in (a, b, c_b, off, k_lqr, x_ref):
        arr.setflags(write=False)

    def barrier(t, x, p):
        return c_b @ x - off

    def jacobian(t, x, p):
        return c_b

    def drift(t, x, p):
        return a @ x

    def gain(t, x, p):
        return b

    def nominal(t, x, p):
        return np.clip(-k_lqr @ (np.asarray(x, dtype=float) - x_ref), lo, hi)

    system = SystemDescription(
        name=name, n=n, m=m, barrier=barrier, barrier_jacobian=jacobian, drift=drift, input_gain=gain, config=cfg,
        input_lower=input_lower, input_upper=input_upper, nominal=nominal, sample_lower=sample_lower,
        sample_upper=sample_upper, state_names=state_names, input_names=input_names, barrier_names=barrier_names,
        units=units or {}, description=description or f"Linear system (n = {n}, m = {m}) with an LQR nominal law",
    )
    system.lqr_gain = k_lqr  # for reports: the K of u_nom = -K (x - x_ref)
    return system
