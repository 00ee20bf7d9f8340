"""Write the C sources of a native controller FMU for one system description.

The system-specific functions are traced with CasADi SX symbols and written with CasADi's
C code generator (``casadi`` >= 3.6 on the build machine only; the FMU needs nothing at
run time):

* ``F``: the known drift f(t, x, p) plus the secondary model (a tanh MLP
  :class:`rise_cbf.rise_cbf_filter.secondary_model.MlpModel` is traced symbolically, its weights end
  up as constants in the C);
* ``G``: the input gain g (n x m, row-major; absent: g = I);
* ``B``, ``J``: the barrier and its Jacobian (row-major r x n; a callable Jacobian is
  traced as given, ``"complex-step"`` / ``"finite-difference"`` become CasADi's exact
  derivative of B);
* ``DBDT`` (time-varying barrier), ``ROWS`` (input rows A_u, b_u) and ``NOM`` (a built-in
  nominal law) when the description has them.

Parameters: float parameters of the description are symbols (set at run time); each
boolean parameter doubles the traced variants (one per combination, chosen at run time);
integer and string parameters are traced at their default value and the native FMU
refuses another value at initialization, naming the parameter.

The tracing itself is :mod:`casadi_trace` (shared with the native plant builder): while
tracing, builtin ``min``/``max`` in the description's module and ``np.asarray`` / ``np.clip``
accept symbols (saturated nominal laws trace), and :class:`~rise_cbf.casadi_trace.TraceError` (also
importable from here) names a callback that cannot be traced, the construct and what
to change (Python ``if`` on the state, ``float(x[i])``, ``math.*``, in-place array writes).
Every traced function is then evaluated against the Python callback on points of the
sample box (:func:`verify_trace`): a trace that silently differs (a symbol turned into NaN
or a constant) is an error too, never a wrong FMU.

The variable list is the Python FMU's: :func:`model_header` reads that FMU's
``modelDescription.xml`` (FMI 2 or 3) and writes the value-reference tables the
hand-written filter (``c/filter.c``) and its hooks for the FMI glue (``c/controller_hooks.c``;
the glue itself, :mod:`fmi_glue`, is added by the builder for the FMI version it builds) use, and,
from the variable table (:data:`rise_cbf.rise_cbf_filter.variables.CONTROLLER_VARIABLES`), the
configuration's checks: which parameters are real, their allowed choices and ranges with the
validation messages' words, and which are tunable.
"""
from __future__ import annotations

import contextlib
import math
import shutil
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rise_cbf.rise_cbf_filter.variables import TUNABLE, VARIABLES, entries, names, nominal_name
from rise_cbf.casadi_trace import TRACE_HINT, TraceError, as_objects, import_casadi, object_params, symbolic_builtins, to_sx, \
    trace_forms, vectorized_numpy
from rise_cbf.rise_cbf_filter.secondary_model import MlpModel
from rise_cbf.rise_cbf_fmu.controller_core import DEFAULT_SAMPLE_STEP

#: The hand-written C beside this module.
C_DIR = Path(__file__).resolve().parent / "c"

#: Most boolean parameters traced as variants (2**MAX_BOOLS functions each).
MAX_BOOLS = 4

#: Function ids of the generated system functions (also the C enum order).
FUNCTIONS = ("F", "G", "B", "J", "DBDT", "ROWS", "NOM")

#: The filter's configuration parameters (each one's value reference gets a C macro VR_<NAME>).
CONFIG_NAMES = names(2, causality="parameter")
#: The scalar outputs (each gets a VR_<NAME> macro too).
SCALAR_OUTPUTS = names(2, causality="output", kind="real")
INTEGER_OUTPUTS = names(2, causality="output", kind="integer")
#: Most choices of one string parameter in the generated tables.
MAX_CHOICES = 8


@contextlib.contextmanager
def symbolic_mlp():
    """While active, :class:`MlpModel` evaluates on CasADi SX (weights as constants)."""
    ca = import_casadi()

    original = MlpModel.__call__

    def traced(self, x):
        if not isinstance(x, ca.SX):
            return original(self, x)
        h = ca.reshape(x, -1, 1)
        if h.shape[0] != self.n_inputs:
            raise ValueError(f"x: got shape {x.shape}, expected ({self.n_inputs},)")
        ws, bs = self.weights, self.biases
        for i, (w, b) in enumerate(zip(ws, bs)):
            # the numpy form: dot([W b], [h; 1]), row by row, the bias last
            rows = []
            for row, bias in zip(np.asarray(w), np.asarray(b)):
                acc = None
                for wj, hj in zip(row.tolist(), [h[j] for j in range(h.shape[0])]):
                    term = wj * hj
                    acc = term if acc is None else acc + term
                rows.append(acc + float(bias))
            h = ca.vertcat(*rows)
            if i < len(ws) - 1:
                h = ca.tanh(h)
        return h

    MlpModel.__call__ = traced
    try:
        yield
    finally:
        MlpModel.__call__ = original


def _trace(ca, fun, what, t, x, p, shape):
    """``fun(t, x, p)`` on symbols (x as an SX column, else as an object array of SX, else
    the vectorized form: object arrays for x, the float parameters and numpy's constructors)."""
    def evaluate(form):
        with symbolic_mlp(), symbolic_builtins(fun):
            if form == "vectorized":
                with vectorized_numpy():
                    return fun(t, as_objects(x), object_params(ca, p))
            return fun(t, as_objects(x) if form else x, p)

    return trace_forms(ca, evaluate, what, shape, vectorized=True)


@dataclass
class TracedSystem:
    """The traced functions of one description.

    Attributes
    ----------
    n, m, r, k : int
    real_params : list of str
        Float parameters, in the order of the generated functions' ``p`` argument.
    bool_params : list of str
        Boolean parameters; variant ``c`` has bit i set when ``bool_params[i]`` is true.
    fixed_params : dict
        Integer and string parameters, traced at these (default) values.
    functions : dict
        ``{(id, variant): casadi.Function}``.
    present : set of str
        The function ids the description has.
    """

    n: int
    m: int
    r: int
    k: int
    real_params: list
    bool_params: list
    fixed_params: dict
    functions: dict = field(default_factory=dict)
    present: set = field(default_factory=set)


def trace_system(system) -> TracedSystem:
    """Trace every callback of a loaded :class:`~rise_cbf.rise_cbf_filter.system.SystemDescription`."""
    ca = import_casadi()
    n, m = system.n, system.m
    params = dict(system.params)
    real = [k for k, v in params.items() if isinstance(v, float)]
    bools = [k for k, v in params.items() if isinstance(v, bool)]
    fixed = {k: v for k, v in params.items() if k not in real and k not in bools}
    if len(bools) > MAX_BOOLS:
        raise TraceError(f"params: got {len(bools)} boolean parameters ({', '.join(bools)}), expected at most "
                         f"{MAX_BOOLS} (each doubles the traced variants)")
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", n)
    p = ca.SX.sym("p", len(real))
    r = int(len(system.barrier_value(system.sample_center, params)))
    k = 0
    if system.input_rows is not None:
        a_u, _ = system.input_rows(0.0, system.sample_center, params)
        k = int(np.atleast_2d(a_u).shape[0])
    out = TracedSystem(n, m, r, k, real, bools, fixed)
    for variant in range(2 ** len(bools)):
        values = dict(params)
        for j, name in enumerate(real):
            values[name] = p[j]
        for bit, name in enumerate(bools):
            values[name] = bool((variant >> bit) & 1)
        label = "" if not bools else " with " + ", ".join(f"{b}={bool((variant >> i) & 1)}" for i, b in
                                                          enumerate(bools))
        f = ca.SX.zeros(n, 1)
        if system.drift is not None:
            f = f + _trace(ca, system.drift, f"drift f(t, x, params){label}", t, x, values, (n, 1))
        if system.secondary_model is not None:
            f = f + _trace(ca, system.secondary_model, f"secondary_model(t, x, params){label}", t, x, values, (n, 1))
        exprs = {"F": f}
        if system.input_gain is not None:
            exprs["G"] = _trace(ca, system.input_gain, f"input_gain g(t, x, params){label}", t, x, values, (n, m))
        b = _trace(ca, system.barrier, f"barrier B(t, x, params){label}", t, x, values, (r, 1))
        exprs["B"] = b
        method = system.barrier_jacobian
        if callable(method):
            exprs["J"] = _trace(ca, method, f"barrier_jacobian(t, x, params){label}", t, x, values, (r, n))
        else:
            exprs["J"] = ca.densify(ca.reshape(ca.jacobian(b, x).T, -1, 1))
        if system.time_varying_barrier:
            if callable(system.barrier_time_derivative):
                exprs["DBDT"] = _trace(ca, system.barrier_time_derivative, f"barrier_time_derivative{label}", t, x,
                                       values, (r, 1))
            else:
                exprs["DBDT"] = ca.densify(ca.jacobian(b, t))
        if system.input_rows is not None:
            a_u, b_u = _trace_pair(ca, system.input_rows, f"input_rows(t, x, params){label}", t, x, values,
                                   (k, m), (k, 1))
            exprs["ROWS"] = ca.vertcat(a_u, b_u)
        if system.nominal is not None:
            exprs["NOM"] = _trace(ca, system.nominal, f"nominal(t, x, params){label}", t, x, values, (m, 1))
        for fid, expr in exprs.items():
            out.present.add(fid)
            out.functions[(fid, variant)] = ca.Function(f"nc_{fid.lower()}_{variant}", [t, x, p], [expr])
    verify_trace(system, out)
    return out


#: Relative tolerance of the traced functions against the Python callbacks (Jacobians given as a
#: method string are checked against central differences, to VERIFY_FD_RTOL).
VERIFY_RTOL = 1e-9
VERIFY_FD_RTOL = 1e-5


def verify_trace(system, traced: TracedSystem, n_points: int = 6, seed: int = 0) -> None:
    """Evaluate every traced function against the description's own callback on points of the
    sample box (two times, every boolean variant); a mismatch (e.g. ``np.asarray(x, dtype=float)``,
    which turns a symbol into NaN without an error) raises TraceError naming the callback."""
    rng = np.random.default_rng(seed)
    lo, up = np.asarray(system.sample_lower, float), np.asarray(system.sample_upper, float)
    points = [0.5 * (lo + up)] + [rng.uniform(lo, up) for _ in range(n_points - 1)]
    n, m, r, k = traced.n, traced.m, traced.r, traced.k
    for variant in range(2 ** len(traced.bool_params)):
        p = dict(system.params)
        for bit, name in enumerate(traced.bool_params):
            p[name] = bool((variant >> bit) & 1)
        pv = [p[name] for name in traced.real_params]
        label = "" if not traced.bool_params else " with " + ", ".join(
            f"{b}={p[b]}" for b in traced.bool_params)

        def reference(fid, tt, xx):
            if fid == "F":
                return np.asarray(system.known_drift(tt, xx, p), float).ravel(), "drift + secondary_model", VERIFY_RTOL
            if fid == "G":
                return np.asarray(system.gain(tt, xx, p), float).ravel(), "input_gain", VERIFY_RTOL
            if fid == "B":
                return system.barrier_value(xx, p, tt), "barrier", VERIFY_RTOL
            if fid == "J":
                rtol = VERIFY_RTOL if callable(system.barrier_jacobian) else VERIFY_FD_RTOL
                jac = system.jacobian(xx, p, tt) if callable(system.barrier_jacobian) else \
                    _central_jacobian(lambda z: system.barrier_value(z, p, tt), xx)
                return np.asarray(jac, float).ravel(), "barrier_jacobian", rtol
            if fid == "DBDT":
                rtol = VERIFY_RTOL if callable(system.barrier_time_derivative) else VERIFY_FD_RTOL
                return system.time_derivative(xx, p, tt), "barrier time derivative", rtol
            if fid == "ROWS":
                a_u, b_u = system.input_rows(tt, xx, p)
                return np.r_[np.asarray(a_u, float).ravel(), np.asarray(b_u, float).ravel()], "input_rows", VERIFY_RTOL
            return np.asarray(system.nominal(tt, xx, p), float).ravel(), "nominal", VERIFY_RTOL

        for fid in sorted(traced.present):
            fun = traced.functions[(fid, variant)]
            for tt in (0.0, 0.7):
                for xx in points:
                    try:
                        want, what, rtol = reference(fid, tt, xx.copy())
                    except Exception:  # noqa: BLE001 - the Python callback itself fails there: nothing to compare
                        continue
                    got = np.asarray(fun(tt, xx, pv), float).ravel()
                    ok = got.shape == want.shape and np.all(
                        (np.abs(got - want) <= rtol * (1.0 + np.abs(want))) | (np.isnan(want) & np.isnan(got)))
                    if not ok:
                        raise TraceError(
                            f"traced {what}{label} at t = {tt:g}, x = {xx.tolist()}: got {got.tolist()} from the "
                            f"CasADi trace, expected {want.tolist()} (the Python callback): the callback does "
                            "something the trace does not follow, typically np.asarray(x, dtype=float) or float(x[i]) "
                            "(a symbol becomes NaN or a constant), or a branch taken once for all x; " + TRACE_HINT)


def _central_jacobian(fun, x, rel_step=1e-6):
    cols = []
    for j in range(x.size):
        hh = rel_step * max(1.0, abs(x[j]))
        e = np.zeros_like(x)
        e[j] = hh
        cols.append((np.asarray(fun(x + e), float) - np.asarray(fun(x - e), float)) / (2.0 * hh))
    return np.stack(cols, axis=1)


def _trace_pair(ca, fun, what, t, x, p, shape_a, shape_b):
    try:
        with symbolic_mlp(), symbolic_builtins(fun):
            a_u, b_u = fun(t, x, p)
    except Exception as err:  # noqa: BLE001
        raise TraceError(f"cannot trace {what} with CasADi SX symbols ({type(err).__name__}: {err}); {TRACE_HINT}") \
            from None
    return to_sx(ca, a_u, shape_a, what + " A_u"), to_sx(ca, b_u, shape_b, what + " b_u")


# --- the model description of the Python FMU as C tables ------------------------------------
@dataclass
class Variable:
    name: str
    vr: int
    kind: str        # 'r', 'i', 'b', 's'
    causality: str
    variability: str
    start: object


_FMI3_KINDS = {"Float64": "r", "Int32": "i", "Boolean": "b", "String": "s"}


def read_variables(xml_text: str) -> list:
    """The variables of an FMI 2 or FMI 3 model description, in order."""
    root = ET.fromstring(xml_text)
    out = []
    fmi3 = root.get("fmiVersion", "").startswith("3")
    for sv in root.find("ModelVariables"):
        if fmi3:
            if sv.tag not in _FMI3_KINDS:
                raise TraceError(f"model description: got a {sv.tag} variable {sv.get('name')!r}, expected "
                                 f"{', '.join(_FMI3_KINDS)}")
            kind = _FMI3_KINDS[sv.tag]
            start = sv.get("start")
            if kind == "s":
                child = sv.find("Start")
                start = child.get("value") if child is not None else None
        else:
            kind = {"Real": "r", "Integer": "i", "Boolean": "b", "String": "s"}[sv[0].tag]
            start = sv[0].get("start")
        if kind == "r":
            start = float(start) if start is not None else 0.0
        elif kind == "i":
            start = int(start) if start is not None else 0
        elif kind == "b":
            start = start in ("true", "1")
        else:
            start = start if start is not None else ""
        out.append(Variable(sv.get("name"), int(sv.get("valueReference")), kind, sv.get("causality", "local"),
                            sv.get("variability", "continuous"), start))
    return out


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def _c_double(v: float) -> str:
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return repr(float(v))


def sample_step_of(xml_text: str) -> float:
    """The ``stepSize`` of a model description's ``DefaultExperiment``: the step the native
    controller computes its outputs at the start time with (``NC_SAMPLE_STEP``, as the Python
    FMU's :meth:`rise_cbf.rise_cbf_fmu.controller_core.ControllerCore.sample_start`), or
    :data:`rise_cbf.rise_cbf_fmu.controller_core.DEFAULT_SAMPLE_STEP` when it names none."""
    experiment = ET.fromstring(xml_text).find("DefaultExperiment")
    step = experiment.get("stepSize") if experiment is not None else None
    return DEFAULT_SAMPLE_STEP if step is None else float(step)


def model_header(system, traced: TracedSystem, variables: list, sample_step: float = DEFAULT_SAMPLE_STEP) -> str:
    """``model.h``: sizes, value references, start values, ranges of one description, and the
    step of the outputs at the start time (``NC_SAMPLE_STEP``)."""
    by_name = {v.name: v for v in variables}
    nvr = max(v.vr for v in variables) + 1

    def vr(name):
        if name not in by_name:
            raise TraceError(f"model description: got no variable {name!r}, expected the Python FMU's variables")
        return by_name[name].vr

    lines = ["/* Generated by rise_cbf.native_controller.generate: do not edit. */", "#ifndef NC_MODEL_H", "#define NC_MODEL_H",
             "#include <math.h>", ""]
    n, m, r, k = traced.n, traced.m, traced.r, traced.k
    has_box = bool(np.any(np.isfinite(system.input_lower)) or np.any(np.isfinite(system.input_upper)))
    defs = dict(NC_N=n, NC_M=m, NC_R=r, NC_K=k, NC_HAS_BOX=int(has_box), NC_NVR=nvr,
                NC_NREAL_P=len(traced.real_params), NC_NBOOL_P=len(traced.bool_params),
                NC_NVARIANT=2 ** len(traced.bool_params), NC_NVAR=len(variables),
                NC_HAS_NOMINAL_LAW=int(system.nominal is not None), NC_HAS_G=int("G" in traced.present),
                NC_TIME_VARYING=int("DBDT" in traced.present), NC_HAS_ROWS=int("ROWS" in traced.present))
    for key, value in defs.items():
        lines.append(f"#define {key} {value}")
    lines.append(f"#define NC_SYSTEM_NAME {_c_string(system.name)}")
    lines.append(f"#define NC_SAMPLE_STEP {_c_double(sample_step)}")
    time_vars = [v.vr for v in variables if v.causality == "independent"]
    lines.append(f"#define NC_VR_TIME {time_vars[0] if time_vars else -1}")
    for name in CONFIG_NAMES:
        lines.append(f"#define VR_{name.upper()} {vr(name)}")
    for name in SCALAR_OUTPUTS + INTEGER_OUTPUTS:
        lines.append(f"#define VR_{name.upper()} {vr(name)}")

    def array(cname, names):
        vals = ", ".join(str(vr(nm)) for nm in names) if names else "0"
        lines.append(f"static const int {cname}[{max(1, len(names))}] = {{{vals}}};")

    states, inputs = list(system.state_names), list(system.input_names)
    array("VR_X", states)
    array("VR_UNOM", [nominal_name(u) for u in inputs])
    array("VR_U", inputs)
    array("VR_XHAT", [f"x_hat[{i + 1}]" for i in range(n)])
    array("VR_DHAT", [f"d_hat[{i + 1}]" for i in range(n)])
    array("VR_FHAT", [f"f_hat[{i + 1}]" for i in range(n)])
    array("VR_B", [f"B[{i + 1}]" for i in range(r)])
    array("VR_REAL_P", traced.real_params)
    array("VR_BOOL_P", traced.bool_params)
    lo = [float(v) for v in system.input_lower]
    up = [float(v) for v in system.input_upper]
    lines.append(f"static const double NC_BOX_LO[{m}] = {{{', '.join(_c_double(v) for v in lo)}}};")
    lines.append(f"static const double NC_BOX_UP[{m}] = {{{', '.join(_c_double(v) for v in up)}}};")
    # every variable: vr, kind, causality, tunable, start values, name
    tunable = TUNABLE
    lines.append("typedef struct { int vr; char kind; char causality; char tunable; char config; double start_r; "
                 "int start_i; const char* start_s; const char* name; } nc_var_t;")
    rows = []
    for v in variables:
        caus = {"parameter": "p", "input": "i", "output": "o"}.get(v.causality, "l")
        start_r = _c_double(v.start) if v.kind == "r" else "0.0"
        start_i = int(v.start) if v.kind in ("i", "b") else 0
        start_s = _c_string(v.start) if v.kind == "s" else "0"
        rows.append(f"  {{{v.vr}, '{v.kind}', '{caus}', {int(v.name in tunable)}, {int(v.name in CONFIG_NAMES)}, "
                    f"{start_r}, {start_i}, {start_s}, {_c_string(v.name)}}}")
    lines.append(f"static const nc_var_t NC_VARS[{len(variables)}] = {{\n" + ",\n".join(rows) + "\n};")
    # ranges of the description's numeric parameters ("parameter 'c': got 0.0, expected a number > 0")
    rrows = [_range_row(vr(name), interval, "a number " + interval.text()) for name, interval in system.ranges.items()]
    lines.append("typedef struct { int vr; int has_lo; double lo; int lo_open; int has_up; double up; int up_open; "
                 "const char* text; } nc_range_t;")
    lines.append(f"#define NC_NRANGE {len(rrows)}")
    lines.append(f"static const nc_range_t NC_RANGES[{max(1, len(rrows))}] = {{\n"
                 + (",\n".join(rrows) if rrows else "  {0, 0, 0.0, 0, 0, 0.0, 0, 0}") + "\n};")
    lines += config_checks(vr)
    # integer / string parameters traced at their defaults
    frows = []
    for name, value in traced.fixed_params.items():
        if isinstance(value, str):
            frows.append(f"  {{{vr(name)}, 's', 0, {_c_string(value)}}}")
        else:
            frows.append(f"  {{{vr(name)}, 'i', {int(value)}, 0}}")
    lines.append("typedef struct { int vr; char kind; int value_i; const char* value_s; } nc_fixed_t;")
    lines.append(f"#define NC_NFIXED {len(frows)}")
    lines.append(f"static const nc_fixed_t NC_FIXED[{max(1, len(frows))}] = {{\n"
                 + (",\n".join(frows) if frows else "  {0, 0, 0, 0}") + "\n};")
    # the generated system functions
    lines.append("enum { " + ", ".join(f"NC_FUN_{f}" for f in FUNCTIONS) + " };")
    lines.append("int nc_sys_eval(int fun, int variant, double t, const double* x, const double* p, double* out);")
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def _range_row(vr: int, interval, text: str) -> str:
    lo, up = interval.lower, interval.upper
    return (f"  {{{vr}, {int(lo is not None)}, {_c_double(lo or 0.0)}, {int(interval.lower_open)}, "
            f"{int(up is not None)}, {_c_double(up or 0.0)}, {int(interval.upper_open)}, {_c_string(text)}}}")


def config_checks(vr) -> list:
    """The lines of ``model.h`` that state the configuration's checks, from the variable table,
    in its order (``c/filter.c`` runs them as :class:`rise_cbf.rise_cbf_filter.config.FilterConfig` does:
    every real finite, then the choices, then the ranges).

    Parameters
    ----------
    vr : callable
        The value reference of a variable name.
    """
    config = entries(2, causality="parameter", per=None)
    reals = [e.name for e in config if e.kind == "real"]
    lines = [f"#define NC_TUNABLE_TEXT {_c_string(', '.join(TUNABLE))}",
             f"#define NC_NCONFIG_REAL {len(reals)}",
             f"static const int NC_CONFIG_REAL_VR[{len(reals)}] = {{{', '.join(str(vr(n)) for n in reals)}}};"]
    choices = [e for e in config if e.choices]
    rows = []
    for row, e in enumerate(choices):
        if len(e.choices) > MAX_CHOICES:
            raise TraceError(f"variable table: got {len(e.choices)} choices of {e.name}, expected at most "
                             f"{MAX_CHOICES}")
        lines.append(f"#define NC_CHOICE_{e.name.upper()} {row}")
        lines += [f"#define NC_CHOICE_{e.name.upper()}_{c.upper()} {k}" for k, c in enumerate(e.choices)]
        rows.append(f"  {{{vr(e.name)}, {len(e.choices)}, {{{', '.join(_c_string(c) for c in e.choices)}}}, "
                    f"{_c_string(e.expected())}}}")
    lines.append(f"typedef struct {{ int vr; int n; const char* values[{MAX_CHOICES}]; const char* expected; }} "
                 "nc_choice_t;")
    lines.append(f"#define NC_NCONFIG_CHOICE {len(rows)}")
    lines.append(f"static const nc_choice_t NC_CONFIG_CHOICES[{len(rows)}] = {{\n" + ",\n".join(rows) + "\n};")
    ranged = [e for e in config if e.range is not None]
    lines.append(f"#define NC_NCONFIG_RANGE {len(ranged)}")
    lines.append(f"static const nc_range_t NC_CONFIG_RANGES[{len(ranged)}] = {{\n"
                 + ",\n".join(_range_row(vr(e.name), e.range, e.expected()) for e in ranged) + "\n};")
    lines.append(f"#define NC_CONFIG_MAX_SAMPLED_WINDOW {int(VARIABLES['sampled_window'].range.upper)}")
    return lines


def glue_source(traced: TracedSystem) -> str:
    """``sysglue.c``: nc_sys_eval dispatching to the CasADi-generated functions."""
    funs = traced.functions.values()
    sz_arg = max(f.sz_arg() for f in funs)
    sz_res = max(f.sz_res() for f in funs)
    sz_iw = max(max(f.sz_iw() for f in funs), 1)
    sz_w = max(max(f.sz_w() for f in funs), 1)
    lines = ["/* Generated by rise_cbf.native_controller.generate: do not edit. */", '#include "model.h"',
             '#include "sysfun.h"', "",
             "int nc_sys_eval(int fun, int variant, double t, const double* x, const double* p, double* out) {",
             f"  const casadi_real* arg[{sz_arg}]; casadi_real* res[{sz_res}];",
             f"  casadi_int iw[{sz_iw}]; casadi_real w[{sz_w}]; double p0 = 0.0;",
             "  arg[0] = &t; arg[1] = x; arg[2] = NC_NREAL_P ? p : &p0; res[0] = out;",
             "  switch (fun * NC_NVARIANT + variant) {"]
    for (fid, variant), f in sorted(traced.functions.items(), key=lambda kv: (FUNCTIONS.index(kv[0][0]), kv[0][1])):
        lines.append(f"    case NC_FUN_{fid} * NC_NVARIANT + {variant}: return {f.name()}(arg, res, iw, w, 0);")
    lines += ["    default: return -1;", "  }", "}", ""]
    return "\n".join(lines)


def write_sources(system, variables: list, out_dir: Path, sample_step: float = DEFAULT_SAMPLE_STEP) -> TracedSystem:
    """Trace ``system`` and write every C source of its native FMU into ``out_dir``
    (``sample_step``: :func:`model_header`'s).

    Returns
    -------
    TracedSystem
    """
    ca = import_casadi()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    traced = trace_system(system)
    cg = ca.CodeGenerator("sysfun.c", {"with_header": True, "casadi_int": "long long int"})
    for f in traced.functions.values():
        cg.add(f)
    cg.generate(str(out_dir) + "/")
    (out_dir / "model.h").write_text(model_header(system, traced, variables, sample_step))
    (out_dir / "sysglue.c").write_text(glue_source(traced))
    for src in C_DIR.iterdir():
        if src.suffix in (".c", ".h"):
            shutil.copy2(src, out_dir / src.name)
    return traced


#: The Python FMUs' tool annotation that names their Python runtime requirements
#: (rise_cbf.harness.build.bundle.ANNOTATION_TOOL): FMI 2 ``<VendorAnnotations><Tool name=...>``,
#: FMI 3 ``<Annotations><Annotation type=...>``.
PYTHON_TOOL = "rise-cbf-fmu"

#: The controller's generationTool.
CONTROLLER_GENERATION_TOOL = "rise-cbf native_controller (C, CasADi-generated system functions)"


def native_model_description(xml_text: str, guid: str, generation_tool: str = CONTROLLER_GENERATION_TOOL) -> str:
    """The Python FMU's model description (FMI 2 or 3) for its native build (the controller,
    the plants and the tracker): same variables, no Python.

    The Python runtime requirements (the :data:`PYTHON_TOOL` annotation: FMI 2 under
    ``VendorAnnotations``, FMI 3 under ``Annotations``) are dropped; other tool annotations,
    such as the sampled-output declaration (:mod:`rise_cbf.harness.fmi.output_timing`), are kept.
    ``guid`` is the FMI 2 GUID or the FMI 3 instantiation token. The native FMUs are
    co-simulation only: an FMI 3 model-exchange interface is dropped.
    """
    root = ET.fromstring(xml_text)
    fmi3 = root.get("fmiVersion", "").startswith("3")
    root.set("instantiationToken" if fmi3 else "guid", guid)
    root.set("generationTool", generation_tool)
    cs = root.find("CoSimulation")
    cs.set("needsExecutionTool", "false")
    cs.set("canBeInstantiatedOnlyOncePerProcess", "false")
    cs.set("canHandleVariableCommunicationStepSize", "true")
    if fmi3:
        cs.set("canGetAndSetFMUState", "true")
        cs.set("canSerializeFMUState", "true")
        me = root.find("ModelExchange")
        if me is not None:
            root.remove(me)
    else:
        cs.set("canNotUseMemoryManagementFunctions", "true")
        cs.set("canGetAndSetFMUstate", "true")
        cs.set("canSerializeFMUstate", "true")
    vendor = root.find("Annotations" if fmi3 else "VendorAnnotations")
    if vendor is not None:
        for tool in list(vendor):
            if tool.get("type" if fmi3 else "name") == PYTHON_TOOL:
                vendor.remove(tool)
        if len(vendor) == 0:
            root.remove(vendor)
    ET.indent(root, "\t")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


__all__ = ["TraceError", "TracedSystem", "trace_system", "write_sources", "read_variables", "model_header", "sample_step_of",
           "native_model_description", "symbolic_mlp", "PYTHON_TOOL"]
