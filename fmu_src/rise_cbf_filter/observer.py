"""The RISE-based disturbance observer, eqs. (5)-(6), sampled at the control step.

Implementable (integral) form, since x_tilde_dot is not measured:

    x_hat_dot = f(x) + g(x) u + d_hat + alpha x_tilde                          (5)
    d_hat(t)  = d_hat(0) + k_d x_tilde(t)
                + int_0^t [(k_d alpha + 1) x_tilde + beta dir(x_tilde)] dtau   (6, integrated)

with x_hat(0) = x(0). At the sample times t_k = k h, the estimate is read from the
measured x_k; then x_hat and the integral advance by one explicit Euler step of length h
with u_k held, as the paper's simulation integrates.
"""
from __future__ import annotations

import numpy as np


def direction(v: np.ndarray) -> np.ndarray:
    """dir(v) = v / ||v|| if v != 0, else 0 (exactly as defined after (6))."""
    norm = float(np.sqrt(v @ v))
    if norm == 0.0:
        return np.zeros_like(v)
    return v / norm


class RiseObserver:
    """Discrete-time RISE observer with state (x_hat, integral of (6)).

    Parameters
    ----------
    n : int
        State dimension.
    alpha, k_d, beta : float
        The gains of (5)-(6).

    Notes
    -----
    Call :meth:`start` with the first measured state, then at each sample
    :meth:`estimate` (reads x_k, gives d_hat_k) followed by :meth:`advance`
    (integrates to t_{k+1} with the input actually applied).
    """

    def __init__(self, n: int, alpha: float, k_d: float, beta: float):
        self.n = int(n)
        self.alpha = float(alpha)
        self.k_d = float(k_d)
        self.beta = float(beta)
        self.x_hat = np.zeros(self.n)
        self.integral = np.zeros(self.n)
        self.d_hat0 = np.zeros(self.n)
        self.x_tilde = np.zeros(self.n)
        self.d_hat = np.zeros(self.n)
        self.started = False

    def start(self, x0: np.ndarray, d_hat0: np.ndarray | None = None) -> None:
        """Set x_hat(0) = x(0), the integral to 0 and d_hat(0) (default 0)."""
        self.x_hat[:] = x0
        self.integral[:] = 0.0
        self.d_hat0[:] = 0.0 if d_hat0 is None else d_hat0
        self.x_tilde[:] = 0.0
        self.d_hat[:] = self.d_hat0
        self.started = True

    def estimate(self, x: np.ndarray) -> np.ndarray:
        """d_hat at the current sample from the measured state x, shape (n,).

        The returned array is the observer's own buffer: copy it to keep it.
        """
        np.subtract(x, self.x_hat, out=self.x_tilde)
        np.multiply(self.x_tilde, self.k_d, out=self.d_hat)
        self.d_hat += self.d_hat0
        self.d_hat += self.integral
        return self.d_hat

    def advance(self, known_rate: np.ndarray, h: float) -> None:
        """Integrate (5) and (6) over one sample of length h.

        Parameters
        ----------
        known_rate : ndarray, shape (n,)
            f(x_k) + g(x_k) u_k, with the input u_k applied over the sample.
        h : float
            Sample length.
        """
        xt = self.x_tilde
        self.x_hat += h * (known_rate + self.d_hat + self.alpha * xt)
        self.integral += h * ((self.k_d * self.alpha + 1.0) * xt + self.beta * direction(xt))

    def get_state(self) -> dict:
        """The full observer state as plain lists (JSON-serialisable)."""
        return {
            "x_hat": self.x_hat.tolist(), "integral": self.integral.tolist(),
            "d_hat0": self.d_hat0.tolist(), "x_tilde": self.x_tilde.tolist(),
            "d_hat": self.d_hat.tolist(), "started": self.started,
        }

    def set_state(self, state: dict) -> None:
        """Restore a state produced by :meth:`get_state`."""
        for key in ("x_hat", "integral", "d_hat0", "x_tilde", "d_hat"):
            getattr(self, key)[:] = state[key]
        self.started = bool(state["started"])
