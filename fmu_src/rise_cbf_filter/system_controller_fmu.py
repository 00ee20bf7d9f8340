"""Controller FMU (FMI 2 co-simulation, pythonfmu) for any system description.

A thin facade over :class:`rise_cbf_filter.safety_filter.SafetyFilter`. The FMU carries
the ``rise_cbf_filter`` package and the user's description as
``resources/system_description.py`` (plus its data files); ``rise-cbf build --system``
generates a one-line subclass ``<name>Controller`` of :class:`SystemControllerSlave`.

Variables are named from the description: inputs are the state names (``x[1]`` ...)
and, unless the description has a built-in nominal law, the nominal inputs
(``u_nom[1]`` ...); outputs are the input names (``u[1]`` ...) and the diagnostics
``x_hat[i]``, ``d_hat[i]``, ``f_hat[i]``, ``B[i]``, ``d_ub``, ``du_norm``,
``x_tilde_norm``, ``qp_residual``, ``slack``, ``qp_status``, ``n_active``. Parameters are
the gains (``alpha``, ``k_d``, ``beta``, ``d_bar``, ``d_ub_floor``, ``k_b``, ``mode``,
``bound_form``, start values from the description) and the description's own
``params``.

Timing semantics: at ``doStep(t, h)`` the filter reads the inputs x(t), u_nom(t) set
before the call, computes the safe input u(t) and holds it over [t, t + h); the
observer then advances to t + h. Call it before the plant within a step (Gauss-Seidel).

Failures: a NaN or infinite input makes ``doStep`` fail with an fmi2Error-status log
message naming the input (pythonfmu 0.7 returns fmi2Discard from a failed ``doStep``,
its only non-fatal failure status). An infeasible or inaccurate QP is solved again with
slack (``qp_status`` 2 or 3, ``slack`` > 0, a warning logged with t, x, u_nom, B, u);
if that fails too the previous u is held, ``qp_status`` is 4 and ``doStep`` fails.
Invalid parameters fail ``fmi2ExitInitializationMode`` with a message naming the
parameter, the value and the allowed range.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real, String

from rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf_filter.qp import QPStatus
from rise_cbf_filter.safety_filter import NonFiniteInputError
from rise_cbf_filter.system import DescriptionError, load_description

DESCRIPTION_FILE = "system_description.py"

#: pythonfmu 0.7's C++ loader drops one reference to the slave module's globals dict and
#: to every value in it on each instantiation (measured with sys.getrefcount). A module
#: whose dict or values reach zero is freed while sys.modules still holds it: the next
#: instance then fails ("module has no attribute ...") or a later GC crashes. Holding
#: one extra reference to each, at import and again at every instantiation, keeps the
#: counts from falling; the cost is one small tuple per instance.
_MODULE_REFS = []


def hold_module_refs(module_globals: dict) -> None:
    """Compensate pythonfmu's lost references for the next instantiation (see above)."""
    _MODULE_REFS.append((module_globals, tuple(module_globals.values())))

#: How many QP events are logged one by one before only every EVENT_LOG_EVERY-th is.
EVENT_LOG_FIRST = 10
EVENT_LOG_EVERY = 1000

GAINS = (
    ("alpha", "observer gain alpha of (5), > 1"),
    ("k_d", "observer gain k_d of (6), > 0"),
    ("beta", "RISE gain beta of (6), >= 0; condition (7) needs beta > c1 + c2/max(1, alpha - k_d)"),
    ("d_bar", "bound of ||d(x)|| on the safe set (Assumption 3), >= 0"),
    ("d_ub_floor", "floor of d_UB(t) = max(d_bar exp(-lambda t), floor), >= 0"),
    ("k_b", "gamma(x) = k_b B(x), > 0"),
)


def nominal_name(input_name: str) -> str:
    """``u[1]`` -> ``u_nom[1]``; ``accel`` -> ``accel_nom``."""
    m = re.fullmatch(r"(.*)\[(\d+)\]", input_name)
    return f"{m.group(1)}_nom[{m.group(2)}]" if m else f"{input_name}_nom"


class SystemControllerSlave(Fmi2Slave):
    """Adaptive CBF safety filter with a RISE disturbance observer, for a described system."""

    author = "rise-cbf-fmu"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        hold_module_refs(vars(sys.modules[type(self).__module__]))
        self._resources = Path(self.resources) if self.resources else Path(__file__).parent
        self._system = load_description(self._resources / DESCRIPTION_FILE, self._resources)
        sys_ = self._system
        self.description = sys_.description or f"RISE + CBF-QP safety filter for {sys_.name}"
        n, m = sys_.n, sys_.m
        r = len(sys_.barrier_value(sys_.sample_center, sys_.params))
        self._n, self._m, self._r = n, m, r
        cfg = sys_.config
        for name, _ in GAINS:
            setattr(self, name, getattr(cfg, name))
        self.mode, self.bound_form = cfg.mode.value, cfg.bound_form.value
        self._params = dict(sys_.params)
        self._x, self._u_nom, self._u = np.zeros(n), np.zeros(m), np.zeros(m)
        self._x_hat, self._d_hat, self._f_hat, self._b = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(r)
        self.d_ub = self.du_norm = self.x_tilde_norm = self.qp_residual = self.slack = 0.0
        self.qp_status, self.n_active = int(QPStatus.OPTIMAL), 0
        self._filter = None
        self._events = 0

        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        for name, desc in GAINS:
            self.register_variable(Real(name, description=desc, **par))
        self.register_variable(String("mode", description="'rise' (observer bound), 'robust' (d_bar bound), "
                                                           "'model' (known drift only)", **par))
        self.register_variable(String("bound_form", description="'floored' (Sec. V) or 'theorem' "
                                                                 "(2 d_bar exp(-lambda t), Sec. III-B)", **par))
        for key, value in sys_.params.items():
            kind = Boolean if isinstance(value, bool) else Integer if isinstance(value, int) else \
                String if isinstance(value, str) else Real
            self.register_variable(kind(key, description=f"system parameter '{key}' of {sys_.name}",
                                        getter=lambda k=key: self._params[k],
                                        setter=lambda v, k=key: self._params.__setitem__(k, v), **par))

        cont = Fmi2Variability.continuous
        for i, name in enumerate(sys_.state_names):
            self._real(name, self._x, i, Fmi2Causality.input, f"measured state {name}")
        self._has_nominal_input = sys_.nominal is None
        for i, name in enumerate(sys_.input_names):
            causality = Fmi2Causality.input if self._has_nominal_input else Fmi2Causality.output
            self._real(nominal_name(name), self._u_nom, i, causality, f"nominal input for {name}")
        for i, name in enumerate(sys_.input_names):
            self._real(name, self._u, i, Fmi2Causality.output, f"safe input {name}, held over the step")
        for label, array, desc in (("x_hat", self._x_hat, "observer state x_hat"),
                                   ("d_hat", self._d_hat, "disturbance estimate d_hat"),
                                   ("f_hat", self._f_hat, "known drift used, f(t, x)")):
            for i, name in enumerate(sys_.state_names):
                self._real(f"{label}[{i + 1}]", array, i, Fmi2Causality.output, f"{desc}, component {name}")
        names = sys_.barrier_names or [f"B[{i + 1}]" for i in range(r)]
        for i in range(r):
            self._real(f"B[{i + 1}]", self._b, i, Fmi2Causality.output, f"barrier {names[i]} (safe iff <= 0)")
        out = dict(causality=Fmi2Causality.output, initial=Fmi2Initial.exact)
        for name, desc in (("d_ub", "bound d_UB(t) of ||d_tilde||"), ("du_norm", "||u - u_nom||"),
                           ("x_tilde_norm", "||x - x_hat|| (measurable, Remark 6)"),
                           ("qp_residual", "worst QP constraint violation of u"),
                           ("slack", "largest slack of the relaxed QP (0 when qp_status = 1)")):
            self.register_variable(Real(name, description=desc, variability=cont, **out))
        self.register_variable(Integer("qp_status", description="1 optimal, 2 infeasible (relaxed), "
                                       "3 inaccurate (relaxed), 4 failed (u held)",
                                       variability=Fmi2Variability.discrete, **out))
        self.register_variable(Integer("n_active", description="number of active QP constraints",
                                       variability=Fmi2Variability.discrete, **out))

    def _real(self, name, array, i, causality, description):
        extra = {"initial": Fmi2Initial.exact} if causality == Fmi2Causality.output else {"start": 0.0}
        self.register_variable(Real(name, causality=causality, variability=Fmi2Variability.continuous,
                                    description=description, getter=lambda: float(array[i]),
                                    setter=lambda v: array.__setitem__(i, v), **extra))

    def exit_initialization_mode(self):
        try:
            cfg = FilterConfig(**{name: getattr(self, name) for name, _ in GAINS}, mode=self.mode,
                               bound_form=self.bound_form)
            self._filter = self._system.build_filter(self._params, cfg)
        except (ConfigError, DescriptionError) as err:
            self.log(f"invalid {err}", Fmi2Status.error)
            raise
        self._events = 0

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._filter is None:
            self.log("doStep before a successful initialization", Fmi2Status.error)
            return False
        try:
            if not self._has_nominal_input:
                self._check_state(current_time)
                self._u_nom[:] = self._system.nominal(current_time, self._x, self._params)
            s = self._filter.step(current_time, self._x, self._u_nom, step_size)
        except (NonFiniteInputError, ValueError) as err:
            self.log(str(err), Fmi2Status.error)
            return False
        self._u[:] = s.u
        self._x_hat[:] = s.x_hat
        self._d_hat[:] = s.d_hat
        self._f_hat[:] = s.f_known
        self._b[:] = s.b
        self.d_ub, self.du_norm, self.x_tilde_norm = s.d_ub, s.du_norm, s.x_tilde_norm
        self.qp_residual, self.slack = s.residual, s.slack
        self.qp_status, self.n_active = int(s.status), s.n_active
        if s.status is not QPStatus.OPTIMAL:
            return self._report_qp_event(current_time, s)
        return True

    def _check_state(self, t):
        if not np.all(np.isfinite(self._x)):
            i = int(np.argmin(np.isfinite(self._x)))
            raise NonFiniteInputError(self._system.state_names[i], float(self._x[i]), t)

    def _report_qp_event(self, t, s) -> bool:
        self._events += 1
        failed = s.status is QPStatus.FAILED
        if failed or self._events <= EVENT_LOG_FIRST or self._events % EVENT_LOG_EVERY == 0:
            self.log(f"t = {t:.6g}: QP {s.status.name.lower()} (event {self._events}); x = {self._x.tolist()}, "
                     f"u_nom = {self._u_nom.tolist()}, B = {s.b.tolist()}, u = {s.u.tolist()}, "
                     f"slack = {s.slack:.3g}, residual = {s.residual:.3g}"
                     + ("; previous u held" if failed else "; slack-relaxed u returned"),
                     Fmi2Status.error if failed else Fmi2Status.warning)
        return not failed

    def terminate(self):
        if self._events:
            self.log(f"{self._events} QP steps were not optimal (see qp_status)", Fmi2Status.warning)
