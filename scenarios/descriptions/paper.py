"""System description of the paper's Sec. V example (the controller FMU ``RiseCbfController``).

xdot = f(x) + u + d(x): f is the shipped DNN f_hat_k when the parameter
``secondary_model`` is on and 0 when it is off; g = I; Psi = R^2;
B(x) = (-x1 - c, x1 - c, -x2 - c, x2 - c), gamma = k_b B. Gains: the paper's.
"""
from pathlib import Path

import numpy as np

from rise_cbf.rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf.rise_cbf_filter.secondary_model import DEFAULT_WEIGHTS_PATH, MlpModel
from rise_cbf.rise_cbf_filter.system import SystemDescription

JACOBIAN = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
JACOBIAN.setflags(write=False)


def describe(resources: Path) -> SystemDescription:
    # the FMU's own copy of the weights (pythonfmu FMUs share one interpreter, so the
    # imported package may live in another FMU's resources)
    weights = Path(resources) / "rise_cbf" / "rise_cbf_filter" / "data" / "secondary_model.npz"
    model = MlpModel.load(weights if weights.is_file() else DEFAULT_WEIGHTS_PATH)
    zeros = np.zeros(2)

    def barrier(t, x, p):
        return JACOBIAN @ x - p["c"]

    def secondary(t, x, p):
        return model(x) if p["secondary_model"] else zeros

    def check_params(p):
        c = p["c"]
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not np.isfinite(c) or c <= 0.0:
            raise ConfigError("c", c, "a finite half-width c > 0")

    return SystemDescription(
        name="RiseCbf", n=2, m=2, barrier=barrier, barrier_jacobian=lambda t, x, p: JACOBIAN,
        config=FilterConfig(lipschitz_d=1.5), secondary_model=secondary, params={"c": 1.0, "secondary_model": True}, check_params=check_params,
        ranges={"c": "> 0"},  # the paper's x carries no unit, so neither do c and B
        sample_lower=(-1.0, -1.0), sample_upper=(1.0, 1.0),
        barrier_names=["x[1] lower (-x1 - c)", "x[1] upper (x1 - c)", "x[2] lower (-x2 - c)", "x[2] upper (x2 - c)"],
        description="Safety filter for Sec. V of Isaly et al.: RISE observer + CBF-QP, safe set |x_i| <= c",
    )
