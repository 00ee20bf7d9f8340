"""System description of a scalar plant with a time-varying disturbance (plant: :mod:`rise_cbf.plants.models.timevarying`).

Known part
----------
Time is a state (Sec. II of the paper): x = (p, tau), tau_dot = 1::

    xdot = f(x) + g u + d(x),   f = (0, 1),   g = (1, 0)^T

The unknown part d(x) = (a sin(omega tau), 0) is a time-varying disturbance written as a
function of the state; the RISE observer identifies it (its tau component is 0 and
x_tilde_tau stays 0, since tau is integrated exactly by both plant and observer).

Barrier and relative degree
---------------------------
|p| <= c as two components, B(x) = (p - c, -p - c) <= 0, c = 1. grad B_1 = (1, 0),
grad B_2 = (-1, 0): grad B_i^T g = +-1 != 0, relative degree one; B does not depend on
tau. S = [-c, c] x R is unbounded in tau; the sample box takes tau in [0, 20] s (the
horizon of the scenario; neither B nor the Remark 7 condition depends on tau).

Input bounds: |u| <= 3.

Disturbance bound
-----------------
||d(x)|| = a |sin(omega tau)| <= a = 0.5 on all of R^2. d_bar = 0.6: the amplitude is
specified as "at most 0.6" (20 % above the nominal 0.5), the bound a designer would be
given rather than the true value.

Remark 7
--------
On B_1 = 0 (p = c) K_UB needs u <= -d_bar (and on B_2 = 0, u >= d_bar); inside S the
term k_b |B_i| relaxes it. So K_UB(x) is nonempty on all of S iff u_max >= d_bar: margin
u_max - d_bar = 2.4.

Gains
-----
k_b = 2 1/s. alpha = 16, k_d = 2 (lambda = 1 1/s). beta = 0.8: c1 = max |d_dot| = a omega = 0.5,
c2 = max |d_ddot| = a omega^2 = 0.5 (exact: the disturbance depends on tau only), so (7)
needs beta > 0.5 + 0.5 / max(1, alpha - k_d) = 0.54; 0.8 leaves 50 %. Why not larger: the
sampled observer's sign term leaves a chattering floor of ||d_tilde|| of about
0.44 beta sqrt(h) (measured: 0.021 at beta = 1.5, h = 1e-3; 0.0099 at h = 2.5e-4), which
must stay below the 0.01 identification tolerance; with beta = 0.8 the scenario's step
h = 5e-4 gives about 0.008. The linear observer (beta = 0) tracks the sinusoid with a
relative error |s (s + alpha) / (s^2 + (alpha + k_d) s + k_d alpha + 1)| = 0.44 at
s = j omega, i.e. 0.22: far above the floor d_UB = 0.01 that the filter then trusts.

Nominal law
-----------
u_nom = clip(k_p (p_target - p), -u_max, u_max), k_p = 2 1/s, p_target = 2 (outside S).
"""
from pathlib import Path

import numpy as np

from rise_cbf.rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf.rise_cbf_filter.system import SystemDescription

#: Input bound |u| <= U_MAX.
U_MAX = 3.0
#: Horizon covered by the sample box in tau, s.
TAU_MAX = 20.0
#: Gains (justified in the module docstring).
# lipschitz_d: a declared Lipschitz bound of d on S (time is a state) for the sampled bound (measured 0.50)
CONFIG = FilterConfig(alpha=16.0, k_d=2.0, beta=0.8, d_bar=0.6, k_b=2.0, lipschitz_d=0.55)


def describe(resources: Path) -> SystemDescription:
    """The controller's description of the time-varying plant (see the module docstring).

    Parameters
    ----------
    resources : Path
        Folder of the description's data files (unused: it has none).

    Returns
    -------
    SystemDescription
        n = 2 states, m = 1 input, with a built-in nominal law.
    """
    def barrier(t, x, p):
        return np.array([x[0] - p["limit"], -x[0] - p["limit"]])

    def jacobian(t, x, p):
        return np.array([[1.0, 0.0], [-1.0, 0.0]])

    def drift(t, x, p):
        return np.array([0.0, 1.0])

    def gain(t, x, p):
        return np.array([[1.0], [0.0]])

    def nominal(t, x, p):
        return np.array([min(max(p["k_p"] * (p["target"] - x[0]), -U_MAX), U_MAX)])

    def check_params(p):
        for key in ("limit", "k_p", "target"):
            value = p[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise ConfigError(key, value, "a finite number")
        for key in ("limit", "k_p"):
            if p[key] <= 0:
                raise ConfigError(key, p[key], "a number > 0")

    return SystemDescription(
        name="TimeVarying", n=2, m=1, barrier=barrier, barrier_jacobian=jacobian, drift=drift, input_gain=gain,
        config=CONFIG, input_lower=(-U_MAX,), input_upper=(U_MAX,), nominal=nominal,
        params={"limit": 1.0, "target": 2.0, "k_p": 2.0}, check_params=check_params,
        sample_lower=(-1.0, 0.0), sample_upper=(1.0, TAU_MAX),
        state_names=("p", "tau"), input_names=("u",), barrier_names=["upper (p - c)", "lower (-p - c)"],
        units={"p": "m", "tau": "s", "u": "m/s", "limit": "m", "target": "m", "k_p": "1/s", "B[1]": "m", "B[2]": "m"},
        ranges={"limit": "> 0", "k_p": "> 0"},
        description="Time-varying disturbance (time as a state): RISE observer + CBF-QP, |p| <= c",
    )
