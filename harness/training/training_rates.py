"""c1 and c2 of Assumption 2 from the secondary model's training data (no FMI, numpy only).

The paper (Sec. V) takes the bounds c1 >= ||d_dot|| and c2 >= ||d_ddot|| in the gain
condition (7) from "numerical derivatives of the training dataset", not from the
closed loop. Here the training dataset is the simulated trajectory the secondary
model was trained on (``rise_cbf.harness.training.secondary_model``: the unfiltered spiral
tracker, ``simulate_tracking(stop_time, step, x0, tracker_gain)``), and along it

    d(t) = f_k(x(t)) - f_hat(x(t))        (f_hat = 0 without a secondary model)

is differentiated in time by central finite differences. The differencing itself is
:func:`rise_cbf.rise_cbf_filter.rates.estimate_derivative_bounds` (the estimator used on the
closed-loop records), reused unchanged; this module only builds d along the training
states and validates the inputs.

The noise-free d is used, not the noisy labels: a finite difference of the labels
would measure the label noise (std 0.5 at spacing 0.01 s gives ||d_dot|| ~ 70),
not the rate of change of d along solutions that Assumption 2 bounds.

A constant offset of f_hat (the bias that the nonzero noise mean gives the DNN) does
not change c1 or c2; only the part of f_k - f_hat that varies along the trajectory does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from rise_cbf.plants.models.paper_example import f_k_batch, simulate_tracking
from rise_cbf.rise_cbf_filter.rates import estimate_derivative_bounds, required_beta
from rise_cbf.rise_cbf_filter.secondary_model import DEFAULT_WEIGHTS_PATH, MlpModel

from rise_cbf.harness.training.secondary_model import TrainingSettings  # torch is not imported

#: Default time spacing of the central differences, s (that of the closed-loop estimate).
DEFAULT_SPACING = 0.01

N_STATES = 2


@dataclass(frozen=True)
class TrainingRates:
    """Estimated bounds of Assumption 2 along the training trajectory.

    Attributes
    ----------
    c1 : float
        max_t ||d_dot(t)||_2 (central differences).
    c2 : float
        max_t ||d_ddot(t)||_2 (central second differences).
    t_c1, t_c2 : float
        Times at which the maxima occur, s.
    spacing : float
        Time spacing of the differences actually used, s (a whole number of samples).
    n_samples : int
        Number of trajectory samples used.
    max_d_norm : float
        max_t ||d(t)||_2 along the trajectory (for comparison with d_bar).
    with_model : bool
        True if a secondary model was subtracted, False for f_hat = 0.
    """

    c1: float
    c2: float
    t_c1: float
    t_c2: float
    spacing: float
    n_samples: int
    max_d_norm: float
    with_model: bool


def _check_trajectory(times, states) -> tuple[np.ndarray, np.ndarray]:
    """Validate and convert a trajectory.

    Parameters
    ----------
    times : array_like, shape (N,)
    states : array_like, shape (N, 2)

    Returns
    -------
    times : ndarray, shape (N,), float64
    states : ndarray, shape (N, 2), float64

    Raises
    ------
    ValueError
        On wrong shapes, fewer than 3 samples, or non-finite values.
    """
    t = np.asarray(times, dtype=float)
    x = np.asarray(states, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"times: got shape {t.shape}, expected (N,)")
    if x.ndim != 2 or x.shape[1] != N_STATES:
        raise ValueError(f"states: got shape {x.shape}, expected (N, {N_STATES})")
    if x.shape[0] != t.shape[0]:
        raise ValueError(f"times and states: got {t.shape[0]} and {x.shape[0]} samples, "
                         f"expected equal counts")
    if t.shape[0] < 3:
        raise ValueError(f"times: got {t.shape[0]} samples, expected at least 3")
    if not np.all(np.isfinite(t)):
        raise ValueError("times: got non-finite values, expected finite times")
    if not np.all(np.isfinite(x)):
        raise ValueError("states: got non-finite values, expected finite states")
    return t, x


def residual_along(states, model: Optional[Callable] = None) -> np.ndarray:
    """d = f_k(x) - f_hat(x) at each state.

    Parameters
    ----------
    states : array_like, shape (N, 2)
        States x(t_k).
    model : callable or None
        The secondary model f_hat, ``(2,) -> (2,)``; an object with an
        ``evaluate_batch`` method ``(N, 2) -> (N, 2)`` (e.g. ``MlpModel``) is
        evaluated in one batch. None means f_hat = 0 (then d = f_k).

    Returns
    -------
    ndarray, shape (N, 2)
        The residual d at each state.

    Raises
    ------
    ValueError
        If ``states`` is not (N, 2) and finite, ``model`` is neither None nor
        callable, or the model's output has the wrong shape or is not finite.
    """
    x = np.asarray(states, dtype=float)
    if x.ndim != 2 or x.shape[1] != N_STATES:
        raise ValueError(f"states: got shape {x.shape}, expected (N, {N_STATES})")
    if not np.all(np.isfinite(x)):
        raise ValueError("states: got non-finite values, expected finite states")
    d = f_k_batch(x)
    if model is None:
        return d
    batch = getattr(model, "evaluate_batch", None)
    if callable(batch):
        f_hat = np.asarray(batch(x), dtype=float)
    elif callable(model):
        rows = [np.asarray(model(xi.copy()), dtype=float) for xi in x]
        bad = next((r.shape for r in rows if r.shape != (N_STATES,)), None)
        if bad is not None:
            raise ValueError(f"model: got an output of shape {bad}, expected ({N_STATES},)")
        f_hat = np.array(rows)
    else:
        raise ValueError(f"model: got {type(model).__name__}, expected a callable "
                         f"(2,) -> (2,) or None")
    if f_hat.shape != x.shape:
        raise ValueError(f"model: got outputs of shape {f_hat.shape}, expected {x.shape}")
    if not np.all(np.isfinite(f_hat)):
        raise ValueError("model: got non-finite outputs, expected finite values")
    return d - f_hat


def training_rates(times, states, model: Optional[Callable] = None,
                   spacing: float = DEFAULT_SPACING) -> TrainingRates:
    """c1 = max ||d_dot|| and c2 = max ||d_ddot|| along a trajectory, d = f_k - f_hat.

    Parameters
    ----------
    times : array_like, shape (N,)
        Uniformly spaced, increasing sample times, s (N >= 3).
    states : array_like, shape (N, 2)
        States x(t_k) of the trajectory (e.g. :func:`training_trajectory`).
    model : callable or None
        Secondary model f_hat, ``(2,) -> (2,)`` (see :func:`residual_along`); None for
        f_hat = 0.
    spacing : float, default 0.01
        Time spacing of the central differences, s, > 0; rounded to a whole number
        of samples (at least one). See
        :func:`rise_cbf.rise_cbf_filter.rates.estimate_derivative_bounds` for the trade-off
        between truncation error and noise amplification.

    Returns
    -------
    TrainingRates

    Raises
    ------
    ValueError
        On bad shapes, non-finite values, non-uniform or non-increasing times, a
        spacing that is not a finite number > 0, or a bad model output.
    """
    t, x = _check_trajectory(times, states)
    if (isinstance(spacing, bool) or not isinstance(spacing, (int, float, np.integer, np.floating))
            or not math.isfinite(spacing) or spacing <= 0.0):
        raise ValueError(f"spacing: got {spacing!r}, expected a finite number > 0")
    d = residual_along(x, model)
    bounds = estimate_derivative_bounds(t, d, spacing=float(spacing))
    return TrainingRates(c1=bounds.c1, c2=bounds.c2, t_c1=bounds.t_c1, t_c2=bounds.t_c2,
                         spacing=bounds.spacing, n_samples=int(t.shape[0]),
                         max_d_norm=float(np.max(np.linalg.norm(d, axis=1))),
                         with_model=model is not None)


def training_trajectory(settings=None) -> tuple[np.ndarray, np.ndarray]:
    """The simulated trajectory the secondary model is trained on, at full resolution.

    Parameters
    ----------
    settings : rise_cbf.harness.training.secondary_model.TrainingSettings, optional
        Its ``stop_time``, ``step``, ``x0`` and ``tracker_gain`` are used; default
        ``TrainingSettings()``. (Training uses ``n_samples`` of these states, evenly
        spaced in time but not on a uniform grid; the full trajectory is used here
        because finite differences need uniform spacing.)

    Returns
    -------
    times : ndarray, shape (settings.n_trajectory_points,)
    states : ndarray, shape (settings.n_trajectory_points, 2)
    """
    settings = TrainingSettings() if settings is None else settings
    for name in ("stop_time", "step", "x0", "tracker_gain"):
        if not hasattr(settings, name):
            raise ValueError(f"settings: got {type(settings).__name__} without '{name}', "
                             f"expected a TrainingSettings")
    return simulate_tracking(settings.stop_time, settings.step, settings.x0, settings.tracker_gain)


def add_training_rates(summaries: list, weights=None) -> list:
    """Give each paper case's summary the training-data c1 and c2 beside its closed-loop ones.

    Keys added: ``c1_training``, ``c2_training`` (along :func:`training_trajectory`, with the
    shipped DNN when the case's ``secondary_model`` is on, with f_hat = 0 when it is off), and
    ``beta_required_training`` (condition (7) with them and the case's alpha, k_d). Summaries
    of runs that stopped early (no ``secondary_model`` key) are left as they are.

    Parameters
    ----------
    summaries : list of dict
        ``rise-cbf paper``'s summaries (changed in place and returned).
    weights : path, optional
        The DNN's weights (default: the shipped ones, which the controller FMU bundles).
    """
    t, x = training_trajectory()
    rates = {}
    for s in summaries:
        if "secondary_model" not in s:
            continue
        with_model = bool(s["secondary_model"])
        if with_model not in rates:
            model = MlpModel.load(weights or DEFAULT_WEIGHTS_PATH) if with_model else None
            rates[with_model] = training_rates(t, x, model)
        r = rates[with_model]
        s["c1_training"], s["c2_training"] = r.c1, r.c2
        if s.get("alpha") is not None and s.get("k_d") is not None:
            s["beta_required_training"] = required_beta(r.c1, r.c2, s["alpha"], s["k_d"])
    return summaries
