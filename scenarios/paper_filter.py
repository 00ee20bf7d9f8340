"""The safety filter of Sec. V: the square S = [-c, c]^2, g = I, Psi = R^2.

The known drift f is the secondary model f_hat_k (the shipped tanh MLP) when
``secondary_model`` is on, and 0 when it is off (then d = f_k entirely).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

from rise_cbf.rise_cbf_filter.barrier import BoxBarrier
from rise_cbf.rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf.rise_cbf_filter.safety_filter import SafetyFilter
from rise_cbf.rise_cbf_filter.secondary_model import DEFAULT_WEIGHTS_PATH, MlpModel

N_STATES = 2
N_INPUTS = 2
N_BARRIERS = 4


def build_paper_filter(config: FilterConfig, c: float = 1.0, secondary_model: bool = True,
                       weights_path: Optional[Path] = None) -> SafetyFilter:
    """SafetyFilter for the paper's example.

    Parameters
    ----------
    config : FilterConfig
    c : float
        Half-width of the safe square, > 0 (1 in the paper).
    secondary_model : bool
        Use the shipped DNN as the known drift f (True) or f = 0 (False).
    weights_path : Path, optional
        Other MLP weights (.npz, loaded with allow_pickle=False).
    """
    if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) or c <= 0.0:
        raise ConfigError("c", c, "a finite half-width c > 0")
    drift = None
    if secondary_model:
        model = MlpModel.load(weights_path or DEFAULT_WEIGHTS_PATH)
        drift = lambda t, x: model(x)  # noqa: E731  (autonomous: f = f_hat_k(x))
    return SafetyFilter(config, BoxBarrier(N_STATES, c), N_INPUTS, known_drift=drift)
