"""System description of a planar robot avoiding a disc in an unknown wind (plant: :mod:`rise_cbf.plants.models.robot`).

Known part
----------
x = p = (p1, p2) (m), u = velocity command (m/s): xdot = u + d(x), so f = 0, g = I.
The wind d(x) = w(p) = (0.3 sin p2, 0.2 cos p1) is unknown to the controller and is
what the RISE observer identifies.

Barrier and relative degree
---------------------------
B(x) = r^2 - ||p - c||^2 <= 0: stay outside the disc of radius r = 1 m about
c = (0, 1.5) m. grad B = -2 (p - c) varies with x and ||grad B|| = 2 ||p - c|| >= 2 r > 0 on
S, so grad B^T g = grad B^T != 0 on S: relative degree one. S is unbounded; the
sample box is the square of half-width 4 m about c (the region the robot travels in).

Input bounds: |u_i| <= 1 m/s.

Disturbance bound
-----------------
||w(p)|| <= sqrt(0.3^2 + 0.2^2) = 0.361 m/s for every p (not only on S); d_bar = 0.4
(10 % margin on the amplitudes).

Remark 7
--------
With the box, max_u (-grad B^T u) = 2 u_max ||p - c||_1 >= 2 u_max ||p - c||, so K_UB(x)
is nonempty wherever 2 ||p - c|| (u_max - d_bar) >= k_b B, in particular on all of S
(B <= 0) since u_max = 1 > d_bar; the margin on the boundary is at least
2 r (u_max - d_bar) = 1.2.

Gains
-----
k_b = 2 1/s (the disc boundary is approached with time constant 0.5 s).
alpha = 16, k_d = 2 (lambda = min(alpha - 1, k_d) / 2 = 1 1/s). beta = 0.8: along
solutions ||d_dot|| <= ||dw/dp|| ||p_dot|| <= 0.3 (sqrt(2) + 0.36) = 0.53 = c1 and
||d_ddot|| <= ||d^2 w|| ||p_dot||^2 + ||dw/dp|| ||p_ddot|| <= 0.3 * 1.77^2 + 0.3 * 2.3 = 1.63 = c2
(worst cases over the box), so (7) needs beta > 0.53 + 1.63 / max(1, alpha - k_d) = 0.65;
along the scenario's solution c1 = 0.26, c2 = 0.63 (beta > 0.31). Why not larger: with
the sampled (Euler) observer the sign term leaves a chattering floor of ||d_tilde|| that
grows with beta h and shrinks with alpha (measured at h = 1e-3: 0.015 at alpha = 8,
beta = 1.5; 0.0075 at alpha = 16, beta = 0.8), and the identification check needs it
below 0.01. beta = 0 (a linear observer) lags the drifting wind by ~0.1 m/s.

Nominal law
-----------
Go to goal: u_nom = clip(k_p (p_goal - p), -u_max, u_max), p_goal = (3, 1.5), k_p = 1 1/s;
from the start (-3, 1.5) the straight line runs through the disc's centre.
"""
from pathlib import Path

import numpy as np

from rise_cbf.rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf.rise_cbf_filter.system import SystemDescription

#: Speed bound per component, m/s.
U_MAX = 1.0
#: Half-width of the sample box about the obstacle centre, m.
SAMPLE_HALF_WIDTH = 4.0
#: Default obstacle centre (the sample box is centred on it).
CENTRE = (0.0, 1.5)
#: Gains (justified in the module docstring).
# lipschitz_d: a declared Lipschitz bound of d on S for the sampled bound (measured 0.30 on samples of S);
# barrier_curvature: grad B = -2 (p - c) of the disc keep-out has Lipschitz constant 2
CONFIG = FilterConfig(alpha=16.0, k_d=2.0, beta=0.8, d_bar=0.4, k_b=2.0, lipschitz_d=0.35, barrier_curvature=2.0)


def describe(resources: Path) -> SystemDescription:
    """The controller's description of the planar robot (see the module docstring).

    Parameters
    ----------
    resources : Path
        Folder of the description's data files (unused: it has none).

    Returns
    -------
    SystemDescription
        n = 2 states, m = 2 inputs, with a built-in nominal law.
    """
    def barrier(t, x, p):
        e1, e2 = x[0] - p["obstacle_1"], x[1] - p["obstacle_2"]
        return np.array([p["radius"] ** 2 - e1 * e1 - e2 * e2])

    def jacobian(t, x, p):
        return np.array([[-2.0 * (x[0] - p["obstacle_1"]), -2.0 * (x[1] - p["obstacle_2"])]])

    def nominal(t, x, p):
        u = p["k_p"] * np.array([p["goal_1"] - x[0], p["goal_2"] - x[1]])
        return np.clip(u, -U_MAX, U_MAX)

    def check_params(p):
        for key, value in p.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise ConfigError(key, value, "a finite number")
        for key in ("radius", "k_p"):
            if p[key] <= 0:
                raise ConfigError(key, p[key], "a number > 0")

    lower = tuple(c - SAMPLE_HALF_WIDTH for c in CENTRE)
    upper = tuple(c + SAMPLE_HALF_WIDTH for c in CENTRE)
    return SystemDescription(
        name="Robot", n=2, m=2, barrier=barrier, barrier_jacobian=jacobian, config=CONFIG,
        input_lower=(-U_MAX, -U_MAX), input_upper=(U_MAX, U_MAX), nominal=nominal,
        params={"obstacle_1": CENTRE[0], "obstacle_2": CENTRE[1], "radius": 1.0, "goal_1": 3.0, "goal_2": 1.5,
                "k_p": 1.0},
        check_params=check_params, sample_lower=lower, sample_upper=upper,
        state_names=("p1", "p2"), input_names=("v1", "v2"), barrier_names=["obstacle (r^2 - ||p - c||^2)"],
        units={"p1": "m", "p2": "m", "v1": "m/s", "v2": "m/s", "obstacle_1": "m", "obstacle_2": "m", "radius": "m",
               "goal_1": "m", "goal_2": "m", "k_p": "1/s", "B[1]": "m2"},
        ranges={"radius": "> 0", "k_p": "> 0"},
        description="Planar robot: RISE observer of the wind + CBF-QP obstacle avoidance",
    )
