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

import math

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
        # work buffers of advance(): the new x_hat and integral are built here, checked,
        # then swapped in (no allocation per step, nothing changed if the check fails)
        self._next_x_hat = np.zeros(self.n)
        self._next_integral = np.zeros(self.n)
        self._tmp = np.zeros(self.n)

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

    def advance(self, known_rate: np.ndarray, h: float) -> bool:
        """Integrate (5) and (6) over one sample of length h (explicit Euler).

        x_hat += h (known_rate + d_hat + alpha x_tilde),
        integral += h ((k_d alpha + 1) x_tilde + beta dir(x_tilde)),
        with d_hat and x_tilde from the last :meth:`estimate`.

        Parameters
        ----------
        known_rate : ndarray, shape (n,)
            f(x_k) + g(x_k) u_k, with the input u_k applied over the sample.
        h : float
            Sample length (any h > 0: a step size that changes between samples is
            integrated with the h given).

        Returns
        -------
        bool
            True if the step was taken; False (and nothing changed) if the new x_hat or
            integral would not be finite or have entries beyond ~1e154 (an overflow).
        """
        xt, tmp = self.x_tilde, self._tmp
        dx, di = self._next_x_hat, self._next_integral
        # the same operations in the same order as h * (known_rate + d_hat + alpha * xt)
        np.add(known_rate, self.d_hat, out=dx)
        np.multiply(xt, self.alpha, out=tmp)
        dx += tmp
        dx *= h
        dx += self.x_hat
        np.multiply(xt, self.k_d * self.alpha + 1.0, out=di)
        norm = float(np.sqrt(xt @ xt))
        if norm != 0.0:
            np.divide(xt, norm, out=tmp)
            tmp *= self.beta
            di += tmp
        else:
            di += 0.0  # beta dir(0) = +0, added as the unbuffered form adds it
        di *= h
        di += self.integral
        if not float(np.vdot(dx, dx)) + float(np.vdot(di, di)) < math.inf:  # NaN, inf, beyond 1e154
            return False
        self.x_hat, self._next_x_hat = dx, self.x_hat
        self.integral, self._next_integral = di, self.integral
        return True

    def get_state(self) -> dict:
        """The full observer state as plain lists (JSON-serialisable).

        Returns
        -------
        dict
            ``x_hat``, ``integral``, ``d_hat0``, ``x_tilde``, ``d_hat`` (each (n,)),
            ``started`` (bool) and the gains ``alpha``, ``k_d``, ``beta``.
        """
        return {
            "x_hat": self.x_hat.tolist(), "integral": self.integral.tolist(),
            "d_hat0": self.d_hat0.tolist(), "x_tilde": self.x_tilde.tolist(),
            "d_hat": self.d_hat.tolist(), "started": bool(self.started),
            "alpha": self.alpha, "k_d": self.k_d, "beta": self.beta,
        }

    def set_state(self, state: dict) -> None:
        """Restore a state produced by :meth:`get_state` (gains included when present).

        Raises
        ------
        ValueError
            An entry of the wrong shape.
        """
        for key in ("x_hat", "integral", "d_hat0", "x_tilde", "d_hat"):
            value = np.asarray(state[key], dtype=float)
            if value.shape != (self.n,):
                raise ValueError(f"observer state '{key}': got shape {value.shape}, expected ({self.n},)")
            getattr(self, key)[:] = value
        self.started = bool(state["started"])
        for key in ("alpha", "k_d", "beta"):
            if key in state:
                setattr(self, key, float(state[key]))
