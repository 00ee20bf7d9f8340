"""One step of the adaptive safety filter: RISE observer + bound chi + CBF-QP (14).

Pure numpy and OSQP; the controller FMU is a thin facade over :class:`SafetyFilter`.

What a step refuses (it raises a :class:`StepRefusedError` and changes nothing, so
the same step may be retried; the FMU turns it into a failed ``doStep`` and a
``fault`` code, :class:`Fault`):

* an input that is NaN or infinite (:class:`NonFiniteInputError`) or whose magnitude
  exceeds ``INPUT_LIMIT`` = 1e100 (:class:`InputRangeError`): no physical state is
  that large, and beyond it squares and gain products overflow;
* a step size that is not a finite h > 0, or a sample time t that does not continue
  the previous step (t = t_prev + h_prev, to 1e-3 h_prev) (:class:`StepTimingError`);
  a step size that changes from one step to the next is fine: the observer integrates
  with the h given; in mode 'rise' with the Euler observer, a step at or beyond the
  observer's stability limit (:func:`~rise_cbf.rise_cbf_filter.observer.euler_step_limit`:
  h >= 0.255 s at alpha = 8, k_d = 2), and with the 'sampled' bound a step with
  k_b h > 1 (the sampled CBF condition B_{k+1} <= (1 - k_b h) B_k no longer keeps
  B <= 0) (:class:`StepTimingError`);
* a computed value that is NaN, infinite or beyond what the QP solver can be trusted
  with (the drift, input gain, barrier or its Jacobian of the description, chi, the
  observer's estimate, or an observer update that would overflow)
  (:class:`ComputedValueError`, naming the quantity and the state).

A QP that is infeasible or not solved to tolerance is not refused: it is reported
(:class:`~rise_cbf.rise_cbf_filter.qp.QPStatus`, ``slack``) with the policy of
:mod:`rise_cbf.rise_cbf_filter.qp`.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Callable, NamedTuple, Optional

import numpy as np

from .barrier import Barrier, LinearGamma
from .bounds import disturbance_bound, sampled_bound
from .config import TUNABLE, BoundForm, ConfigError, FilterConfig, Mode, ObserverIntegrator
from .increment import IncrementMeter
from .input_constraints import InputConstraints
from .monitor import GuaranteeMonitor
from .observer import RiseObserver, euler_spectral_radius, euler_step_limit
from .qp import QPDataError, QPStatus, SafetyQP

#: Largest accepted magnitude of an input (state or nominal control).
INPUT_LIMIT = 1e100

#: The fast input check passes ||v|| up to this (the exact check decides above it).
_FAST_INPUT_LIMIT = INPUT_LIMIT * (1.0 - 1e-9)

#: Relative tolerance (of the previous step size) of the check t = t_prev + h_prev.
TIME_TOLERANCE = 1e-3

#: Version of the :meth:`SafetyFilter.get_state` layout.
STATE_VERSION = 2


class Fault(IntEnum):
    """Why a step was refused or failed (the controller FMU's ``fault`` output)."""

    #: the step was taken normally (the QP status may still be non-optimal)
    NONE = 0
    #: an input was NaN or infinite
    INPUT_NON_FINITE = 1
    #: an input's magnitude exceeded INPUT_LIMIT
    INPUT_OUT_OF_RANGE = 2
    #: a parameter set after initialization was refused (fixed, or a bad value)
    PARAMETER_REFUSED = 3
    #: the QP and its relaxation failed: the previous u is held
    QP_FAILED = 4
    #: the step size or the sample time was refused
    STEP_TIMING = 5
    #: a computed value was NaN, infinite or out of the solver's range
    COMPUTED_VALUE = 6
    #: the system description (or the filter) raised an exception
    EXCEPTION = 7


class StepRefusedError(ValueError):
    """A step that was not taken (nothing was changed).

    Attributes
    ----------
    fault : Fault
    t : float
    """

    fault = Fault.EXCEPTION

    def __init__(self, message: str, t: float):
        self.t = t
        super().__init__(message)


class NonFiniteInputError(StepRefusedError):
    """An input (state or nominal control) is NaN or infinite.

    Attributes
    ----------
    name : str
        The input's FMI-style name, e.g. ``x[2]``.
    value : float
    """

    fault = Fault.INPUT_NON_FINITE

    def __init__(self, name: str, value: float, t: float):
        self.name, self.value = name, value
        super().__init__(f"input '{name}' is {value!r} at t = {t:.6g}: expected a finite number", t)


class InputRangeError(StepRefusedError):
    """An input's magnitude exceeds :data:`INPUT_LIMIT`.

    Attributes
    ----------
    name : str
    value : float
    """

    fault = Fault.INPUT_OUT_OF_RANGE

    def __init__(self, name: str, value: float, t: float):
        self.name, self.value = name, value
        super().__init__(f"input '{name}' is {value!r} at t = {t:.6g}: expected |{name}| <= {INPUT_LIMIT:g}", t)


class StepTimingError(StepRefusedError):
    """A step size that is not a finite h > 0, or a t that does not continue the last step."""

    fault = Fault.STEP_TIMING


class ComputedValueError(StepRefusedError):
    """A value computed from the inputs is NaN, infinite or too large for the QP solver.

    Attributes
    ----------
    what : str
        The quantity, e.g. ``f(t, x)[2]`` (the description's known drift).
    value : float
    """

    fault = Fault.COMPUTED_VALUE

    def __init__(self, what: str, value: float, t: float, x: np.ndarray, detail: str = ""):
        self.what, self.value = what, value
        expected = "a finite number" if not math.isfinite(value) else "a value the QP solver can handle"
        super().__init__(f"t = {t:.6g}: {what} = {value!r} at x = {np.asarray(x).tolist()}: expected "
                         f"{expected}{detail}", t)


def _first_bad(v, limit: float = math.inf):
    """(index tuple, value) of the first entry that is not finite or exceeds limit, or None."""
    a = np.asarray(v, dtype=float)
    bad = ~(np.abs(a) <= limit)
    if not np.any(bad):
        return None
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    return idx, float(a[idx])


def _gain_times(g, u: list) -> list:
    """g u as a list (g None: the identity)."""
    if g is None:
        return list(u)
    return (np.asarray(g) @ np.asarray(u, dtype=float)).tolist()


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
    d_residual : float      ||d_m - d_hat||, the measured residual (0 at the first step)
    guarantee : int         1 while ||x_tilde|| is inside its Theorem 1 envelope
    monitor_trips : int     how often the monitor has tripped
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
    d_residual: float = 0.0
    guarantee: int = 1
    monitor_trips: int = 0


class StepValues(NamedTuple):
    """What :meth:`SafetyFilter.step_values` returns on the hot path: :class:`FilterStep`'s
    per-step fields, the vectors as lists of floats (``u`` also as an array)."""

    u: np.ndarray
    u_list: list
    x_hat: list
    d_hat: list
    f_known: list
    b: list
    d_ub: float
    status: QPStatus
    n_active: int
    du_norm: float
    residual: float
    slack: float
    x_tilde_norm: float


#: Builds a named tuple from a plain one in C (a NamedTuple's own __new__ is a Python call
#: with one argument per field: measurable on the hot path).
_new_tuple = tuple.__new__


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
        self.qp = SafetyQP(self.m, barrier.r, k=k, box=bool(has_box), residual_tol=config.residual_tol,
                           max_iter=config.qp_max_iter, solver=config.qp_solver)
        self.gamma = LinearGamma(config.k_b)
        self.observer = RiseObserver(self.n, config.alpha, config.k_d, config.beta,
                                     integrator=config.observer_integrator.value)
        self.monitor = GuaranteeMonitor(config, self.n)
        # fixed once built (bound_form, mode and the barrier are not tunable)
        self._sampled = config.bound_form is BoundForm.SAMPLED and config.mode is Mode.RISE
        self._time_varying = barrier.time_varying
        # the Euler observer's stability limit, checked before each step (mode 'rise')
        self._euler_limit = (euler_step_limit(config.alpha, config.k_d)
                             if config.mode is Mode.RISE and config.observer_integrator is ObserverIntegrator.EULER
                             else math.inf)
        self._zeros_n = np.zeros(self.n)
        self._zeros_n_list = [0.0] * self.n
        self._du_buf = np.zeros(self.m)
        self._jac_cache = None
        self._t0 = None
        self._t_next = None
        self._h_prev = None
        self._clear_history()

    def _clear_history(self) -> None:
        # the last samples for the measured disturbance d_m (increment.py), and the last
        # computed input u_k-1 (applied over [t_k, t_k+1) under a one-sample delay; before
        # the first step the plant holds u = 0, the outputs' start values)
        self.meter = IncrementMeter(self.n, self.config.sampled_window)
        self._u_prev = [0.0] * self.m
        self.d_residual = 0.0

    def reset(self) -> None:
        """Back to the state before the first step (x_hat is set from the next x)."""
        self.observer.started = False
        self.monitor.reset()
        self.qp.reset()
        self._t0 = None
        self._t_next = None
        self._h_prev = None
        self._clear_history()

    # --- gains ----------------------------------------------------------------------
    def set_gains(self, **changes) -> FilterConfig:
        """Change tunable gains of a running filter (``config.TUNABLE``: beta, d_bar,
        d_ub_floor, k_b); they act from the next step on.

        Parameters
        ----------
        **changes : float
            New values by name.

        Returns
        -------
        FilterConfig
            The new configuration.

        Raises
        ------
        ConfigError
            A name that is not tunable, or a value out of range (the message names the
            parameter, the value and the range); nothing is changed then.
        """
        for name, value in changes.items():
            if name not in TUNABLE:
                raise ConfigError(name, value, f"one of the tunable gains {', '.join(TUNABLE)} (the others are fixed "
                                               "once the filter is built)")
        cfg = dataclasses.replace(self.config, **changes)  # validates
        self.config = cfg
        self.observer.beta = cfg.beta
        self.gamma.k_b = cfg.k_b
        self.monitor.config = cfg
        return cfg

    # --- checks ---------------------------------------------------------------------
    @staticmethod
    def check_input(t: float, name: str, v: np.ndarray) -> None:
        """Raise NonFiniteInputError / InputRangeError unless every |v_i| <= INPUT_LIMIT.

        One dot product when all is well (NaN, inf and overflow all fail ``<=``; np.vdot
        overflows to inf without a RuntimeWarning).
        """
        if float(np.vdot(v, v)) <= INPUT_LIMIT * INPUT_LIMIT:
            return
        for i in range(v.shape[0]):
            value = float(v[i])
            if not math.isfinite(value):
                raise NonFiniteInputError(f"{name}[{i + 1}]", value, t)
            if abs(value) > INPUT_LIMIT:
                raise InputRangeError(f"{name}[{i + 1}]", value, t)
        i = int(np.argmax(np.abs(v)))
        raise InputRangeError(f"{name}[{i + 1}]", float(v[i]), t)  # ||v|| > limit, every entry below it

    def _check_timing(self, t: float, h: float) -> None:
        if not (h > 0.0 and math.isfinite(h)):
            raise StepTimingError(f"step size: got {h!r} at t = {t!r}, expected a finite h > 0", t)
        if not math.isfinite(t):
            raise StepTimingError(f"sample time: got t = {t!r}, expected a finite number", t)
        if h >= self._euler_limit:
            cfg = self.config
            raise StepTimingError(
                f"step size: got h = {h!r} at t = {t!r} with alpha = {cfg.alpha:g}, k_d = {cfg.k_d:g} (alpha h = "
                f"{cfg.alpha * h:.4g}): the Euler observer (5)-(6) is unstable for h >= {self._euler_limit:.4g} "
                f"(its error grows by {euler_spectral_radius(cfg.alpha, cfg.k_d, h):.3g} per step); expected "
                f"h < {self._euler_limit:.4g}, or observer_integrator = 'matched' (stable at every h)", t)
        if self.config.bound_form is BoundForm.SAMPLED and self.config.k_b * h > 1.0:
            raise StepTimingError(
                f"step size: got h = {h!r} at t = {t!r} with k_b = {self.config.k_b:g} (k_b h = "
                f"{self.config.k_b * h:.4g}): the sampled bound needs k_b h <= 1 (B_k+1 <= (1 - k_b h) B_k keeps "
                "B <= 0 only then); expected a smaller step or k_b", t)
        expected = self._t_next
        if expected is not None and not abs(t - expected) <= TIME_TOLERANCE * self._h_prev:
            raise StepTimingError(
                f"sample time: got t = {t!r}, expected t = {expected!r} (the previous step ended there; a step "
                f"must start where the last one ended, to {TIME_TOLERANCE:g} h: reset the filter, or restore a "
                "saved state, to jump in time)", t)

    def _diagnose(self, t, x, err, f, g, b, jac, chi_values, d_hat) -> ComputedValueError:
        """Name the quantity behind bad QP data (called only when the data check failed)."""
        for what, value in (("B(x)", b), ("dB/dx(x)", jac), ("f(t, x), the known drift", f),
                            ("g(t, x), the input gain", g), ("d_hat, the observer's estimate", d_hat),
                            ("chi", chi_values)):
            bad = _first_bad(value)
            if bad is not None:
                idx = "[" + ", ".join(str(i + 1) for i in bad[0]) + "]" if bad[0] else ""
                return ComputedValueError(f"{what}{idx}", bad[1], t, x)
        return ComputedValueError(f"QP data {err.what}", err.value, t, x,
                                  detail=f" ({err}: inputs this far out of the region the description is meant "
                                         "for)")

    # --- the step -------------------------------------------------------------------
    def step(self, t: float, x: np.ndarray, u_nom: np.ndarray, h: float) -> FilterStep:
        """Compute the safe input at sample time t and advance the observer to t + h.

        Parameters
        ----------
        t : float
            Sample time; after the first step, where the previous step ended.
        x : ndarray, shape (n,)
            Measured state x(t).
        u_nom : ndarray, shape (m,)
            Nominal input kappa_nom(t).
        h : float
            Sample length (> 0; it may change from step to step).

        Returns
        -------
        FilterStep

        Raises
        ------
        StepRefusedError
            :class:`NonFiniteInputError`, :class:`InputRangeError`,
            :class:`StepTimingError` or :class:`ComputedValueError` (see the module
            docstring); the filter is then as before the call.
        """
        v = self.step_values(t, x, u_nom, h)
        return FilterStep(u=v.u, x_hat=np.array(v.x_hat), d_hat=np.array(v.d_hat), f_known=np.array(v.f_known),
                          d_ub=v.d_ub, b=np.array(v.b), status=v.status, n_active=v.n_active,
                          du_norm=v.du_norm, residual=v.residual, slack=v.slack, x_tilde_norm=v.x_tilde_norm,
                          d_residual=self.d_residual, guarantee=self.monitor.guarantee,
                          monitor_trips=self.monitor.trips)

    def step_values(self, t: float, x: np.ndarray, u_nom: np.ndarray, h: float) -> StepValues:
        """:meth:`step` without the :class:`FilterStep`: what the controller FMU copies out.

        Returns
        -------
        StepValues
            ``u`` a new array and ``u_list`` its values; ``x_hat``, ``d_hat``, ``f_known``
            (n) and ``b`` (r) lists of floats; the rest floats and ints as in
            :class:`FilterStep`.

        Notes
        -----
        The arithmetic is that of the numpy form, operation by operation: element-wise
        operations on Python floats (the same IEEE operations), and numpy for every
        product of a matrix and a vector (which may use fused multiply-adds) and for
        ||v||^2. What depends on the Jacobian alone (row norms, A_bar = J g when g = I)
        is kept while the Jacobian's bytes do not change. The refusal checks are exact:
        a fast test on Python floats passes the ordinary case, and anything near a limit
        (or not finite) goes to the numpy check.
        """
        x = np.asarray(x, dtype=float)
        u_nom = np.asarray(u_nom, dtype=float)
        xl = x.tolist()
        ul = u_nom.tolist()
        if x.shape != (self.n,) or not math.hypot(*xl) <= _FAST_INPUT_LIMIT:
            self.check_input(t, "x", x)
        if u_nom.shape != (self.m,) or not math.hypot(*ul) <= _FAST_INPUT_LIMIT:
            self.check_input(t, "u_nom", u_nom)
        self._check_timing(t, h)
        cfg = self.config
        mode = cfg.mode
        t0 = t if self._t0 is None else self._t0
        f = self.known_drift(t, x) if self.known_drift is not None else self._zeros_n
        g = self.input_gain(t, x) if self.input_gain is not None else None
        fl = np.asarray(f, dtype=float).tolist()
        meter = self.meter
        measured = not meter.empty
        delay = cfg.input_delay
        # the input the plant applies over [t_k, t_k+1) when it is already known (a delay)
        u_now = self._u_prev if delay else None
        obs = self.observer
        started = obs.started
        d_bar = cfg.d_bar
        sampled = self._sampled
        if mode is Mode.RISE:
            if not started:
                obs.start(x)
            d_hat = obs.estimate_list(xl)
            s_xt = obs.x_tilde_sq
            x_tilde_norm = math.sqrt(s_xt) if s_xt < math.inf else math.hypot(*obs.x_tilde)
        else:
            d_hat = self._zeros_n_list
            x_tilde_norm = 0.0
        # ||d_m - d_hat_k||, d_m the disturbance measured from the state increments
        # (increment.py: over the last interval, exact for an Euler plant, or a window)
        if measured:
            u_last = meter.last_input()
            residual_w, reach, last_step, variation, span, v_new = meter.measure(
                xl, fl, u_last if g is None else _gain_times(g, u_last), d_hat)
            d_residual = residual_w
        else:
            d_residual, v_new = 0.0, None
        monitor = self.monitor
        if x_tilde_norm <= cfg.monitor_floor and monitor.guarantee and t >= monitor.hold_until:
            guarantee, trips, fallback = 1, monitor.trips, False  # inside the envelope's floor (mode rise)
        else:
            guarantee, trips, fallback = monitor.check(t, t - t0, x_tilde_norm)
        e_k = None
        if sampled:
            if not measured:
                e_k = d_bar  # ||d(x_0) - 0|| <= d_bar: nothing measured yet
            else:
                e_k = sampled_bound(d_residual, reach, last_step, variation, span, cfg.lipschitz_d, cfg.noise_bound)
        # where the constraint is imposed: at x_k, or, when the input acts one sample later
        # and the bound is the sampled one, at the one-step prediction of x_k+1
        tq, xq, fq, gq = t, x, f, g
        if sampled and delay:
            rate = [fi + gi + di for fi, gi, di in zip(fl, _gain_times(g, u_now), d_hat)]
            xq = np.array([xi + h * ri for xi, ri in zip(xl, rate)])
            tq = t + h
            fq = self.known_drift(tq, xq) if self.known_drift is not None else self._zeros_n
            gq = self.input_gain(tq, xq) if self.input_gain is not None else None
            spread = h * e_k  # ||x_k+1 - prediction|| <= h e_k (Euler plant)
            e_k = e_k + cfg.lipschitz_d * (math.hypot(*[a - c for a, c in zip(xq.tolist(), xl)]) + spread) \
                + cfg.k_b * spread
        b = self.barrier.value(tq, xq)
        jac = self.barrier.jacobian(tq, xq)
        norms, a_bar, a_bar_constant = self._jacobian_terms(jac, gq, mode)
        bl = np.asarray(b, dtype=float).tolist()
        if mode is Mode.RISE:
            if sampled:
                d_ub = min(e_k, d_bar + math.hypot(*d_hat))  # never above what d_bar alone gives
            else:
                d_ub = disturbance_bound(t - t0, d_bar, cfg.rate, cfg.bound_form, cfg.d_ub_floor)
            if fallback:
                d_ub = d_bar
                chi_values = [d_bar * nrm for nrm in norms]
            else:
                gd = (jac @ np.array(d_hat)).tolist()
                # np.minimum(d_bar |grad B_i|, grad B_i^T d_hat + d_UB |grad B_i|): the second on a
                # tie (what numpy's minimum returns, also for +0 / -0), NaN if either is NaN
                chi_values = []
                for nrm, gdi in zip(norms, gd):
                    lo_, hi_ = d_bar * nrm, gdi + d_ub * nrm
                    chi_values.append(lo_ if (lo_ < hi_ or lo_ != lo_) else hi_)
            if sampled:
                chi_values = self._sampled_margins(chi_values, norms, last_step if measured else None,
                                                   self._h_prev if measured else h, h)
        elif mode is Mode.ROBUST:
            d_ub = d_bar
            chi_values = [d_bar * nrm for nrm in norms]
        else:
            d_ub = 0.0
            chi_values = None
        jf = (jac @ fq).tolist()
        k_b = self.gamma.k_b
        if chi_values is None:
            b_bar = [(-(k_b * bi) - fi) - 0.0 for bi, fi in zip(bl, jf)]
        else:
            b_bar = [(-(k_b * bi) - fi) - ci for bi, fi, ci in zip(bl, jf, chi_values)]
        if self._time_varying:
            db_dt = np.asarray(self.barrier.time_derivative(tq, xq), dtype=float).tolist()
            b_bar = [bb - dt for bb, dt in zip(b_bar, db_dt)]
        ic = self.input_constraints
        try:
            if ic is not None:
                a_u, b_u = ic.rows(xq, tq)
                lower, upper = ic.box(xq, tq)
                res = self.qp.solve_values(u_nom, ul, a_bar, b_bar, a_u, b_u, lower, upper,
                                          a_bar_constant=a_bar_constant)
            else:
                res = self.qp.solve_values(u_nom, ul, a_bar, b_bar, a_bar_constant=a_bar_constant)
        except QPDataError as err:
            obs.started = started
            chi_arr = 0.0 if chi_values is None else np.array(chi_values)
            raise self._diagnose(t, xq, err, fq, self._g_identity if gq is None else gq, b, jac, chi_arr,
                                 np.array(d_hat)) from None
        u, u_list, status, residual, n_active, slack = res.u, res.u_list, res.status, res.residual, res.n_active, res.slack
        # the input the plant applies over [t_k, t_k+1): u_k, or u_k-1 under a one-sample delay
        applied, applied_list = (u, u_list) if not delay else (np.array(u_now), u_now)
        if g is None:
            # I @ u is u itself, unless an entry is a zero (numpy's product then decides its sign)
            gu = applied_list if all(applied_list) else (self._g_identity @ applied).tolist()
        else:
            gu = (g @ applied).tolist()
        known_rate = [fi + gi for fi, gi in zip(fl, gu)]
        if mode is Mode.RISE:
            x_hat = obs.x_hat_list()
            if not obs.advance_list(known_rate, h):
                obs.started = started
                raise ComputedValueError("the observer update x_hat + h (f + g u + d_hat + alpha x_tilde)", math.inf,
                                         t, x, detail=f" (h = {h!r}: it overflows; the QP's warm start is that of "
                                                      "this refused step)")
        else:
            x_hat, x_tilde_norm = xl, 0.0
        self._t0 = t0
        self._t_next = t + h
        self._h_prev = h
        meter.push(xl, h, known_rate, list(applied_list), v_new)
        self._u_prev = u_list
        if guarantee != monitor.guarantee or not guarantee:
            monitor.commit(t, guarantee, trips)
        self.d_residual = d_residual
        du = [a - c for a, c in zip(u_list, ul)]
        if any(du):
            buf = self._du_buf
            buf[:] = du
            s = float(np.vdot(buf, buf))
            du_norm = math.sqrt(s) if s < math.inf else math.hypot(*du)
        else:
            du_norm = 0.0  # numpy's ||0||: every product and sum is +0
        return _new_tuple(StepValues, (u, u_list, x_hat, d_hat, fl, bl, float(d_ub), status, n_active, du_norm,
                                       residual, slack, x_tilde_norm))

    def _sampled_margins(self, chi_values: list, norms: list, last_step, h_prev: float, h: float) -> list:
        """chi of the sampled form plus what the sampled loop needs beyond the bound.

        * noise: B is evaluated at the measured state, within eps of the true one, so
          the condition is tightened by k_b eps ||grad B_i|| (B_i(x_true) <= B_i(x_meas) +
          eps ||grad B_i||);
        * inter-sample: B_i(x_k+1) <= B_i(x_k) + grad B_i^T dx + L_dB ||dx||^2 / 2, so a
          nonlinear B needs L_dB ||dx||^2 / (2 h) more, with ||dx|| estimated by the last
          increment ``last_step`` (of an interval of ``h_prev``) scaled to this step, plus
          the noise on it; 0 for a linear B (barrier_curvature = 0), where the Euler step
          is exact.
        """
        cfg = self.config
        eps = cfg.noise_bound
        extra_grad = cfg.k_b * eps
        curvature = 0.0
        if cfg.barrier_curvature > 0.0 and last_step is not None:
            step = (last_step + 2.0 * eps) * (h / h_prev)
            curvature = 0.5 * cfg.barrier_curvature * step * step / h
        if extra_grad == 0.0 and curvature == 0.0:
            return chi_values
        return [c + extra_grad * nrm + curvature for c, nrm in zip(chi_values, norms)]

    def _jacobian_terms(self, jac: np.ndarray, g, mode: Mode) -> tuple:
        """(row norms |grad B_i| as a list, A_bar = J g, A_bar constant?) for this Jacobian.

        Kept while J's bytes (and g = I) do not change: a description with a constant
        Jacobian pays for them once. The norms are numpy's sqrt(einsum('ij,ij->i')):
        for n <= 2 that sum is the plain sum of squares (checked bit for bit); beyond it
        numpy's einsum is called.
        """
        key = jac.tobytes() if (type(jac) is np.ndarray and jac.dtype == np.float64
                                and jac.shape == (self.barrier.r, self.n)) else None
        cache = self._jac_cache
        if key is not None and cache is not None and cache[0] == key:
            norms, a_bar_identity = cache[1], cache[2]
        else:
            if mode is Mode.MODEL:
                norms = None
            elif self.n <= 2 and key is not None:
                norms = [math.sqrt(sum([v * v for v in row])) for row in jac.tolist()]
            else:
                norms = np.sqrt(np.einsum("ij,ij->i", jac, jac)).tolist()
            a_bar_identity = None
            if g is None:
                a_bar_identity = jac @ self._g_identity
                a_bar_identity.setflags(write=False)
            self._jac_cache = (key, norms, a_bar_identity) if key is not None else None
        if g is None:
            return norms, a_bar_identity, key is not None
        return norms, jac @ g, False

    # --- state ----------------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything the following steps depend on, as JSON (lists, floats, bools, None).

        Returns
        -------
        dict
            ``version``; ``config``: every gain (tunable ones may have changed since the
            filter was built); ``observer``: :meth:`RiseObserver.get_state`; ``qp``:
            :meth:`SafetyQP.get_state` (held input, warm start, rho); ``t0``: time of the
            first step; ``t_next``, ``h_prev``: where and with which h the last step ended.
        """
        cfg = self.config
        config = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
        config["mode"], config["bound_form"] = cfg.mode.value, cfg.bound_form.value
        config["observer_integrator"] = cfg.observer_integrator.value
        return {"version": STATE_VERSION, "config": config, "observer": self.observer.get_state(),
                "qp": self.qp.get_state(), "t0": self._t0, "t_next": self._t_next, "h_prev": self._h_prev,
                "meter": self.meter.get_state(), "u_prev": list(self._u_prev), "d_residual": self.d_residual,
                "monitor": self.monitor.get_state()}

    def set_state(self, state: dict) -> None:
        """Restore a state produced by :meth:`get_state` of a filter with the same fixed gains.

        Raises
        ------
        ValueError
            Another layout version, or a state whose fixed gains (mode, alpha, ...)
            differ from this filter's (the message names the first one).
        """
        version = state.get("version")
        if version != STATE_VERSION:
            raise ValueError(f"filter state: got version {version!r}, expected {STATE_VERSION}")
        mine = self.get_state()["config"]
        saved = state["config"]
        for key, value in mine.items():
            if key not in TUNABLE and saved.get(key) != value:
                raise ValueError(f"filter state: got {key} = {saved.get(key)!r}, expected {value!r} (a state saved "
                                 "by a filter with other fixed gains)")
        self.set_gains(**{key: saved[key] for key in TUNABLE})
        self.observer.set_state(state["observer"])
        self.qp.set_state(state["qp"])
        self._t0 = state["t0"]
        self._t_next = state["t_next"]
        self._h_prev = state["h_prev"]
        self.meter.set_state(state["meter"])
        self._u_prev = [float(v) for v in state["u_prev"]]
        self.d_residual = float(state["d_residual"])
        self.monitor.set_state(state["monitor"])
