"""The named choices of the filter's configuration: mode, bound form, observer integrator.

Their own module, below :mod:`rise_cbf.rise_cbf_filter.config` and :mod:`rise_cbf.rise_cbf_filter.variables`,
so that the table of the controller's variables can name them and the configuration can
validate against the table. :mod:`rise_cbf.rise_cbf_filter.config` re-exports them.
"""
from __future__ import annotations

from enum import Enum


class Mode(str, Enum):
    """Which bound chi_i the QP (14) uses (the three controllers of Sec. V)."""

    #: observer bound: chi_i = min(d_bar |grad B_i|, grad B_i^T d_hat + d_UB(t) |grad B_i|)
    RISE = "rise"
    #: worst case: chi_i = d_bar |grad B_i|, no observer
    ROBUST = "robust"
    #: secondary model alone: chi_i = 0, no observer, no RISE terms
    MODEL = "model"


class BoundForm(str, Enum):
    """Which form of the estimation-error bound d_UB(t) is used."""

    #: Sec. V: d_UB(t) = max(d_bar exp(-lambda t), floor)
    FLOORED = "floored"
    #: Sec. III-B: d_UB(t) = 2 d_bar exp(-lambda t)
    THEOREM = "theorem"
    #: our sampled-data extension (docs/sampled_bound.md): d_UB_k measured from the last
    #: state increment, ||d_m - d_hat_k|| + 2 L_d ||x_k - x_{k-1}|| + model variation + noise
    SAMPLED = "sampled"


class ObserverIntegrator(str, Enum):
    """How the observer (5)-(6) is advanced over one sample."""

    #: explicit Euler, as the paper's simulation (stable only for h below
    #: :func:`rise_cbf.rise_cbf_filter.observer.euler_step_limit`; larger steps are refused)
    EULER = "euler"
    #: pole-matched: the error dynamics' linear part has the eigenvalues exp(s_i h) of the
    #: continuous flow, stable at every h (docs/sampled_bound.md)
    MATCHED = "matched"


__all__ = ["Mode", "BoundForm", "ObserverIntegrator"]
