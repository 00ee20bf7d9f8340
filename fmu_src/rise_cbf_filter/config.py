"""Validated configuration of the safety filter (gains, bounds, mode).

Validated when it is built: every violation names the parameter, the value it got and
the range it expects, so an FMU can forward the message to its FMI log unchanged.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import field, make_dataclass

from .choices import BoundForm, Mode, ObserverIntegrator
from .qp import daqp_available
from .variables import CONFIG_FIELDS, TUNABLE, VARIABLES


class ConfigError(ValueError):
    """A configuration value outside its allowed range.

    Attributes
    ----------
    parameter : str
        Name of the offending parameter (as the FMU exposes it).
    value : object
        The value that was given.
    expected : str
        The allowed range, in words.
    """

    def __init__(self, parameter: str, value, expected: str):
        self.parameter = parameter
        self.value = value
        self.expected = expected
        super().__init__(f"parameter '{parameter}': got {value!r}, expected {expected}")


#: Largest ``sampled_window`` (each step costs O(W)).
MAX_WINDOW = int(VARIABLES["sampled_window"].range.upper)

#: Input delays (in samples) the filter can account for: 0 (Gauss-Seidel coupling, the
#: input computed at t_k acts over [t_k, t_k+1)) and 1 (Jacobi coupling: it acts one
#: sample later, over [t_k+1, t_k+2)).
INPUT_DELAYS = tuple(range(int(VARIABLES["input_delay"].range.lower), int(VARIABLES["input_delay"].range.upper) + 1))


def _integer(value):
    """``value`` as an int if it is an integer (an integral float too), else None."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        return None
    return int(value)


def validated_value(entry, value):
    """A configuration field's value, checked against its table entry and normalized (a
    float, an int, an Enum member or a str), except the finiteness of reals, which
    :class:`FilterConfig` checks for all of them first.

    Raises
    ------
    ConfigError
        Naming the field, the value and :meth:`ControllerVariable.expected`.
    """
    if entry.choices:
        if not isinstance(value, str) or value not in entry.choices:
            raise ConfigError(entry.name, value, entry.expected())
        return entry.choice_type(value) if entry.choice_type is not None else str(value)
    if entry.kind == "integer":
        number = _integer(value)
        if number is None or not entry.range.contains(number):
            raise ConfigError(entry.name, value, entry.expected())
        return number
    if entry.range is not None and not entry.range.contains(value):
        raise ConfigError(entry.name, value, entry.expected())
    return value


class _Checks:
    """The validation and the derived rate of :class:`FilterConfig` (its fields come from the table)."""

    def __post_init__(self):
        # the order of the checks (and so which of several bad values is reported): every
        # real field finite, then the choices, then the ranges, in the fields' order
        for entry in CONFIG_FIELDS:
            if entry.kind == "real":
                value = getattr(self, entry.name)
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                    raise ConfigError(entry.name, value, "a finite real number")
                object.__setattr__(self, entry.name, float(value))
        for checks_choices in (True, False):
            for entry in CONFIG_FIELDS:
                if bool(entry.choices) == checks_choices:
                    object.__setattr__(self, entry.name, validated_value(entry, getattr(self, entry.name)))
        if self.qp_solver == "daqp" and not daqp_available():
            raise ConfigError("qp_solver", self.qp_solver, "'auto' or 'osqp' (the DAQP package is not installed "
                                                           "here: pip install daqp==0.11.0)")

    @property
    def rate(self) -> float:
        """lambda = min(alpha - 1, k_d) / 2, eq. (8)."""
        return min(self.alpha - 1.0, self.k_d) / 2.0


def _field(entry) -> tuple:
    default = entry.default if entry.choice_type is None else entry.choice_type(entry.default)
    kind = entry.choice_type or {"real": float, "integer": int, "string": str}[entry.kind]
    return entry.name, kind, field(default=default)


_DOC = """Gains and bounds of the RISE observer and CBF-QP, with the paper's values.

    Parameters
    ----------
    alpha : float
        Observer gain in (5); > 1 so that lambda in (8) is positive.
    k_d : float
        Observer gain in (6); > 0.
    beta : float
        RISE gain in (6); >= 0 (condition (7) is checked separately, it needs c1, c2).
    d_bar : float
        Bound on ||d(x)|| over the safe set (Assumption 3); >= 0.
    d_ub_floor : float
        Floor of the Sec. V bound form, >= 0 (0.01 in the paper).
    k_b : float
        gamma(x) = k_b B(x); > 0.
    mode : Mode or str
        'rise', 'robust' or 'model'.
    bound_form : BoundForm or str
        'floored' (Sec. V) or 'theorem' (Sec. III-B).
    residual_tol : float
        Largest constraint violation accepted from the QP solver; in (0, 1e-6].
    qp_max_iter : int
        OSQP iteration budget of one solve, >= 1 (the slack-relaxed QP of a failed
        step gets 5 times it). A budget too small to converge makes steps
        ``INACCURATE`` or ``FAILED``, never silently optimal.
    lipschitz_d : float
        L_d >= 0, a declared Lipschitz bound of d on S (||d(x) - d(y)|| <= L_d ||x - y||);
        used by the 'sampled' bound form only.
    noise_bound : float
        epsilon >= 0, a bound on ||x_measured - x_true||; used by the 'sampled' form.
    barrier_curvature : float
        L_dB >= 0, a Lipschitz bound of every grad B_i on S (0 for a B linear in x, as the
        paper's square); the 'sampled' form's inter-sample margin.
    input_delay : int
        Samples between computing u and its application at the plant: 0 (Gauss-Seidel
        coupling) or 1 (Jacobi coupling, libcosim). With 1 the observer integrates the
        input that was applied and the 'sampled' form imposes the constraint where the
        input will act (a one-step prediction).
    observer_integrator : ObserverIntegrator or str
        'euler' (the paper's; steps beyond its stability limit are refused) or 'matched'.
    monitor_floor : float
        >= 0, the floor of the online monitor's envelope of ||x_tilde|| (Remark 6): the
        monitor trips when ||x_tilde(t)|| > max(d_bar exp(-lambda t), monitor_floor).
    monitor_hold : float
        >= 0, seconds: after a trip the bound falls back to d_bar (chi = d_bar ||grad B||,
        Assumption 3 alone) for this long; 0 = no fallback (the monitor only reports).
    sampled_window : int
        W in 1 .. MAX_WINDOW, the intervals the 'sampled' form averages its measured
        disturbance over (1: the last interval; more divides the noise term 2 eps / h by W).
    qp_solver : str
        Which solver decides the QP (14): 'osqp' (ADMM at eps 1e-10, the recorded
        results' solver), 'daqp' (the exact dense active-set solver DAQP; an error here when
        it is not installed) or 'auto' (default: OSQP for m < AUTO_DAQP_MIN_M = 3 inputs,
        which keeps every recorded result bit for bit, DAQP from m = 3 on when it is
        installed; docs/qp_scaling.md). Either way the other solver and the slack-relaxed
        QP are the fallbacks (rise_cbf.rise_cbf_filter.qp).

    Notes
    -----
    The fields, their defaults and their ranges are the configuration entries of
    :data:`rise_cbf.rise_cbf_filter.variables.CONTROLLER_VARIABLES` (the class is made from them).
    :data:`TUNABLE` lists the gains a running filter may change
    (:meth:`rise_cbf.rise_cbf_filter.safety_filter.SafetyFilter.set_gains`); the others fix the
    observer's dynamics (alpha, k_d set lambda and so the envelope d_UB(t)), the QP's
    structure or its solver, and are fixed once the filter is built.
"""

#: The configuration: one frozen field per configuration entry of the table, in its order,
#: with its default.
FilterConfig = make_dataclass("FilterConfig", [_field(e) for e in CONFIG_FIELDS], bases=(_Checks,), frozen=True,
                              namespace={"__module__": __name__, "__doc__": _DOC})


__all__ = ["ConfigError", "FilterConfig", "Mode", "BoundForm", "ObserverIntegrator", "TUNABLE", "MAX_WINDOW",
           "INPUT_DELAYS", "validated_value"]
