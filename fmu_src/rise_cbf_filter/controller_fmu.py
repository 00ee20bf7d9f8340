"""Controller FMU (FMI 2 co-simulation, pythonfmu): RISE observer + CBF-QP safety filter.

A thin facade over :class:`rise_cbf_filter.safety_filter.SafetyFilter`; all the math
lives in the ``rise_cbf_filter`` package that this FMU carries in ``resources/``.

Timing semantics: at ``doStep(t, h)`` the filter reads the inputs x(t), u_nom(t) set
before the call, computes the safe input u(t) and holds it over [t, t + h) (a sampled
controller with zero-order hold); the observer then advances to t + h. The outputs
after ``doStep(t, h)`` are therefore the values at the sample t: a master must call
this FMU before the plant within a step (Gauss-Seidel: plant outputs -> nominal
controller -> this FMU -> plant).

Failures: a NaN or infinite input makes ``doStep`` fail with an fmi2Error-status log
message naming the input and its value (pythonfmu 0.7 returns fmi2Discard from a failed
``doStep``, its only non-fatal failure status); the outputs keep their last values. A QP
that is infeasible or inaccurate is solved again with slack (``qp_status`` 2 or 3,
``slack`` > 0, a warning logged with the time, x, u_nom, B and u); if that fails too the
previous u is held, ``qp_status`` is 4 and ``doStep`` fails the same way. Invalid
parameters fail ``fmi2ExitInitializationMode`` with a message naming the parameter, the
value and the allowed range.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real, String

from rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf_filter.paper_filter import N_BARRIERS, N_INPUTS, N_STATES, build_paper_filter
from rise_cbf_filter.qp import QPStatus
from rise_cbf_filter.safety_filter import NonFiniteInputError

#: How many QP events are logged one by one before only every EVENT_LOG_EVERY-th is.
EVENT_LOG_FIRST = 10
EVENT_LOG_EVERY = 1000


class RiseCbfController(Fmi2Slave):
    """Adaptive CBF safety filter with a RISE disturbance observer (Sec. V example)."""

    author = "rise-cbf-fmu"
    description = ("Safety filter: RISE disturbance observer + CBF-QP (Isaly et al.); "
                   "safe set |x_i| <= c, xdot = f(x) + u + d(x)")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # parameters, the paper's values as start values
        self.alpha, self.k_d, self.beta = 8.0, 2.0, 1.5
        self.d_bar, self.d_ub_floor, self.k_b, self.c = 3.0, 0.01, 10.0, 1.0
        self.mode, self.bound_form = "rise", "floored"
        self.secondary_model = True
        # inputs and outputs
        self._x, self._u_nom = np.zeros(N_STATES), np.zeros(N_INPUTS)
        self._u, self._x_hat = np.zeros(N_INPUTS), np.zeros(N_STATES)
        self._d_hat, self._f_hat = np.zeros(N_STATES), np.zeros(N_STATES)
        self._b = np.zeros(N_BARRIERS)
        self.d_ub = self.du_norm = self.x_tilde_norm = self.qp_residual = self.slack = 0.0
        self.qp_status, self.n_active = int(QPStatus.OPTIMAL), 0
        self._filter = None
        self._events = 0

        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        for name, desc in (("alpha", "observer gain alpha of (5), > 1"),
                           ("k_d", "observer gain k_d of (6), > 0"),
                           ("beta", "RISE gain beta of (6), >= 0; condition (7) needs beta > c1 + c2/max(1, alpha - k_d)"),
                           ("d_bar", "bound of ||d(x)|| on the safe set (Assumption 3), >= 0"),
                           ("d_ub_floor", "floor of d_UB(t) = max(d_bar exp(-lambda t), floor), >= 0"),
                           ("k_b", "gamma(x) = k_b B(x), > 0"),
                           ("c", "half-width of the safe square |x_i| <= c, > 0")):
            self.register_variable(Real(name, description=desc, **par))
        self.register_variable(String("mode", description="'rise' (observer bound), 'robust' (d_bar bound), 'model' (secondary model only)", **par))
        self.register_variable(String("bound_form", description="'floored' (Sec. V) or 'theorem' (2 d_bar exp(-lambda t), Sec. III-B)", **par))
        self.register_variable(Boolean("secondary_model", description="use the shipped DNN f_hat_k as the known drift (else f = 0)", **par))

        self._vector("x", self._x, Fmi2Causality.input, "measured state x", N_STATES)
        self._vector("u_nom", self._u_nom, Fmi2Causality.input, "nominal input", N_INPUTS)
        self._vector("u", self._u, Fmi2Causality.output, "safe input, held over the step", N_INPUTS)
        self._vector("x_hat", self._x_hat, Fmi2Causality.output, "observer state x_hat at the sample", N_STATES)
        self._vector("d_hat", self._d_hat, Fmi2Causality.output, "disturbance estimate d_hat", N_STATES)
        self._vector("f_hat", self._f_hat, Fmi2Causality.output, "known drift used (secondary model, or 0)", N_STATES)
        self._vector("B", self._b, Fmi2Causality.output, "barrier values B_i(x) (safe iff all <= 0)", N_BARRIERS)
        out = dict(causality=Fmi2Causality.output, initial=Fmi2Initial.exact)
        for name, desc in (("d_ub", "bound d_UB(t) of ||d_tilde||"),
                           ("du_norm", "||u - u_nom||"),
                           ("x_tilde_norm", "||x - x_hat|| (measurable, Remark 6)"),
                           ("qp_residual", "worst QP constraint violation of u"),
                           ("slack", "largest slack of the relaxed QP (0 when qp_status = 1)")):
            self.register_variable(Real(name, description=desc, variability=Fmi2Variability.continuous, **out))
        self.register_variable(Integer("qp_status", description="1 optimal, 2 infeasible (relaxed), 3 inaccurate (relaxed), 4 failed (u held)",
                                       variability=Fmi2Variability.discrete, **out))
        self.register_variable(Integer("n_active", description="number of active QP constraints",
                                       variability=Fmi2Variability.discrete, **out))

    def _vector(self, name, array, causality, description, size):
        extra = {"initial": Fmi2Initial.exact} if causality == Fmi2Causality.output else {"start": 0.0}
        for i in range(size):
            self.register_variable(Real(
                f"{name}[{i + 1}]", causality=causality, variability=Fmi2Variability.continuous,
                description=f"{description}, component {i + 1}",
                getter=lambda a=array, i=i: float(a[i]),
                setter=lambda v, a=array, i=i: a.__setitem__(i, v), **extra))

    def _config(self) -> FilterConfig:
        return FilterConfig(alpha=self.alpha, k_d=self.k_d, beta=self.beta, d_bar=self.d_bar,
                            d_ub_floor=self.d_ub_floor, k_b=self.k_b, mode=self.mode,
                            bound_form=self.bound_form)

    def _weights_path(self):
        # this FMU's own copy: the package may have been imported from another FMU's
        # (possibly already deleted) resources, as all pythonfmu FMUs share one interpreter
        if self.resources:
            path = Path(self.resources) / "rise_cbf_filter" / "data" / "secondary_model.npz"
            if path.is_file():
                return path
        return None

    def exit_initialization_mode(self):
        try:
            self._filter = build_paper_filter(self._config(), c=self.c, secondary_model=bool(self.secondary_model),
                                              weights_path=self._weights_path())
        except ConfigError as err:
            self.log(f"invalid {err}", Fmi2Status.error)
            raise
        self._events = 0

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._filter is None:
            self.log("doStep before a successful initialization", Fmi2Status.error)
            return False
        try:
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
