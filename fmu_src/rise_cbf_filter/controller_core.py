"""What a controller FMU does, independent of the FMI version: variables and one step.

:class:`ControllerCore` loads the bundled system description, lays out the variables
(named from the description) as plain :class:`VariableSpec` records, builds the filter
when initialization ends, and performs one step. The FMI 2 facade
(:mod:`rise_cbf_filter.system_controller_fmu`) and the FMI 3 facade
(:mod:`rise_cbf_filter.system_controller_fmu3`) only translate these records into
their library's variable classes and the returned messages into log calls, so both
FMUs give the same outputs by construction.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from .config import ConfigError, FilterConfig
from .qp import QPStatus
from .safety_filter import NonFiniteInputError
from .system import DescriptionError, load_description

DESCRIPTION_FILE = "system_description.py"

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


@dataclass(frozen=True)
class VariableSpec:
    """One FMU variable, independent of the FMI version.

    Attributes
    ----------
    name : str
    kind : str
        'real', 'integer', 'boolean' or 'string'.
    causality : str
        'parameter', 'input' or 'output'.
    description : str
    getter, setter : callable
        Read / write the value (setter None for outputs).
    """

    name: str
    kind: str
    causality: str
    description: str
    getter: Callable
    setter: Optional[Callable]


class ControllerCore:
    """The controller's state and step for the description in ``resources``.

    Parameters
    ----------
    resources : Path
        Folder with ``system_description.py`` (and its data files, and the package).
    """

    def __init__(self, resources: Path):
        self.resources = Path(resources)
        self.system = load_description(self.resources / DESCRIPTION_FILE, self.resources)
        s = self.system
        self.n, self.m = s.n, s.m
        self.r = len(s.barrier_value(s.sample_center, s.params))
        cfg = s.config
        self.gains = {name: getattr(cfg, name) for name, _ in GAINS}
        self.gains.update(mode=cfg.mode.value, bound_form=cfg.bound_form.value)
        self.params = dict(s.params)
        self.x, self.u_nom, self.u = np.zeros(self.n), np.zeros(self.m), np.zeros(self.m)
        self.x_hat, self.d_hat, self.f_hat = np.zeros(self.n), np.zeros(self.n), np.zeros(self.n)
        self.b = np.zeros(self.r)
        self.scalars = dict(d_ub=0.0, du_norm=0.0, x_tilde_norm=0.0, qp_residual=0.0, slack=0.0)
        self.integers = dict(qp_status=int(QPStatus.OPTIMAL), n_active=0)
        self.has_nominal_input = s.nominal is None
        self.filter = None
        self.events = 0

    # --- layout -----------------------------------------------------------------------
    def variables(self) -> list:
        """Every variable, in registration order."""
        s = self.system
        out = []
        for name, desc in GAINS:
            out.append(self._dict_var(self.gains, name, "real", "parameter", desc))
        out.append(self._dict_var(self.gains, "mode", "string", "parameter",
                                  "'rise' (observer bound), 'robust' (d_bar bound), 'model' (known drift only)"))
        out.append(self._dict_var(self.gains, "bound_form", "string", "parameter",
                                  "'floored' (Sec. V) or 'theorem' (2 d_bar exp(-lambda t), Sec. III-B)"))
        for key, value in s.params.items():
            kind = "boolean" if isinstance(value, bool) else "integer" if isinstance(value, int) else \
                "string" if isinstance(value, str) else "real"
            out.append(self._dict_var(self.params, key, kind, "parameter", f"system parameter '{key}' of {s.name}"))
        for i, name in enumerate(s.state_names):
            out.append(self._array_var(self.x, i, name, "input", f"measured state {name}"))
        for i, name in enumerate(s.input_names):
            out.append(self._array_var(self.u_nom, i, nominal_name(name),
                                       "input" if self.has_nominal_input else "output", f"nominal input for {name}"))
        for i, name in enumerate(s.input_names):
            out.append(self._array_var(self.u, i, name, "output", f"safe input {name}, held over the step"))
        for label, array, desc in (("x_hat", self.x_hat, "observer state x_hat"),
                                   ("d_hat", self.d_hat, "disturbance estimate d_hat"),
                                   ("f_hat", self.f_hat, "known drift used, f(t, x)")):
            for i, name in enumerate(s.state_names):
                out.append(self._array_var(array, i, f"{label}[{i + 1}]", "output", f"{desc}, component {name}"))
        names = s.barrier_names or [f"B[{i + 1}]" for i in range(self.r)]
        for i in range(self.r):
            out.append(self._array_var(self.b, i, f"B[{i + 1}]", "output", f"barrier {names[i]} (safe iff <= 0)"))
        for name, desc in (("d_ub", "bound d_UB(t) of ||d_tilde||"), ("du_norm", "||u - u_nom||"),
                           ("x_tilde_norm", "||x - x_hat|| (measurable, Remark 6)"),
                           ("qp_residual", "worst QP constraint violation of u"),
                           ("slack", "largest slack of the relaxed QP (0 when qp_status = 1)")):
            out.append(VariableSpec(name, "real", "output", desc, lambda k=name: self.scalars[k], None))
        for name, desc in (("qp_status", "1 optimal, 2 infeasible (relaxed), 3 inaccurate (relaxed), 4 failed (u held)"),
                           ("n_active", "number of active QP constraints")):
            out.append(VariableSpec(name, "integer", "output", desc, lambda k=name: self.integers[k], None))
        return out

    @staticmethod
    def _dict_var(store, key, kind, causality, description):
        return VariableSpec(key, kind, causality, description, lambda: store[key],
                            lambda v: store.__setitem__(key, v))

    @staticmethod
    def _array_var(array, i, name, causality, description):
        setter = (lambda v: array.__setitem__(i, v)) if causality != "output" else None
        return VariableSpec(name, "real", causality, description, lambda: float(array[i]), setter)

    # --- behaviour --------------------------------------------------------------------
    def initialize(self) -> None:
        """Build the filter from the current parameter values.

        Raises
        ------
        ConfigError, DescriptionError
            A value out of range (the message names it, its value and the range).
        """
        g = self.gains
        cfg = FilterConfig(**{name: g[name] for name, _ in GAINS}, mode=g["mode"], bound_form=g["bound_form"])
        self.filter = self.system.build_filter(self.params, cfg)
        self.events = 0

    def step(self, t: float, h: float) -> tuple:
        """One sample: u(t) from the inputs, observer to t + h.

        Returns
        -------
        ok : bool
            False when the step failed (bad input, or the QP and its relaxation failed).
        messages : list of (str, str)
            (level, text) with level 'error' or 'warning', to be logged.
        """
        if self.filter is None:
            return False, [("error", "doStep before a successful initialization")]
        try:
            if not self.has_nominal_input:
                if not np.all(np.isfinite(self.x)):
                    i = int(np.argmin(np.isfinite(self.x)))
                    raise NonFiniteInputError(self.system.state_names[i], float(self.x[i]), t)
                self.u_nom[:] = self.system.nominal(t, self.x, self.params)
            s = self.filter.step(t, self.x, self.u_nom, h)
        except (NonFiniteInputError, ValueError) as err:
            return False, [("error", str(err))]
        self.u[:] = s.u
        self.x_hat[:] = s.x_hat
        self.d_hat[:] = s.d_hat
        self.f_hat[:] = s.f_known
        self.b[:] = s.b
        self.scalars.update(d_ub=s.d_ub, du_norm=s.du_norm, x_tilde_norm=s.x_tilde_norm, qp_residual=s.residual,
                            slack=s.slack)
        self.integers.update(qp_status=int(s.status), n_active=s.n_active)
        if s.status is QPStatus.OPTIMAL:
            return True, []
        self.events += 1
        failed = s.status is QPStatus.FAILED
        messages = []
        if failed or self.events <= EVENT_LOG_FIRST or self.events % EVENT_LOG_EVERY == 0:
            messages.append(("error" if failed else "warning",
                             f"t = {t:.6g}: QP {s.status.name.lower()} (event {self.events}); x = {self.x.tolist()}, "
                             f"u_nom = {self.u_nom.tolist()}, B = {s.b.tolist()}, u = {s.u.tolist()}, "
                             f"slack = {s.slack:.3g}, residual = {s.residual:.3g}"
                             + ("; previous u held" if failed else "; slack-relaxed u returned")))
        return not failed, messages

    def terminate_messages(self) -> list:
        if self.events:
            return [("warning", f"{self.events} QP steps were not optimal (see qp_status)")]
        return []


__all__ = ["ControllerCore", "VariableSpec", "GAINS", "DESCRIPTION_FILE", "nominal_name", "ConfigError",
           "DescriptionError"]
