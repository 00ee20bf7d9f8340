"""The controller's parameters, inputs and outputs as one table (data, no FMI).

Every consumer reads this table instead of spelling the names out again: the
configuration's validation and its messages (:mod:`rise_cbf.rise_cbf_filter.config`), the
controller FMUs' variables (:mod:`rise_cbf.rise_cbf_fmu.controller_core` and the facades), the
native controller's generated C checks and value references
(:mod:`rise_cbf.native_controller.generate`), the units and ranges in the model descriptions
(:mod:`rise_cbf.harness.build.model_annotations`), the harness's gain and output names and the user
guide's tables (:mod:`rise_cbf.harness.build.variable_docs`).

One :class:`ControllerVariable` per entry, in the order the FMUs register them (value
references follow it: a new variable is only ever appended). An entry is one variable, or
one per component (``per``: the states, the inputs, the barrier's components or the
description's own parameters). Ranges are :class:`rise_cbf.fmi_units.Interval` (written in its
words, ``"> 1"``, ``">= 0 and <= 1"``), the notation of the validation messages and of the
model descriptions' ``allowed: ...``.

Units are FMI unit strings (``"1/s"``, ``"s"``) or one of the forms of
:data:`UNIT_FORMS`, which follow the description's units (``"[x]/s"``: the unit every state
shares, per second).
"""
from __future__ import annotations

import re
from dataclasses import KW_ONLY, dataclass
from enum import Enum
from typing import Optional, Sequence

from rise_cbf.fmi_units import Interval, per_second

from .choices import BoundForm, Mode, ObserverIntegrator
from .qp import QP_SOLVERS

#: Kinds of variables, with their FMI 2 and FMI 3 type names.
FMI_TYPES = {"real": {2: "Real", 3: "Float64"}, "integer": {2: "Integer", 3: "Int32"},
             "boolean": {2: "Boolean", 3: "Boolean"}, "string": {2: "String", 3: "String"}}
CAUSALITIES = ("parameter", "input", "output", "independent")
VARIABILITIES = ("fixed", "tunable", "continuous", "discrete")
#: What ``per`` may say: one variable per state, input, barrier component or description parameter.
PER = (None, "state", "input", "barrier", "parameter")

#: Groups of the table, in words (the harness selects names by them: the gains its verdicts
#: read, the controller's outputs of version 0.1 and the monitor's).
GROUPS = {
    "time": "the independent variable (FMI 3)",
    "gain": "the paper's gains",
    "form": "which controller and which bound form",
    "system": "the system description's own parameters",
    "filter": "the filter's inputs and outputs",
    "solver": "the QP solver",
    "sampled": "the sampled-data extension and the observer integrator (docs/sampled_bound.md)",
    "monitor": "the online monitor of Remark 6",
}

#: Units that follow the description's: {form: what it means}. Any other unit is literal.
UNIT_FORMS = {
    "[x]": "the unit every state has (none when the states' units differ)",
    "[x]/s": "[x] per second",
    "[x]/s2": "[x] per second squared",
    "([x]/s)/[x]": "1/s when every state has the same unit (none otherwise)",
    "[u]": "the unit every input has (none when the inputs' units differ)",
    "[x_i]": "the unit of state i",
    "[x_i]/s": "the unit of state i per second",
    "[u_i]": "the unit of input i",
    "[given]": "as the description's units give it (none if they do not)",
}

ALL_MODES = tuple(Mode)
ALL_BOUND_FORMS = tuple(BoundForm)


def nominal_name(input_name: str) -> str:
    """``u[1]`` -> ``u_nom[1]``; ``accel`` -> ``accel_nom``."""
    m = re.fullmatch(r"(.*)\[(\d+)\]", input_name)
    return f"{m.group(1)}_nom[{m.group(2)}]" if m else f"{input_name}_nom"


@dataclass(frozen=True)
class ControllerVariable:
    """One entry of the table: a variable, or a family of them (``per``).

    Attributes
    ----------
    name : str
        The variable's name; a family's name (its variables are named by ``template``).
    kind : str or None
        'real', 'integer', 'boolean' or 'string' (:data:`FMI_TYPES`); None for the
        description's parameters, whose kind is their value's.
    causality, variability : str
        As in FMI (:data:`CAUSALITIES`, :data:`VARIABILITIES`).
    description : str
        What it is; for a family a template like ``name``'s (``{system}``: the system's name).
        Ranges are not repeated here: the model description appends ``allowed: ...``.
    group : str
        One of :data:`GROUPS`.
    default : object
        The value of :class:`rise_cbf.rise_cbf_filter.config.FilterConfig`'s default (the paper's
        gains), or an output's value before the first step.
    range : rise_cbf.fmi_units.Interval or str, optional
        The allowed values of a numeric parameter.
    choices : tuple of str or Enum class
        The allowed values of a string parameter.
    unit : str, optional
        An FMI unit or one of :data:`UNIT_FORMS`.
    modes, bound_forms : tuple
        Where the value changes what the filter computes (a parameter) or where the output
        carries information.
    per : str, optional
        One of :data:`PER`.
    why : str
        Appended to the range in a validation message (the reason for the bound).
    fmi_versions : tuple of int
        The FMI versions whose FMU has the variable; () for a configuration field the FMU
        does not expose.
    nominal_law_causality : str, optional
        The causality instead of ``causality`` when the description has a built-in nominal law.
    template : str, optional
        A family's variable names (``{label}``: the component's name, ``{i}``: its 1-based
        index, ``{nominal}``: :func:`nominal_name` of the label).
    """

    name: str
    kind: Optional[str]
    causality: str
    variability: str
    description: str
    group: str
    _: KW_ONLY
    default: object = None
    range: Optional[Interval] = None
    choices: tuple = ()
    unit: Optional[str] = None
    modes: tuple = ALL_MODES
    bound_forms: tuple = ALL_BOUND_FORMS
    per: Optional[str] = None
    why: str = ""
    fmi_versions: tuple = (2, 3)
    nominal_law_causality: Optional[str] = None
    template: Optional[str] = None
    #: The Enum class ``choices`` was given as (set from it), for the configuration's values.
    choice_type: Optional[type] = None

    def __post_init__(self):
        if self.kind not in FMI_TYPES and not (self.kind is None and self.per == "parameter"):
            raise ValueError(f"{self.name}: got kind {self.kind!r}, expected one of {', '.join(FMI_TYPES)}")
        if self.causality not in CAUSALITIES or self.variability not in VARIABILITIES:
            raise ValueError(f"{self.name}: got causality {self.causality!r} and variability {self.variability!r}, "
                             f"expected one of {CAUSALITIES} and one of {VARIABILITIES}")
        if (self.template is None) != (self.per is None):
            raise ValueError(f"{self.name}: got per {self.per!r} and template {self.template!r}, expected both or "
                             "neither")
        if self.per not in PER or self.group not in GROUPS:
            raise ValueError(f"{self.name}: got per {self.per!r} and group {self.group!r}, expected one of {PER} "
                             f"and one of {tuple(GROUPS)}")
        if self.range is not None:
            object.__setattr__(self, "range", Interval.parse(self.range))
        if isinstance(self.choices, type) and issubclass(self.choices, Enum):
            object.__setattr__(self, "choice_type", self.choices)
            object.__setattr__(self, "choices", tuple(m.value for m in self.choices))
        if self.unit is not None and "[" in self.unit and self.unit not in UNIT_FORMS:
            raise ValueError(f"{self.name}: got unit {self.unit!r}, expected an FMI unit or one of {tuple(UNIT_FORMS)}")

    def expected(self) -> str:
        """What a valid value is, in the words of the validation messages
        ("beta >= 0", "an integer qp_max_iter >= 1", "one of 'rise', 'robust', 'model'")."""
        why = f" {self.why}" if self.why else ""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices) + why
        what = f"{self.name} {self.range.text()}" if self.range is not None else "a finite real number"
        return (f"an integer {what}" if self.kind == "integer" else what) + why

    def usage(self) -> str:
        """Where a parameter acts, in words ("mode 'rise', bound_form 'sampled'"; "" for everywhere)."""
        parts = []
        if set(self.modes) != set(ALL_MODES):
            parts.append("mode " + " or ".join(repr(m.value) for m in self.modes))
        if set(self.bound_forms) != set(ALL_BOUND_FORMS):
            parts.append("bound_form " + " or ".join(repr(f.value) for f in self.bound_forms))
        return ", ".join(parts)

    def components(self, labels: Sequence[str], system: str = "") -> list:
        """(name, description) of each variable of a family with these component labels
        (state names, input names, barrier names or parameter names); a single variable's
        own name and description for ``per`` None."""
        if self.per is None:
            return [(self.name, self.description)]
        out = []
        for i, label in enumerate(labels):
            fields = dict(label=label, i=i + 1, nominal=nominal_name(label), system=system)
            out.append((self.template.format(**fields), self.description.format(**fields)))
        return out


def _common(units: Sequence[Optional[str]]) -> Optional[str]:
    found = set(units)
    return found.pop() if len(found) == 1 and None not in found else None


def resolve_unit(form: Optional[str], state_units: Sequence[Optional[str]], input_units: Sequence[Optional[str]],
                 component: Optional[int] = None, given: Optional[str] = None) -> Optional[str]:
    """The unit an entry's ``unit`` gives one variable.

    Parameters
    ----------
    form : str or None
        An FMI unit, or one of :data:`UNIT_FORMS`.
    state_units, input_units : sequence of str or None
        The description's unit of each state and each input (None where it gives none).
    component : int, optional
        The 0-based component of a family (for the ``_i`` forms).
    given : str, optional
        The unit the description gives this variable by name (for ``[given]``).

    Returns
    -------
    str or None
    """
    if form is None or "[" not in form:
        return form
    if form == "[given]":
        return given
    if form.startswith("[x_i]") or form == "[u_i]":
        unit = (state_units if form.startswith("[x_i]") else input_units)[component]
        return per_second(unit) if form.endswith("/s") else unit
    x, u = _common(state_units), _common(input_units)
    if form == "[u]":
        return u
    if form == "([x]/s)/[x]":
        return None if x is None else "1/s"
    rate = {"[x]": 0, "[x]/s": 1, "[x]/s2": 2}[form]
    for _ in range(rate):
        x = per_second(x)
    return x


def _parameter(name, kind, description, group, default, variability="fixed", **kw):
    return ControllerVariable(name, kind, "parameter", variability, description, group, default=default, **kw)


def _output(name, kind, description, group, **kw):
    default = kw.pop("default", 0.0 if kind == "real" else 0)
    return ControllerVariable(name, kind, "output", "continuous" if kind == "real" else "discrete", description,
                              group, default=default, **kw)


_RISE = (Mode.RISE,)

#: The table, in the FMUs' registration order (value references follow it).
CONTROLLER_VARIABLES = (
    ControllerVariable("time", "real", "independent", "continuous", "simulation time", "time", default=0.0, unit="s",
                       fmi_versions=(3,)),
    _parameter("alpha", "real", "observer gain alpha of (5)", "gain", 8.0, range="> 1", unit="1/s", modes=_RISE,
               why="(lambda = min(alpha - 1, k_d)/2 must be > 0)"),
    _parameter("k_d", "real", "observer gain k_d of (6)", "gain", 2.0, range="> 0", unit="1/s", modes=_RISE),
    _parameter("beta", "real", "RISE gain beta of (6); condition (7) needs beta > c1 + c2/max(1, alpha - k_d)", "gain",
               1.5, "tunable", range=">= 0", unit="[x]/s2", modes=_RISE),
    _parameter("d_bar", "real", "bound of ||d(x)|| on the safe set (Assumption 3)", "gain", 3.0, "tunable",
               range=">= 0", unit="[x]/s", modes=(Mode.RISE, Mode.ROBUST)),
    _parameter("d_ub_floor", "real", "floor of d_UB(t) = max(d_bar exp(-lambda t), floor)", "gain", 0.01, "tunable",
               range=">= 0", unit="[x]/s", modes=_RISE, bound_forms=(BoundForm.FLOORED,)),
    _parameter("k_b", "real", "gamma(x) = k_b B(x)", "gain", 10.0, "tunable", range="> 0", unit="1/s"),
    _parameter("mode", "string", "'rise' (observer bound), 'robust' (d_bar bound), 'model' (known drift only)",
               "form", Mode.RISE.value, choices=Mode),
    _parameter("bound_form", "string", "'floored' (Sec. V), 'theorem' (2 d_bar exp(-lambda t), Sec. III-B) or "
               "'sampled' (measured from the state increment, docs/sampled_bound.md)", "form",
               BoundForm.FLOORED.value, choices=BoundForm, modes=_RISE),
    ControllerVariable("params", None, "parameter", "fixed", "system parameter '{label}' of {system}", "system",
                       unit="[given]", per="parameter", template="{label}"),
    ControllerVariable("x", "real", "input", "continuous", "measured state {label}", "filter", default=0.0,
                       unit="[x_i]", per="state", template="{label}"),
    ControllerVariable("u_nom", "real", "input", "continuous", "nominal input for {label}", "filter",
                       default=0.0, unit="[u_i]", per="input", template="{nominal}", nominal_law_causality="output"),
    _output("u", "real", "safe input {label}, held over the step", "filter", unit="[u_i]", per="input",
            template="{label}"),
    _output("x_hat", "real", "observer state x_hat, component {label}", "filter", unit="[x_i]", per="state",
            template="x_hat[{i}]", modes=_RISE),
    _output("d_hat", "real", "disturbance estimate d_hat, component {label}", "filter", unit="[x_i]/s",
            per="state", template="d_hat[{i}]", modes=_RISE),
    _output("f_hat", "real", "known drift used, f(t, x), component {label}", "filter", unit="[x_i]/s",
            per="state", template="f_hat[{i}]"),
    _output("B", "real", "barrier {label} (safe iff <= 0)", "filter", unit="[given]", per="barrier",
            template="B[{i}]"),
    _output("d_ub", "real", "bound d_UB(t) of ||d_tilde|| (d_bar in mode 'robust', 0 in 'model')", "filter",
            unit="[x]/s"),
    _output("du_norm", "real", "||u - u_nom||", "filter", unit="[u]"),
    _output("x_tilde_norm", "real", "||x - x_hat|| (measurable, Remark 6)", "filter", unit="[x]", modes=_RISE),
    _output("qp_residual", "real", "worst QP constraint violation of u", "filter"),
    _output("slack", "real", "largest slack of the relaxed QP (0 when qp_status = 1)", "filter"),
    _output("qp_status", "integer", "1 optimal, 2 infeasible (relaxed), 3 inaccurate (relaxed), 4 failed (u held)",
            "filter", default=1),
    _output("n_active", "integer", "number of active QP constraints", "filter"),
    _output("fault", "integer", "why the last doStep (or a parameter set since) was refused or failed: 0 none, "
            "1 non-finite input, 2 input beyond 1e100, 3 parameter set refused, 4 QP failed (u held), 5 step size "
            "or time refused, 6 non-finite or out-of-range computed value, 7 exception in the description", "filter"),
    _output("qp_events", "integer", "steps since initialization whose QP was not optimal (qp_status > 1)", "filter"),
    _parameter("residual_tol", "real", "largest constraint violation accepted from the QP solver", "solver", 1e-8,
               range="> 0 and <= 1e-6", fmi_versions=()),
    _parameter("qp_max_iter", "integer", "OSQP iteration budget of one QP solve (the relaxed QP of a failed step "
               "gets 5 times it)", "solver", 20000, range=">= 1"),
    _parameter("lipschitz_d", "real", "L_d, a Lipschitz bound of d on S", "sampled", 0.0, range=">= 0",
               unit="([x]/s)/[x]", modes=_RISE, bound_forms=(BoundForm.SAMPLED,)),
    _parameter("noise_bound", "real", "bound of ||x_measured - x_true||", "sampled", 0.0, range=">= 0", unit="[x]",
               modes=_RISE, bound_forms=(BoundForm.SAMPLED,)),
    _parameter("barrier_curvature", "real", "Lipschitz bound of grad B_i on S, the inter-sample margin of a "
               "nonlinear B (0 for a linear B)", "sampled", 0.0, range=">= 0", modes=_RISE,
               bound_forms=(BoundForm.SAMPLED,)),
    _parameter("input_delay", "integer", "samples between computing u and its application: 0 (Gauss-Seidel "
               "coupling) or 1 (Jacobi coupling, e.g. libcosim); the observer integrates the applied input",
               "sampled", 0, range=">= 0 and <= 1",
               why="(0: Gauss-Seidel coupling; 1: Jacobi coupling, the input acts one sample later)"),
    _parameter("observer_integrator", "string", "'euler' (the paper's; steps beyond its stability limit are "
               "refused) or 'matched' (stable at every step)", "sampled", ObserverIntegrator.EULER.value,
               choices=ObserverIntegrator, modes=_RISE),
    _parameter("monitor_floor", "real", "floor of the monitor's envelope max(d_bar exp(-lambda t), floor) of "
               "||x_tilde||", "monitor", 1e-3, range=">= 0", unit="[x]", modes=_RISE),
    _parameter("monitor_hold", "real", "seconds the bound falls back to d_bar after the monitor trips (0: no "
               "fallback)", "monitor", 0.0, range=">= 0", unit="s", modes=_RISE),
    _parameter("sampled_window", "integer", "intervals the sampled bound (and d_residual) averages its measured "
               "disturbance over (1: the last; more divides the noise term 2 noise_bound / h by it)", "sampled", 1,
               range=">= 1 and <= 1000"),
    _parameter("qp_solver", "string", "'osqp', 'daqp' or 'auto' (OSQP for m < 3 inputs, DAQP from m = 3 on when "
               "it is installed; docs/qp_scaling.md)", "solver", "auto", choices=QP_SOLVERS, fmi_versions=()),
    _output("d_residual", "real", "||d_m - d_hat||: the disturbance measured from the last state increment against "
            "the estimate (Remark 6 monitor)", "monitor", unit="[x]/s"),
    _output("guarantee", "integer", "1 while ||x_tilde|| <= max(d_bar exp(-lambda t), monitor_floor), its Theorem 1 "
            "envelope (mode 'robust': 1; 'model': 0)", "monitor", default=1),
    _output("monitor_trips", "integer", "how often the monitor has tripped (guarantee 1 -> 0)", "monitor"),
)


def entries(fmi_version: Optional[int] = None, **match) -> tuple:
    """The entries of :data:`CONTROLLER_VARIABLES` whose attributes match, in table order.

    Parameters
    ----------
    fmi_version : int, optional
        Only the entries the FMU of this FMI version has.
    **match
        ``attribute=value``, or ``attribute=(value, ...)`` for any of them (e.g.
        ``causality="output", kind="real"``, ``group=("gain", "form")``).
    """
    def matches(entry):
        for key, want in match.items():
            got = getattr(entry, key)
            if not (got in want if isinstance(want, tuple) else got == want):
                return False
        return fmi_version is None or fmi_version in entry.fmi_versions

    return tuple(e for e in CONTROLLER_VARIABLES if matches(e))


def names(fmi_version: Optional[int] = None, **match) -> tuple:
    """The names of the single (not per-component) entries that match (see :func:`entries`)."""
    return tuple(e.name for e in entries(fmi_version, per=None, **match))


#: Every entry by name (a family by its family name: ``x``, ``u_nom``, ``B``, ``params``, ...).
VARIABLES = {e.name: e for e in CONTROLLER_VARIABLES}
#: The fields of :class:`rise_cbf.rise_cbf_filter.config.FilterConfig`, in its order.
CONFIG_FIELDS = entries(causality="parameter", per=None)
#: The configuration fields the FMUs expose as parameters.
FMU_CONFIG_NAMES = names(2, causality="parameter")
#: Gains a running filter may change (FMU variability "tunable"); all others are fixed.
TUNABLE = names(variability="tunable")

__all__ = ["ControllerVariable", "CONTROLLER_VARIABLES", "VARIABLES", "CONFIG_FIELDS", "FMU_CONFIG_NAMES", "TUNABLE",
           "FMI_TYPES", "GROUPS", "UNIT_FORMS", "entries", "names", "nominal_name", "resolve_unit"]
