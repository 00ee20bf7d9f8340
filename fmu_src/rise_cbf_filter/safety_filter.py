"""One step of the adaptive safety filter: RISE observer + bound chi + CBF-QP (14).

Pure numpy and OSQP; the controller FMU is a thin facade over :class:`SafetyFilter`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from .barrier import Barrier, LinearGamma
from .bounds import chi, disturbance_bound
from .config import FilterConfig, Mode
from .input_constraints import InputConstraints
from .observer import RiseObserver
from .qp import QPStatus, SafetyQP


class NonFiniteInputError(ValueError):
    """An input (state or nominal control) is NaN or infinite.

    Attributes
    ----------
    name : str
        The input's FMI-style name, e.g. ``x[2]``.
    value : float
    """

    def __init__(self, name: str, value: float, t: float):
        self.name, self.value, self.t = name, value, t
        super().__init__(f"input '{name}' is {value!r} at t = {t:.6g}: expected a finite number")


@dataclass
class FilterStep:
    """Everything one step produces (the FMU's outputs).

    Attributes
    ----------
    u : ndarray (m,)        safe input, held over [t, t + h)
    x_hat, d_hat : ndarray (n,)   observer state and estimate at t
    f_known : ndarray (n,)  the known drift used, f(x) (the secondary model, or 0)
    d_ub : float            d_UB(t) (d_bar in 'robust', 0 in 'model')
    b : ndarray (r,)        B(x)
    status : QPStatus
    n_active : int
    du_norm : float         ||u - u_nom||
    residual : float        worst QP constraint violation of u
    slack : float           largest slack of the relaxed QP (0 when OPTIMAL)
    x_tilde_norm : float    ||x - x_hat|| (measurable, Remark 6)
    """

    u: np.ndarray
    x_hat: np.ndarray
    d_hat: np.ndarray
    f_known: np.ndarray
    d_ub: float
    b: np.ndarray
    status: QPStatus
    n_active: int
    du_norm: float
    residual: float
    slack: float
    x_tilde_norm: float


class SafetyFilter:
    """kappa*(z) of (14) with the RISE observer (5)-(6).

    Parameters
    ----------
    config : FilterConfig
        Gains, bounds and mode.
    barrier : Barrier
        B(x) and its Jacobian.
    m : int
        Input dimension.
    known_drift : callable, optional
        ``f(t, x) -> (n,)``, the known part of the drift (including a secondary model,
        e.g. a DNN). None means f = 0.
    input_gain : callable, optional
        ``g(t, x) -> (n, m)``. None means g = I (n = m).
    input_constraints : InputConstraints, optional
        psi(x, u) <= 0 as linear rows and box bounds. None means Psi = R^m.
    """

    def __init__(self, config: FilterConfig, barrier: Barrier, m: int,
                 known_drift: Optional[Callable] = None, input_gain: Optional[Callable] = None,
                 input_constraints: Optional[InputConstraints] = None):
        self.config = config
        self.barrier = barrier
        self.n, self.m = barrier.n, int(m)
        if input_gain is None and self.n != self.m:
            raise ValueError(f"input_gain: got None with n = {self.n}, m = {self.m}, expected g(x) when n != m")
        self.known_drift = known_drift
        self.input_gain = input_gain
        self._g_identity = np.eye(self.n)
        self.input_constraints = input_constraints
        has_box = input_constraints is not None and np.any(np.isfinite(np.r_[input_constraints.box(np.zeros(self.n))]))
        k = input_constraints.n_rows if input_constraints is not None else 0
        self.qp = SafetyQP(self.m, barrier.r, k=k, box=bool(has_box), residual_tol=config.residual_tol)
        self.gamma = LinearGamma(config.k_b)
        self.observer = RiseObserver(self.n, config.alpha, config.k_d, config.beta)
        self._zeros_n = np.zeros(self.n)
        self._t0 = None

    def reset(self) -> None:
        """Back to the state before the first step (x_hat is set from the next x)."""
        self.observer.started = False
        self.qp.reset()
        self._t0 = None

    def _check_finite(self, t: float, name: str, v: np.ndarray) -> None:
        if not np.all(np.isfinite(v)):
            i = int(np.argmin(np.isfinite(v)))
            raise NonFiniteInputError(f"{name}[{i + 1}]", float(v[i]), t)

    def step(self, t: float, x: np.ndarray, u_nom: np.ndarray, h: float) -> FilterStep:
        """Compute the safe input at sample time t and advance the observer to t + h.

        Parameters
        ----------
        t : float
            Sample time.
        x : ndarray, shape (n,)
            Measured state x(t).
        u_nom : ndarray, shape (m,)
            Nominal input kappa_nom(t).
        h : float
            Sample length (> 0).

        Returns
        -------
        FilterStep

        Raises
        ------
        NonFiniteInputError
            If x or u_nom has a NaN or infinite entry.
        """
        x = np.asarray(x, dtype=float)
        u_nom = np.asarray(u_nom, dtype=float)
        self._check_finite(t, "x", x)
        self._check_finite(t, "u_nom", u_nom)
        if not (h > 0.0 and np.isfinite(h)):
            raise ValueError(f"step size: got {h!r}, expected a finite h > 0")
        cfg = self.config
        if self._t0 is None:
            self._t0 = t
        f = self.known_drift(t, x) if self.known_drift is not None else self._zeros_n
        g = self.input_gain(t, x) if self.input_gain is not None else self._g_identity
        b = self.barrier.value(x)
        jac = self.barrier.jacobian(x)

        if cfg.mode is Mode.RISE:
            if not self.observer.started:
                self.observer.start(x)
            d_hat = self.observer.estimate(x)
            d_ub = disturbance_bound(t - self._t0, cfg.d_bar, cfg.rate, cfg.bound_form, cfg.d_ub_floor)
            chi_values = chi(jac, d_hat, d_ub, cfg.d_bar)
        elif cfg.mode is Mode.ROBUST:
            d_hat = self._zeros_n
            d_ub = cfg.d_bar
            chi_values = cfg.d_bar * np.sqrt(np.einsum("ij,ij->i", jac, jac))
        else:
            d_hat = self._zeros_n
            d_ub = 0.0
            chi_values = 0.0

        a_bar = jac @ g
        b_bar = -self.gamma(b) - jac @ f - chi_values
        ic = self.input_constraints
        if ic is not None:
            a_u, b_u = ic.rows(x)
            lower, upper = ic.box(x)
            res = self.qp.solve(u_nom, a_bar, b_bar, a_u, b_u, lower, upper)
        else:
            res = self.qp.solve(u_nom, a_bar, b_bar)
        u = res.u
        if cfg.mode is Mode.RISE:
            x_hat = self.observer.x_hat.copy()
            x_tilde_norm = float(np.sqrt(self.observer.x_tilde @ self.observer.x_tilde))
            d_hat = d_hat.copy()
            self.observer.advance(f + g @ u, h)
        else:
            x_hat, x_tilde_norm = x.copy(), 0.0
        du = u - u_nom
        return FilterStep(u=u, x_hat=x_hat, d_hat=d_hat, f_known=np.array(f, dtype=float), d_ub=float(d_ub),
                          b=np.asarray(b, dtype=float), status=res.status, n_active=res.n_active,
                          du_norm=float(np.sqrt(du @ du)), residual=res.residual, slack=res.slack,
                          x_tilde_norm=x_tilde_norm)

    def get_state(self) -> dict:
        """Observer, QP hold and start time (JSON-serialisable)."""
        return {"observer": self.observer.get_state(), "qp": self.qp.get_state(), "t0": self._t0}

    def set_state(self, state: dict) -> None:
        self.observer.set_state(state["observer"])
        self.qp.set_state(state["qp"])
        self._t0 = state["t0"]
