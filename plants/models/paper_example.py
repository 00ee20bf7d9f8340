"""The example system of Sec. V of the paper, as pure numpy.

    xdot = f_k(x) + u,   x, u in R^2
    f_k(x) = (cos(x1) sin(x2) tanh(x2) + sech(x1)^2,  sech(x1)^2)

and the desired spiral ``xd(t) = min(0.1 t, 5) (sin t, -cos t)`` with the nominal
tracker ``kappa_nom = xd_dot(t) - f_k(x) - K (x - xd(t))`` (the nominal law is given
the true f_k, as in the paper). Every function follows one signature style:
``f(t, x, u, params)`` where it makes sense, numpy arrays of shape ``(2,)`` in and out.
"""
from __future__ import annotations

import numpy as np

from rise_cbf.plants.numeric_perturbation import perturbed

N_STATES = 2
N_INPUTS = 2

#: Tracking gain K = TRACKER_GAIN * I. The paper does not give K; 5 / s makes the
#: tracking error time constant 0.2 s, fast next to the spiral's 1 rad/s.
TRACKER_GAIN = 5.0

#: The spiral's radius grows at 0.1 per second and saturates at 5 (t = 50 s).
SPIRAL_RATE = 0.1
SPIRAL_MAX_RADIUS = 5.0


def f_k(x: np.ndarray) -> np.ndarray:
    """The true drift f_k(x), shape (2,) -> (2,)."""
    return np.array(f_k_values(float(x[0]), float(x[1])))


def f_k_values(x1: float, x2: float) -> tuple[float, float]:
    """f_k at (x1, x2) as two floats (numpy's scalar cos, sin, tanh, cosh: the values of :func:`f_k`)."""
    sech2 = 1.0 / np.cosh(x1) ** 2
    return float(np.cos(x1) * np.sin(x2) * np.tanh(x2) + sech2), float(sech2)


def f_k_batch(x: np.ndarray) -> np.ndarray:
    """f_k on many states at once, shape (N, 2) -> (N, 2)."""
    x = np.asarray(x, dtype=float)
    x1, x2 = x[:, 0], x[:, 1]
    sech2 = 1.0 / np.cosh(x1) ** 2
    return np.stack([np.cos(x1) * np.sin(x2) * np.tanh(x2) + sech2, sech2], axis=1)


def f_k_jacobian(x: np.ndarray) -> np.ndarray:
    """Jacobian of f_k, shape (2,) -> (2, 2); used to check derivative estimates."""
    x1, x2 = float(x[0]), float(x[1])
    sech2 = 1.0 / np.cosh(x1) ** 2
    dsech2 = -2.0 * sech2 * np.tanh(x1)
    s, c, th = np.sin(x2), np.cos(x2), np.tanh(x2)
    return np.array([
        [-np.sin(x1) * s * th + dsech2, np.cos(x1) * (c * th + s * (1.0 - th ** 2))],
        [dsech2, 0.0],
    ])


def spiral_values(t: float) -> tuple[float, float, float, float]:
    """The desired spiral and its time derivative at time t, as floats: (xd1, xd2, xd1_dot, xd2_dot)."""
    growing = SPIRAL_RATE * t < SPIRAL_MAX_RADIUS
    r = SPIRAL_RATE * t if growing else SPIRAL_MAX_RADIUS
    r_dot = SPIRAL_RATE if growing else 0.0
    s, c = np.sin(t), np.cos(t)
    return float(r * s), float(-r * c), float(r_dot * s + r * c), float(-r_dot * c + r * s)


def nominal_tracker(t: float, x: np.ndarray, gain: float = TRACKER_GAIN) -> np.ndarray:
    """kappa_nom(t, x) = xd_dot - f_k(x) - K (x - xd), K = gain * I."""
    return nominal_and_desired(t, x, gain)[0]


def nominal_and_desired(t: float, x: np.ndarray, gain: float = TRACKER_GAIN) -> tuple[np.ndarray, np.ndarray]:
    """(kappa_nom(t, x), xd(t)) from one evaluation of the spiral (the tracker FMU's outputs).

    Element by element on floats, in the order of xd_dot - f_k(x) - gain (x - xd).
    """
    x1, x2 = float(x[0]), float(x[1])
    xd1, xd2, xd1_dot, xd2_dot = spiral_values(t)
    f1, f2 = f_k_values(x1, x2)
    u_nom = np.array([(xd1_dot - f1) - gain * (x1 - xd1), (xd2_dot - f2) - gain * (x2 - xd2)])
    return u_nom, np.array([xd1, xd2])


def dynamics(t: float, x: np.ndarray, u: np.ndarray, params=None) -> np.ndarray:
    """xdot = f_k(x) + u (python-control's ``f(t, x, u, params)`` signature)."""
    return f_k(x) + np.asarray(u, dtype=float)


def euler_step(x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """One explicit Euler step of length h with u held, as the paper integrates (its xdot
    moved by the test-only hook of :mod:`rise_cbf.plants.numeric_perturbation` when that is set)."""
    return x + h * perturbed(dynamics(0.0, x, u))


def rk4_step(x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """One classical RK4 step of length h with u held (zero-order hold)."""
    def xdot(x):
        return perturbed(dynamics(0.0, x, u))

    k1 = xdot(x)
    k2 = xdot(x + 0.5 * h * k1)
    k3 = xdot(x + 0.5 * h * k2)
    k4 = xdot(x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def simulate_tracking(stop_time: float, step: float, x0=(0.0, 0.0),
                      gain: float = TRACKER_GAIN) -> tuple[np.ndarray, np.ndarray]:
    """Unfiltered closed loop under the nominal tracker, explicit Euler.

    Returns
    -------
    t : ndarray, shape (N,)
    x : ndarray, shape (N, 2)
    """
    n = int(round(stop_time / step)) + 1
    t = np.arange(n) * step
    x = np.empty((n, N_STATES))
    x[0] = x0
    for k in range(n - 1):
        x[k + 1] = euler_step(x[k], nominal_tracker(t[k], x[k], gain), step)
    return t, x
