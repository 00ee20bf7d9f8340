"""System description of a torque-limited pendulum with unknown friction (plant: :mod:`rise_cbf.plants.models.pendulum`).

Known part
----------
x = (theta, omega), u = torque; m = 1 kg, l = 1 m, g = 9.81 m/s^2 (theta = 0 hanging)::

    f(x) = (omega, -(g / l) sin(theta)),   g(x) = (0, 1 / (m l^2))^T

The friction d(x) = (0, -(b omega + tau_c tanh(omega / w_s)) / (m l^2)) (true b = 0.2 N m s,
tau_c = 0.3 N m, w_s = 0.5 rad/s) is unknown; the RISE observer identifies it.

Barrier and relative degree
---------------------------
The limit |theta| <= theta_max = pi/4 alone is relative degree two (grad(theta)^T g = 0).
The filter uses B = (theta + T omega - theta_max, -theta - T omega - theta_max), T = 0.5 s.
Why relative degree one: grad B_1 = (1, T), so grad B_1^T g = T / (m l^2) = 0.5 != 0 at every
x (and -0.5 for B_2); the barrier's omega component is what the torque acts on. And why it
keeps the limit: B_1 <= 0 means theta_dot <= (theta_max - theta) / T, so
theta(t) - theta_max <= (theta(0) - theta_max) exp(-t / T) <= 0. S' = S intersected with
{|theta| <= theta_max} is forward invariant and bounded, |omega| <= 2 theta_max / T = pi rad/s;
the sample box [-pi/4, pi/4] x [-pi, pi] meets S exactly in S'.

Input bounds: |u| <= 20 N m.

Disturbance bound
-----------------
On S', |d| <= (b |omega| + tau_c) / (m l^2) <= 0.2 pi + 0.3 = 0.93; d_bar = 1.0.

Remark 7
--------
At B_1 = 0 with u = -u_max, K_UB needs omega - T (g / l) sin(theta) + d_bar sqrt(1 + T^2)
<= T u_max / (m l^2). On the boundary omega = (theta_max - theta) / T; the worst point is
(-pi/4, pi), where the left side is pi + 3.47 + 1.12 = 7.73 <= 10: margin 2.27 for that
row. The uniform margin of validate_description's LP (both rows at once) is 0.45: adding
the two rows bounds it by k_b theta_max - d_bar ||grad B_i|| = 1.57 - 1.12 everywhere.

Gains
-----
k_b = 2 1/s. alpha = 16, k_d = 2 (lambda = 1 1/s). beta = 1.5: d_dot =
-(b + (tau_c / w_s) sech^2(omega / w_s)) omega_dot / (m l^2), so c1 <= 0.8 max |omega_dot|;
with the nominal PD swing (omega_dot <= k_p (theta* - theta) = 6.3 rad/s^2 at the start)
and the filter's braking, the scenario's solution has c1 = 0.71, c2 = 3.3 (measured), so
(7) needs beta > 0.71 + 3.3 / 14 = 0.95; 1.5 leaves 60 %. No larger: the sampled sign
term's chattering floor of ||d_tilde|| (0.011 at beta = 1.5, h = 1e-3; 0.008 at the
scenario's h = 5e-4) must stay below the 0.01 identification tolerance.
Friction is dissipative and vanishes at rest, so dropping the observer ('model' mode)
is not unsafe here; the meaningful negative control is 'robust', which stops
d_bar ||grad B|| / k_b = 0.56 rad short of the limit.

Nominal law
-----------
Gravity-compensated PD towards theta* = pi/2 (beyond the limit):
u_nom = clip(m l^2 (k_p (theta* - theta) - k_v omega) + m g l sin(theta), -u_max, u_max),
k_p = 4 1/s^2, k_v = 4 1/s.
"""
from pathlib import Path

import numpy as np

from rise_cbf.rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf.rise_cbf_filter.system import SystemDescription

#: Angle limit (rad) and look-ahead time (s) of the barrier.
THETA_MAX, LOOK_AHEAD = np.pi / 4.0, 0.5
#: Torque bound, N m.
U_MAX = 20.0
#: Rigid-body parameters the controller knows.
MASS, LENGTH, GRAVITY = 1.0, 1.0, 9.81
#: Gains (justified in the module docstring).
# lipschitz_d: a declared Lipschitz bound of d on S for the sampled bound (measured 0.80 on samples of S)
CONFIG = FilterConfig(alpha=16.0, k_d=2.0, beta=1.5, d_bar=1.0, k_b=2.0, lipschitz_d=0.9)


def describe(resources: Path) -> SystemDescription:
    """The controller's description of the pendulum (see the module docstring).

    Parameters
    ----------
    resources : Path
        Folder of the description's data files (unused: it has none).

    Returns
    -------
    SystemDescription
        n = 2 states, m = 1 input, with a built-in nominal law.
    """
    inertia = MASS * LENGTH ** 2

    def barrier(t, x, p):
        s = x[0] + p["look_ahead"] * x[1]
        return np.array([s - p["theta_max"], -s - p["theta_max"]])

    def jacobian(t, x, p):
        k = p["look_ahead"]
        return np.array([[1.0, k], [-1.0, -k]])

    def drift(t, x, p):
        return np.array([x[1], -(GRAVITY / LENGTH) * np.sin(x[0])])

    def gain(t, x, p):
        return np.array([[0.0], [1.0 / inertia]])

    def nominal(t, x, p):
        u = inertia * (p["k_p"] * (p["target"] - x[0]) - p["k_v"] * x[1]) + MASS * GRAVITY * LENGTH * np.sin(x[0])
        return np.array([min(max(u, -U_MAX), U_MAX)])

    def check_params(p):
        for key, value in p.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise ConfigError(key, value, "a finite number")
        for key in ("theta_max", "look_ahead", "k_p", "k_v"):
            if p[key] <= 0:
                raise ConfigError(key, p[key], "a number > 0")

    # the sample box (and d_bar) follow the default theta_max and look_ahead; changing those
    # parameters needs a new validation of the description
    v_max = 2.0 * THETA_MAX / LOOK_AHEAD
    return SystemDescription(
        name="Pendulum", n=2, m=1, barrier=barrier, barrier_jacobian=jacobian, drift=drift, input_gain=gain,
        config=CONFIG, input_lower=(-U_MAX,), input_upper=(U_MAX,), nominal=nominal,
        params={"theta_max": THETA_MAX, "look_ahead": LOOK_AHEAD, "target": np.pi / 2.0, "k_p": 4.0, "k_v": 4.0},
        check_params=check_params, sample_lower=(-THETA_MAX, -v_max), sample_upper=(THETA_MAX, v_max),
        state_names=("theta", "omega"), input_names=("torque",),
        barrier_names=["upper (theta + T omega - theta_max)", "lower (-theta - T omega - theta_max)"],
        units={"theta": "rad", "omega": "rad/s", "torque": "N.m", "theta_max": "rad", "look_ahead": "s",
               "target": "rad", "k_p": "1/s2", "k_v": "1/s", "B[1]": "rad", "B[2]": "rad"},
        ranges={"theta_max": "> 0", "look_ahead": "> 0", "k_p": "> 0", "k_v": "> 0"},
        description="Torque-limited pendulum: RISE observer of the friction + CBF-QP angle limit",
    )
