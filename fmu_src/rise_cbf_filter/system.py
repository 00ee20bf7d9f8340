"""A user's system, described once: known dynamics, barrier, input limits, gains.

A description is a Python module (a file) defining ``describe(resources)`` that returns
a :class:`SystemDescription` (``resources``: the folder holding the file and the
``data_files`` it names). ``rise-cbf build --system FILE`` bundles that file and its data
files inside a controller FMU whose variables are named from it; the FMU calls
``describe`` once, when it is instantiated. Every callback takes ``(t, x, params)``;
``params`` is the dict of the description's named parameters, with the values the user
set when the FMU leaves initialization.

The description is validated when it is built (:func:`validate_description`): shapes,
signs, gains, finiteness of B and its Jacobian on samples of the safe set, the
Jacobian against central finite differences, and the feasibility condition of
Remark 7 (K_UB(x) nonempty), each with a "got ..., expected ..." message that names
the problem and, where it applies, the worst sampled point.
"""
from __future__ import annotations

import hashlib
import importlib.util
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np
from rise_cbf.fmi_units import UnitError, check_annotations

from .barrier import Barrier
from .config import ConfigError, FilterConfig
from .feasibility import MARGIN_CAP, Remark7Margin, SearchSettings, search_worst_margin  # noqa: F401
from .input_constraints import InputConstraints
from .safety_filter import SafetyFilter


class DescriptionError(ValueError):
    """A system description that cannot work, with what was got and what was expected."""


#: Relative step of the central finite differences used to check (and, for
#: ``jacobian="finite-difference"``, compute) the barrier Jacobian.
FD_STEP = 1e-6

#: How ``units`` names a barrier component: ``B[1]``, ``B[2]``, ... (the FMU's outputs).
BARRIER_UNIT_KEY = re.compile(r"B\[(\d+)\]")


@dataclass
class SystemDescription:
    """Everything the safety filter needs to know about one system.

    Parameters
    ----------
    name : str
        Identifier; the controller FMU is called ``<name>Controller``.
    n, m : int
        State and input dimensions.
    barrier : callable
        ``barrier(t, x, params) -> (r,)``, B(x); S = {x : B(x) <= 0}.
    barrier_jacobian : callable or str
        ``(t, x, params) -> (r, n)`` (row i is grad B_i^T), or ``"complex-step"``
        (automatic: Im(B(x + i h e_j)) / h with h = 1e-30, exact to rounding for B made of
        analytic numpy functions; it needs B to accept complex x) or
        ``"finite-difference"`` (central differences, step 1e-6 max(1, |x_j|)).
    config : FilterConfig
        Gains, d_bar, k_b, mode, bound form.
    drift : callable, optional
        ``f(t, x, params) -> (n,)``, the known drift; None means 0.
    input_gain : callable, optional
        ``g(t, x, params) -> (n, m)``; None means the identity (n == m).
    secondary_model : callable, optional
        ``f_hat(t, x, params) -> (n,)`` added to the drift (e.g. a trained network).
    input_lower, input_upper : sequence of float, optional
        Box bounds on u (+-inf where unbounded).
    input_rows : callable, optional
        ``(t, x, params) -> (A_u (k, m), b_u (k,))``: general rows A_u u <= b_u.
    nominal : callable, optional
        ``(t, x, params) -> (m,)``: a built-in nominal law. None means the FMU has a
        ``u_nom`` input instead.
    params : dict
        Named parameters (float, int, bool or str defaults) the FMU exposes.
    check_params : callable, optional
        ``check_params(params)`` raising :class:`~rise_cbf.rise_cbf_filter.config.ConfigError`
        for a value out of range; called whenever the filter is built.
    sample_lower, sample_upper : sequence of float
        A box containing S; the safe set is sampled from it (rejecting B > 0).
    state_names, input_names, barrier_names : sequence of str, optional
        Names; FMI structured names ``x[1]``.. by default.
    data_files : sequence of str
        Files beside the description to bundle in the FMU (``resources`` in ``describe``).
    description : str
    units : dict, optional
        ``{name: unit}`` in FMI's syntax (``"m/s2"``, ``"N.m"``; see :mod:`fmi_units`) for
        state names, input names, float parameters and barrier components ``B[i]``
        (1-based). Names left out have no unit (dimensionless or unknown). The controller
        FMU's model description carries them and the derived units (``x_hat`` as x,
        ``d_hat`` and ``f_hat`` as x per second, the gains alpha, k_d and k_b in 1/s, and,
        where every state has the same unit, beta, d_bar and d_UB); see
        :func:`rise_cbf.harness.build.model_annotations.controller_annotations`.
    ranges : dict, optional
        ``{parameter name: range}`` of numeric parameters, a :class:`rise_cbf.fmi_units.Interval`
        or its text (``"> 0"``, ``">= 0 and <= 1"``); :meth:`bound_params` refuses a
        value outside it and the FMU's model description states it.
    time_varying_barrier : bool
        True when B depends on t (a barrier that moves): the filter then adds dB/dt to
        the CBF condition, dB/dt + grad B (f + g u) + chi <= -gamma. False (default):
        :func:`validate_description` checks that B does not change with t.
    barrier_time_derivative : callable, optional
        ``(t, x, params) -> (r,)``, dB/dt of a time-varying barrier; None: central
        differences in t.
    """

    name: str
    n: int
    m: int
    barrier: Callable
    config: FilterConfig
    sample_lower: Sequence[float]
    sample_upper: Sequence[float]
    barrier_jacobian: object = "complex-step"
    drift: Optional[Callable] = None
    input_gain: Optional[Callable] = None
    secondary_model: Optional[Callable] = None
    input_lower: Optional[Sequence[float]] = None
    input_upper: Optional[Sequence[float]] = None
    input_rows: Optional[Callable] = None
    nominal: Optional[Callable] = None
    params: dict = field(default_factory=dict)
    check_params: Optional[Callable] = None
    state_names: Optional[Sequence[str]] = None
    input_names: Optional[Sequence[str]] = None
    barrier_names: Optional[Sequence[str]] = None
    data_files: Sequence[str] = ()
    description: str = ""
    units: dict = field(default_factory=dict)
    ranges: dict = field(default_factory=dict)
    time_varying_barrier: bool = False
    barrier_time_derivative: Optional[Callable] = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise DescriptionError(f"name: got {self.name!r}, expected a Python identifier (letters, digits, _)")
        for key in ("n", "m"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise DescriptionError(f"{key}: got {v!r}, expected an integer >= 1")
        if not isinstance(self.config, FilterConfig):
            raise DescriptionError(f"config: got {type(self.config).__name__}, expected a FilterConfig")
        if self.input_gain is None and self.n != self.m:
            raise DescriptionError(f"input_gain: got None with n = {self.n}, m = {self.m}, expected g(t, x, params) "
                                   "(None means g = I, which needs n == m)")
        if not isinstance(self.time_varying_barrier, bool):
            raise DescriptionError(f"time_varying_barrier: got {self.time_varying_barrier!r}, expected True or False")
        if self.barrier_time_derivative is not None and not (callable(self.barrier_time_derivative)
                                                            and self.time_varying_barrier):
            raise DescriptionError(f"barrier_time_derivative: got {self.barrier_time_derivative!r}, expected a "
                                   "callable (t, x, params) -> (r,), given with time_varying_barrier=True")
        if isinstance(self.barrier_jacobian, str) and self.barrier_jacobian not in ("complex-step", "finite-difference"):
            raise DescriptionError(f"barrier_jacobian: got {self.barrier_jacobian!r}, expected a callable, "
                                   "'complex-step' or 'finite-difference'")
        self.sample_lower = self._vector("sample_lower", self.sample_lower, self.n, finite=True)
        self.sample_upper = self._vector("sample_upper", self.sample_upper, self.n, finite=True)
        if np.any(self.sample_lower >= self.sample_upper):
            i = int(np.argmax(self.sample_lower >= self.sample_upper))
            raise DescriptionError(f"sample box, component {i + 1}: got lower {self.sample_lower[i]} >= upper "
                                   f"{self.sample_upper[i]}, expected lower < upper")
        inf = np.full(self.m, np.inf)
        self.input_lower = -inf if self.input_lower is None else self._vector("input_lower", self.input_lower, self.m)
        self.input_upper = inf if self.input_upper is None else self._vector("input_upper", self.input_upper, self.m)
        if np.any(np.isnan(self.input_lower)) or np.any(np.isnan(self.input_upper)):
            raise DescriptionError("input_lower, input_upper: got NaN, expected numbers or +-inf")
        if np.any(self.input_lower > self.input_upper):
            i = int(np.argmax(self.input_lower > self.input_upper))
            raise DescriptionError(f"input bounds of u[{i + 1}]: got lower {self.input_lower[i]} > upper "
                                   f"{self.input_upper[i]}, expected lower <= upper")
        if not isinstance(self.params, dict):
            raise DescriptionError(f"params: got {type(self.params).__name__}, expected a dict")
        for key, value in self.params.items():
            if not (isinstance(key, str) and key.isidentifier()):
                raise DescriptionError(f"params: got name {key!r}, expected an identifier")
            if not isinstance(value, (bool, int, float, str)):
                raise DescriptionError(f"params['{key}']: got {type(value).__name__}, expected float, int, bool or str")
        self.state_names = self._names("state_names", self.state_names, "x", self.n)
        self.input_names = self._names("input_names", self.input_names, "u", self.m)
        self._check_units_and_ranges()
        self.r = None  # known after the first barrier evaluation (validate / build)

    def _check_units_and_ranges(self):
        if not hasattr(self.units, "items"):
            raise DescriptionError(f"units: got {type(self.units).__name__}, expected a dict name -> unit")
        real_params = {k for k, v in self.params.items() if isinstance(v, float)}
        numeric = {k: v for k, v in self.params.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
        barrier_keys = {k for k in self.units if BARRIER_UNIT_KEY.fullmatch(str(k)) and int(k[2:-1]) >= 1}
        for key in self.units:
            if key in self.params and key not in real_params:
                raise DescriptionError(f"units['{key}']: got a unit for the {type(self.params[key]).__name__} "
                                       f"parameter {key!r}, expected units only on float parameters")
        names = set(self.state_names) | set(self.input_names) | real_params | barrier_keys
        try:
            self.units, self.ranges = check_annotations(self.units, self.ranges, names, numeric,
                                                        f"SystemDescription {self.name!r}")
        except UnitError as err:
            raise DescriptionError(str(err)) from None

    @staticmethod
    def _vector(name, value, size, finite=False):
        v = np.asarray(value, dtype=float).ravel()
        if v.shape != (size,):
            raise DescriptionError(f"{name}: got shape {np.shape(value)}, expected ({size},)")
        if finite and not np.all(np.isfinite(v)):
            raise DescriptionError(f"{name}: got {v.tolist()}, expected finite values")
        return v

    @staticmethod
    def _names(key, names, prefix, size):
        names = list(names) if names is not None else [f"{prefix}[{i + 1}]" for i in range(size)]
        if len(names) != size or len(set(names)) != size or not all(isinstance(s, str) and s for s in names):
            raise DescriptionError(f"{key}: got {names!r}, expected {size} distinct non-empty strings")
        return names

    # --- the callbacks, bound to parameter values -------------------------------------
    def barrier_value(self, x: np.ndarray, params: dict, t: float = 0.0) -> np.ndarray:
        return np.asarray(self.barrier(t, x, params), dtype=float).ravel()

    def jacobian(self, x: np.ndarray, params: dict, t: float = 0.0) -> np.ndarray:
        """J_B(x), shape (r, n), by the description's method."""
        method = self.barrier_jacobian
        if callable(method):
            return np.atleast_2d(np.asarray(method(t, x, params), dtype=float))
        if method == "complex-step":
            return complex_step_jacobian(lambda z: self.barrier(t, z, params), x)
        return central_difference_jacobian(lambda z: self.barrier_value(z, params, t), x)

    def time_derivative(self, x: np.ndarray, params: dict, t: float = 0.0) -> np.ndarray:
        """dB/dt(t, x), shape (r,): the description's ``barrier_time_derivative``, or central
        differences in t (step 1e-6 max(1, |t|)) when it gives none."""
        method = self.barrier_time_derivative
        if callable(method):
            return np.asarray(method(t, x, params), dtype=float).ravel()
        dt = FD_STEP * max(1.0, abs(t))
        return (self.barrier_value(x, params, t + dt) - self.barrier_value(x, params, t - dt)) / (2.0 * dt)

    def known_drift(self, t: float, x: np.ndarray, params: dict) -> np.ndarray:
        f = np.zeros(self.n) if self.drift is None else np.asarray(self.drift(t, x, params), dtype=float)
        if self.secondary_model is not None:
            f = f + np.asarray(self.secondary_model(t, x, params), dtype=float)
        return f

    def gain(self, t: float, x: np.ndarray, params: dict) -> np.ndarray:
        if self.input_gain is None:
            return np.eye(self.n)
        return np.atleast_2d(np.asarray(self.input_gain(t, x, params), dtype=float))

    def build_filter(self, params: Optional[dict] = None, config: Optional[FilterConfig] = None) -> SafetyFilter:
        """The safety filter of this system, with ``params`` (defaults where missing)
        and ``config`` (the description's when None)."""
        p = self.bound_params(params)
        r = len(self.barrier_value(self.sample_center, p))
        value, jacobian, known_drift = self._bound_callbacks(p)
        time_derivative = (lambda t, x: self.time_derivative(x, p, t)) if self.time_varying_barrier else None
        barrier = Barrier(self.n, r, value, jacobian, names=self.barrier_names, time_derivative=time_derivative)
        constraints = _DescribedInputConstraints(self, p) if self.has_input_constraints else None
        return SafetyFilter(config or self.config, barrier, self.m, known_drift=known_drift,
                            input_gain=(lambda t, x: self.gain(t, x, p)) if self.input_gain is not None else None,
                            input_constraints=constraints)

    def _bound_callbacks(self, p: dict) -> tuple:
        """(B(x), J_B(x), f(t, x) or None) with the parameters bound, for the filter's step.

        The same values as :meth:`barrier_value`, :meth:`jacobian` and
        :meth:`known_drift` (the same calls and numpy operations), with fewer Python
        levels in between: a 1-D B is not raveled again, a 2-D Jacobian not wrapped.
        """
        barrier = self.barrier

        def value(t, x):
            b = np.asarray(barrier(t, x, p), dtype=float)
            return b if b.ndim == 1 else b.ravel()

        method = self.barrier_jacobian
        if callable(method):
            def jacobian(t, x):
                j = np.asarray(method(t, x, p), dtype=float)
                return j if j.ndim == 2 else np.atleast_2d(j)
        else:
            def jacobian(t, x):
                return self.jacobian(x, p, t)

        drift, secondary = self.drift, self.secondary_model
        if drift is None and secondary is None:
            known_drift = None
        elif drift is None:
            zeros = np.zeros(self.n)  # never written: f = 0 + f_hat, as known_drift adds it

            def known_drift(t, x):
                return zeros + np.asarray(secondary(t, x, p), dtype=float)
        else:
            def known_drift(t, x):
                return self.known_drift(t, x, p)
        return value, jacobian, known_drift

    def bound_params(self, params: Optional[dict] = None) -> dict:
        """The defaults overridden by ``params``; unknown names are an error."""
        p = dict(self.params)
        for key, value in (params or {}).items():
            if key not in p:
                raise DescriptionError(f"parameter '{key}': got an unknown name, expected one of {sorted(p)}")
            p[key] = value
        for key, interval in self.ranges.items():
            if not interval.contains(p[key]):
                raise ConfigError(key, p[key], f"a number {interval.text()}")
        if self.check_params is not None:
            self.check_params(p)
        return p

    @property
    def sample_center(self) -> np.ndarray:
        return 0.5 * (self.sample_lower + self.sample_upper)

    @property
    def has_input_constraints(self) -> bool:
        return self.input_rows is not None or bool(np.any(np.isfinite(self.input_lower))
                                                   or np.any(np.isfinite(self.input_upper)))


class _DescribedInputConstraints(InputConstraints):
    """The description's box and rows, with its parameters bound."""

    def __init__(self, system: SystemDescription, params: dict):
        super().__init__(system.m)
        self.system, self.params = system, params
        self._k = 0
        if system.input_rows is not None:
            a_u, b_u = system.input_rows(0.0, system.sample_center, params)
            self._k = np.atleast_2d(a_u).shape[0]

    @property
    def n_rows(self):
        return self._k

    def rows(self, x, t=0.0):
        if self.system.input_rows is None:
            return np.zeros((0, self.m)), np.zeros(0)
        a_u, b_u = self.system.input_rows(t, x, self.params)
        return np.atleast_2d(np.asarray(a_u, dtype=float)), np.asarray(b_u, dtype=float).ravel()

    def box(self, x, t=0.0):
        return self.system.input_lower, self.system.input_upper


def complex_step_jacobian(fun: Callable, x: np.ndarray, h: float = 1e-30) -> np.ndarray:
    """J = Im(fun(x + i h e_j)) / h for each j: no subtractive cancellation."""
    x = np.asarray(x, dtype=float)
    cols = []
    for j in range(x.size):
        z = x.astype(complex)
        z[j] += 1j * h
        cols.append(np.imag(np.asarray(fun(z), dtype=complex).ravel()) / h)
    return np.stack(cols, axis=1)


def central_difference_jacobian(fun: Callable, x: np.ndarray, rel_step: float = FD_STEP) -> np.ndarray:
    """Central differences with step rel_step * max(1, |x_j|)."""
    x = np.asarray(x, dtype=float)
    cols = []
    for j in range(x.size):
        h = rel_step * max(1.0, abs(x[j]))
        e = np.zeros_like(x)
        e[j] = h
        cols.append((np.asarray(fun(x + e), dtype=float) - np.asarray(fun(x - e), dtype=float)) / (2.0 * h))
    return np.stack(cols, axis=1)


@dataclass
class ValidationReport:
    """What :func:`validate_description` checked and found.

    Attributes
    ----------
    r : int
        Number of barrier components.
    n_samples : int
        Safe-set samples used.
    jacobian_max_error : float
        Largest |J - J_fd| / max(1, |J_fd|) over the samples.
    feasibility_margin : float
        min over the points searched (the samples, the boundary of S, local searches; see
        :func:`rise_cbf.rise_cbf_filter.feasibility.search_worst_margin`) of the largest uniform
        margin s (capped at MARGIN_CAP) with which K_UB(x) is met (s >= 0: feasible; the
        cap means unbounded); see Remark 7.
    worst_point : list of float
        The point attaining it, shape (n,).
    found_by : str
        How the worst point was found, e.g. ``"random sample 17 of 300"`` or ``"local
        search (Nelder-Mead) from boundary point 5 of 192 (B[2] = 0)"``.
    n_feasibility_points : int
        Points at which the Remark 7 margin was evaluated (all stages of the search).
    """

    r: int
    n_samples: int
    jacobian_max_error: float
    feasibility_margin: float
    worst_point: list
    found_by: str = ""
    n_feasibility_points: int = 0


def _fmt(x):
    return "[" + ", ".join(f"{v:.6g}" for v in np.asarray(x).ravel()) + "]"


def sample_safe_set(system: SystemDescription, params: dict, n_samples: int, seed: int = 0) -> np.ndarray:
    """Uniform samples of the sample box with B(x) <= 0, shape (N, n)."""
    rng = np.random.default_rng(seed)
    out = []
    tries = 0
    while len(out) < n_samples and tries < 50:
        tries += 1
        cand = rng.uniform(system.sample_lower, system.sample_upper, size=(n_samples, system.n))
        for x in cand:
            b = system.barrier_value(x, params)
            if not np.all(np.isfinite(b)):
                raise DescriptionError(f"barrier at x = {_fmt(x)}: got {_fmt(b)}, expected finite values")
            if np.all(b <= 0.0):
                out.append(x)
                if len(out) == n_samples:
                    break
    if not out:
        raise DescriptionError(f"safe set: got no sampled point with B(x) <= 0 in the box {_fmt(system.sample_lower)} .. "
                               f"{_fmt(system.sample_upper)}, expected the box to contain S")
    return np.array(out)


def _check_time_dependence(system: SystemDescription, p: dict, x0: np.ndarray) -> None:
    """A barrier that changes with t must say so (time_varying_barrier), or its dB/dt
    would be left out of the CBF condition; a declared one must give a finite dB/dt."""
    rng = np.random.default_rng(1)
    points = [x0] + list(rng.uniform(system.sample_lower, system.sample_upper, size=(4, system.n)))
    if system.time_varying_barrier:
        for x in points:
            for t in (0.0, 1.0):
                db = system.time_derivative(x, p, t)
                if db.shape != (system.r,) or not np.all(np.isfinite(db)):
                    raise DescriptionError(f"barrier time derivative at t = {t:g}, x = {_fmt(x)}: got {_fmt(db)}, "
                                           f"expected {system.r} finite values")
        return
    for x in points:
        b0 = system.barrier_value(x, p, 0.0)
        if not np.all(np.isfinite(b0)):
            continue  # a non-finite B is reported by the sampling of S, with its own message
        for t in (0.5, 1.0, 10.0, 100.0):
            bt = system.barrier_value(x, p, t)
            if not np.array_equal(bt, b0):
                raise DescriptionError(
                    f"barrier at x = {_fmt(x)}: got B(t = {t:g}) = {_fmt(bt)} != B(t = 0) = {_fmt(b0)}, expected "
                    "a barrier that does not depend on t, or time_varying_barrier=True in the description (then "
                    "dB/dt enters the CBF condition)")


def validate_description(system: SystemDescription, params: Optional[dict] = None, n_samples: int = 500,
                         seed: int = 0, jacobian_rtol: float = 1e-5,
                         search: Optional[SearchSettings] = None) -> ValidationReport:
    """Check a description before any simulation; raise DescriptionError naming the problem.

    Checks: shapes of every callback at the sample box's centre; B finite and
    differentiable (the Jacobian finite and equal to central differences to
    ``jacobian_rtol``) on ``n_samples`` points of S; and Remark 7, K_UB(x) =
    {u in Psi(x) : grad B_i^T (f + g u) + d_bar ||grad B_i|| <= -gamma_i(x)} nonempty on S
    (at t = 0), by a linear program that maximises a uniform margin s <= MARGIN_CAP at each
    point of a worst-case search (:func:`rise_cbf.rise_cbf_filter.feasibility.search_worst_margin`:
    the samples, the boundary of S, local searches from the worst points, a refinement;
    ``search`` sets its budget, default :data:`~rise_cbf.rise_cbf_filter.feasibility.DEFAULT_SEARCH`).
    """
    p = system.bound_params(params)
    n, m = system.n, system.m
    x0 = system.sample_center
    b0 = system.barrier_value(x0, p)
    r = b0.shape[0]
    if r < 1:
        raise DescriptionError(f"barrier: got {r} components, expected at least 1")
    system.r = r
    if system.barrier_names is not None and len(system.barrier_names) != r:
        raise DescriptionError(f"barrier_names: got {len(system.barrier_names)} names, expected {r} (one per B_i)")
    for key in system.units:
        match = BARRIER_UNIT_KEY.fullmatch(key)
        if match and key not in system.state_names + system.input_names and int(match.group(1)) > r:
            raise DescriptionError(f"units['{key}']: got barrier component {match.group(1)}, expected 1 .. {r}")
    checks = [("barrier_jacobian", lambda: system.jacobian(x0, p), (r, n)),
              ("drift + secondary_model", lambda: system.known_drift(0.0, x0, p), (n,)),
              ("input_gain", lambda: system.gain(0.0, x0, p), (n, m))]
    if system.nominal is not None:
        checks.append(("nominal", lambda: np.asarray(system.nominal(0.0, x0, p), dtype=float), (m,)))
    for name, thunk, shape in checks:
        try:
            value = np.asarray(thunk())
        except (TypeError, ValueError, ArithmeticError) as err:
            hint = " (complex-step needs a barrier that accepts complex x; pass barrier_jacobian=" \
                   "'finite-difference' or an analytic Jacobian)" if name == "barrier_jacobian" else ""
            raise DescriptionError(f"{name} at x = {_fmt(x0)}: raised {type(err).__name__}: {err}{hint}") from None
        if value.shape != shape:
            raise DescriptionError(f"{name} at x = {_fmt(x0)}: got shape {value.shape}, expected {shape}")
    _check_time_dependence(system, p, x0)
    k = 0
    if system.input_rows is not None:
        a_u, b_u = system.input_rows(0.0, x0, p)
        a_u, b_u = np.atleast_2d(np.asarray(a_u, dtype=float)), np.asarray(b_u, dtype=float).ravel()
        if a_u.shape[1] != m or a_u.shape[0] != b_u.shape[0]:
            raise DescriptionError(f"input_rows at x = {_fmt(x0)}: got A_u {a_u.shape}, b_u {b_u.shape}, "
                                   f"expected (k, {m}) and (k,)")
        k = a_u.shape[0]

    samples = sample_safe_set(system, p, n_samples, seed)
    cfg = system.config
    worst_err = 0.0
    for x in samples:
        jac = system.jacobian(x, p)
        if not np.all(np.isfinite(jac)):
            raise DescriptionError(f"barrier Jacobian at x = {_fmt(x)}: got {jac.tolist()}, expected finite values "
                                   "(B must be differentiable on S)")
        fd = central_difference_jacobian(lambda z: system.barrier_value(z, p), x)
        err = float(np.max(np.abs(jac - fd) / np.maximum(1.0, np.abs(fd))))
        if not err <= jacobian_rtol:
            raise DescriptionError(f"barrier Jacobian at x = {_fmt(x)}: got {jac.tolist()}, expected the central "
                                   f"differences {fd.tolist()} (relative error {err:.3g} > {jacobian_rtol:g})")
        worst_err = max(worst_err, err)

    # Remark 7 at t = 0: the margin LP at every point the worst-case search visits
    def barrier(x):
        b = system.barrier_value(x, p)
        if not np.all(np.isfinite(b)):
            raise DescriptionError(f"barrier at x = {_fmt(x)}: got {_fmt(b)}, expected finite values")
        return b

    def point_data(x):
        jac = system.jacobian(x, p)
        if not np.all(np.isfinite(jac)):
            raise DescriptionError(f"barrier Jacobian at x = {_fmt(x)}: got {jac.tolist()}, expected finite values "
                                   "(B must be differentiable on S)")
        f = system.known_drift(0.0, x, p)
        g = system.gain(0.0, x, p)
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(g))):
            raise DescriptionError(f"drift or input_gain at x = {_fmt(x)}: got non-finite values, expected finite")
        rows = system.input_rows(0.0, x, p) if k else None
        b_dot = system.time_derivative(x, p, 0.0) if system.time_varying_barrier else None
        return jac, barrier(x), f, g, rows, b_dot

    margin = Remark7Margin(point_data, cfg.k_b, cfg.d_bar, system.input_lower, system.input_upper)
    found = search_worst_margin(margin, barrier, system.sample_lower, system.sample_upper, samples,
                                settings=search if search is not None else SearchSettings(), seed=seed,
                                screen=margin.upper_bound, state_names=system.state_names)
    if found.margin < 0.0:
        raise DescriptionError(
            f"Remark 7 feasibility: K_UB(x) is empty at x = {_fmt(found.point)} (best uniform margin "
            f"{found.margin:.4g}, found by {found.found_by}; {found.n_evaluated} points searched), expected a u in "
            f"Psi(x) with grad B_i^T (f + g u) + d_bar ||grad B_i|| <= -k_b B_i(x) for every i at every point of S: "
            f"raise the input limits or k_b, or lower d_bar")
    return ValidationReport(r=r, n_samples=len(samples), jacobian_max_error=worst_err,
                            feasibility_margin=float(found.margin), worst_point=[float(v) for v in found.point],
                            found_by=found.found_by, n_feasibility_points=found.n_evaluated)


def load_description(path, resources=None) -> SystemDescription:
    """Import a description file and call its ``describe(resources)``.

    Parameters
    ----------
    path : str or Path
        The ``.py`` file.
    resources : Path, optional
        Folder handed to ``describe`` (where its ``data_files`` are); default: the
        file's folder.
    """
    path = Path(path).resolve()
    if not path.is_file():
        raise DescriptionError(f"description file: got {str(path)!r}, expected an existing .py file")
    # a unique module name per file: several FMUs may load different descriptions in one process
    name = "rise_cbf_description_" + hashlib.sha1(str(path).encode()).hexdigest()[:12]
    # inside an FMU this module is loaded by the build's private importer (fmi_namespace):
    # the description is loaded by it too, so that its imports of this package are the FMU's own
    loader = type(__loader__)(name, str(path)) if getattr(__loader__, "private_namespace", None) else None
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    describe = getattr(module, "describe", None)
    if not callable(describe):
        raise DescriptionError(f"description file {path.name}: got no function describe(resources), expected one "
                               "returning a SystemDescription")
    system = describe(Path(resources) if resources is not None else path.parent)
    if not isinstance(system, SystemDescription):
        raise DescriptionError(f"describe() in {path.name}: got {type(system).__name__}, expected a SystemDescription")
    return system
