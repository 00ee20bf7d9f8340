"""System description of the default linear plant, a mass-spring-damper (plant: :mod:`rise_cbf.plants.models.linear`).

Built by :func:`rise_cbf.scenarios.linear_description.make_linear_description` from the python-control model
``control.ss(A, B, I, 0)`` of m x1_ddot = -k x1 - c x1_dot + u (m = 1 kg, k = 1 N/m,
c = 0.5 N s/m), x = (x1, x2) = (position, velocity), u = force. This file imports
``rise_cbf.plants.models.linear``, ``rise_cbf.scenarios.linear_description`` and ``control``: a controller FMU
built from it runs only in a host where they are importable (the repository installed, e.g. ``pip install -e .``).

Known part
----------
f(x) = A x, g = B = (0, 1/m)^T. The unknown part is the softening of the spring,
d(x) = (0, eps x1^3 / m), eps = 0.4 N/m^3, which the RISE observer identifies.

Barrier and relative degree
---------------------------
The limit |x1| <= c = 1 m is relative degree TWO in u (grad(x1)^T B = 0). The filter
uses the exponential-CBF style surrogate B = (x1 + T x2 - c, -x1 - T x2 - c), T = 0.5 s:
grad B_1^T g = T / m = 0.5 != 0 (relative degree one), and B <= 0 for all t gives
x1_dot <= (c - x1) / T, hence |x1(t)| <= c for all t when |x1(0)| <= c (see
:mod:`rise_cbf.plants.models.linear`). S' = S intersected with {|x1| <= c} is forward invariant and
bounded (|x2| <= 2 c / T = 4 m/s on it), so the sample box is [-1, 1] x [-4, 4], whose
intersection with S is exactly S'.

Input bounds: |u| <= 10 N.

Disturbance bound
-----------------
On S', |d| = eps |x1|^3 / m <= eps c^3 / m = 0.4; d_bar = 0.5 (25 % margin, for eps up to 0.5).

Remark 7
--------
At B_1 = 0, K_UB needs (T / m) u <= -grad B_1^T A x - d_bar ||grad B_1||; the worst point
of S' is x = (-1, 4) (moving at full speed towards the upper limit), where it needs
u <= -8.1 N: feasible with |u| <= 10. validate_description's uniform margin (both rows
at once) is 0.941 (the worst-case search finds it at the corner (+-1, -+4)), bounded by
k_b c - d_bar ||grad B_i|| = 2 - 0.56 (the rows' sum).

Gains
-----
k_b = 2 1/s (the surrogate approaches the limit with time constant 0.5 s). alpha = 16,
k_d = 2 (lambda = 1 1/s). beta = 0.6: d_dot = 3 eps x1^2 x2 / m and
d_ddot = (6 eps x1 x2^2 + 3 eps x1^2 x2_dot) / m; along the scenario's solution
c1 = 0.19, c2 = 0.25 (measured), so (7) needs beta > 0.19 + 0.25 / 14 = 0.21 and 0.6
leaves a factor 3. (The worst cases over all of S', c1 = 4.8 and c2 = 52, would need
beta = 8.5, whose sampled chattering floor, about 0.44 beta sqrt(h), would exceed the
0.01 identification tolerance at any affordable step.) Not a negative control here:
beta = 0 also converges, since d drifts slowly once x1 settles.

Nominal law
-----------
LQR, u_nom = clip(-K (x - x_ref), -10, 10) with K = control.lqr(sys, Q, R)[0],
Q = diag(10, 1), R = 0.1, x_ref = (1.5, 0) (beyond the limit, so the filter acts).
"""
from pathlib import Path

import control
import numpy as np

from rise_cbf.plants.models.linear import DEFAULT_A, DEFAULT_B
from rise_cbf.scenarios.linear_description import ecbf_position_rows, make_linear_description
from rise_cbf.rise_cbf_filter.config import FilterConfig
from rise_cbf.rise_cbf_filter.system import SystemDescription

#: Position limit c (m) and look-ahead time T (s) of the surrogate barrier.
LIMIT, LOOK_AHEAD = 1.0, 0.5
#: Input bound |u| <= U_MAX, N.
U_MAX = 10.0
#: Gains (justified in the module docstring); d_bar is passed separately.
# lipschitz_d: a declared Lipschitz bound of d on S for the sampled bound (measured 1.20 on samples of S)
CONFIG = FilterConfig(alpha=16.0, k_d=2.0, beta=0.6, k_b=2.0, lipschitz_d=1.3)
D_BAR = 0.5


def describe(resources: Path) -> SystemDescription:
    """The controller's description of the default linear plant (mass-spring-damper) (see the module docstring).

    Parameters
    ----------
    resources : Path
        Folder of the description's data files (unused: it has none).

    Returns
    -------
    SystemDescription
        n = 2 states, m = 1 input, with a built-in nominal law.
    """
    sys = control.ss(DEFAULT_A, DEFAULT_B, np.eye(2), np.zeros((2, 1)))
    rows, offsets = ecbf_position_rows(2, position=0, velocity=1, k=LOOK_AHEAD, limit=LIMIT)
    v_max = 2.0 * LIMIT / LOOK_AHEAD
    return make_linear_description(
        sys, Q=np.diag([10.0, 1.0]), R=0.1, barrier_rows=rows, barrier_offsets=offsets, x_ref=(1.5, 0.0),
        d_bar=D_BAR, sample_lower=(-LIMIT, -v_max), sample_upper=(LIMIT, v_max), config=CONFIG,
        input_lower=(-U_MAX,), input_upper=(U_MAX,), name="Linear", state_names=("x1", "x2"),
        input_names=("force",), barrier_names=["upper (x1 + T x2 - c)", "lower (-x1 - T x2 - c)"],
        units={"x1": "m", "x2": "m/s", "force": "N", "B[1]": "m", "B[2]": "m"},
        description="Mass-spring-damper with a softening spring: RISE observer + CBF-QP on an ECBF position limit",
    )
