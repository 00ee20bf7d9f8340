"""Native (C) plant and tracker FMUs: no Python at run time (issue 14).

:func:`build_native_plant` builds an FMI 2 or FMI 3 co-simulation FMU in C from a library
:class:`~rise_cbf.plants.plant_model.PlantModel` (``"module.path:ATTRIBUTE"``). Its variables are the
Python plant FMU's of the same FMI version (:func:`rise_cbf.harness.build.plants.build_plant_fmu`, built
into a temporary folder only to read its ``modelDescription.xml``: names, value references,
causalities, start values, units, ranges, documentation texts; FMI 3 adds the independent
``time`` and the ``der(<state>)`` locals), with a new GUID (FMI 3: instantiation token),
``needsExecutionTool="false"``, FMU state get/set/serialize, and the Python runtime
requirements removed (FMI 3: also the model-exchange interface: the native FMI 3 plant is
co-simulation only). The model's ``dynamics`` and ``disturbance`` are traced with CasADi SX symbols at
build time (as :mod:`rise_cbf.native_controller.generate` traces a description; parameters are
symbols, so they can be set at run time) and written as C by CasADi's code generator; each
trace is checked numerically against the Python callback at sample points (a trace that
silently differs is an error; the tracing is :mod:`casadi_trace`, shared with the controller's
generator). The hand-written model ``fmu_src/native_plant/c/plant_core.c`` repeats
:mod:`rise_cbf.plants.fmu.core`: ``'euler'`` one Euler step per communication step, ``'rk4'``
``substeps`` RK4 steps, in the Python code's operation order. Its hooks for the FMI glue
(:mod:`fmi_glue`, the same for every native FMU) are ``fmu_src/native_plant/c/plant_hooks.c``,
for FMI 2 and FMI 3 alike; the generated ``model.h`` holds what differs (the variable table).
Both versions share this module's tracing, header generation and the toolchain's build
(:mod:`rise_cbf.harness.build.native_toolchain`).

:func:`build_native_tracker` builds the spiral tracker (:mod:`rise_cbf.plants.fmu.spiral_tracker`) in C
(``fmu_src/native_plant/c/tracker.c``, the math of :mod:`rise_cbf.plants.models.paper_example` and its
hooks), with the Python tracker FMU's variables and its sampled-output declaration
(:mod:`rise_cbf.harness.fmi.output_timing`).

The model identifiers are the Python FMUs'; the files are ``<identifier>_native.fmu``
(FMI 3: the identifier is ``<name>Fmi3``, so ``<name>Fmi3_native.fmu``, beside the FMI 2
``<name>_native.fmu`` in one folder). The tracker is FMI 2 only.
"""
from __future__ import annotations

import contextlib
import shutil
import tempfile
import uuid
import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from rise_cbf.casadi_trace import TraceError, as_objects, import_casadi, symbolic_builtins, trace_forms
from rise_cbf.native_controller.generate import native_model_description, read_variables
from rise_cbf.native_plant import C_DIR

from rise_cbf.harness.build.cache import cached_build
from rise_cbf.harness.build.native_toolchain import (NativeBuildError, c_compiler, compile_and_pack, copy_glue, cross_platforms,
                                            with_platforms)
from rise_cbf.harness.build.plants import build_plant_fmu
from rise_cbf.harness.build.paper_fmus import FMU_SOURCES
from rise_cbf.plants.plant_model import resolve_model
from rise_cbf.plants.models.paper_example import SPIRAL_MAX_RADIUS, SPIRAL_RATE
from rise_cbf.harness.fmi.output_timing import outputs_are_sampled
from rise_cbf.harness.fmi.output_timing import declare_sampled_outputs


#: The hand-written C of a plant: the model and its hooks for the FMI glue.
PLANT_SOURCES = ("plant_core.h", "plant_core.c", "plant_hooks.c")

#: The spiral tracker's (the math and its hooks).
TRACKER_SOURCES = ("tracker.c",)


# --- tracing -----------------------------------------------------------------------------

@contextlib.contextmanager
def _object_asarray(ca):
    """While active, ``np.asarray(a, dtype=float)`` of an object array (or list) holding SX
    entries returns it as an object array instead of NaN (``make_linear_plant`` wraps the
    model error so)."""
    inner = np.asarray

    def has_sx(a):
        return (isinstance(a, (list, tuple)) and any(isinstance(e, ca.SX) for e in a)) or \
            (isinstance(a, np.ndarray) and a.dtype == object and any(isinstance(e, ca.SX) for e in a.reshape(-1)))

    def asarray(a, *args, **kwargs):
        if has_sx(a):
            return np.array(list(a.reshape(-1)) if isinstance(a, np.ndarray) else list(a), dtype=object)
        return inner(a, *args, **kwargs)

    np.asarray = asarray
    try:
        yield
    finally:
        np.asarray = inner


def _trace_callback(ca, fun, what, t, x, u, p_dict, n):
    """``fun(t, x, u, params)`` on SX symbols as a dense (n, 1) SX; x, u as columns, else as object arrays."""
    def evaluate(objects):
        with symbolic_builtins(fun), _object_asarray(ca):
            if objects:
                return fun(t, as_objects(x), as_objects(u), dict(p_dict))
            return fun(t, x, u, dict(p_dict))

    return trace_forms(ca, evaluate, what, (n, 1), arguments="x, u")


def _paper_f_k(x):
    """rise_cbf.plants.models.paper_example.f_k on symbols (its float() calls do not trace), same operation order."""
    x1, x2 = x[0], x[1]
    sech2 = 1.0 / np.cosh(x1) ** 2
    return [np.cos(x1) * np.sin(x2) * np.tanh(x2) + sech2, sech2]


def _paper_dynamics(t, x, u, params):
    f1, f2 = _paper_f_k(x)
    return [f1 + u[0], f2 + u[1]]


def _paper_disturbance(t, x, u, params):
    return _paper_f_k(x)


#: Traceable forms of library callbacks that CasADi cannot trace as written (``float(x[i])``),
#: by model reference: (dynamics, disturbance). They are verified against the originals like
#: every trace.
TRACEABLE_FORMS = {"rise_cbf.plants.models.paper:PAPER_PLANT": (_paper_dynamics, _paper_disturbance)}


def trace_plant(model, model_ref: str = ""):
    """CasADi functions ``plant_F(t, x, u, p)`` (the dynamics) and ``plant_D(t, x, u, p)`` (the
    ground truth) of a :class:`PlantModel`; ``p`` holds ``model.params`` in their order.
    A model listed in :data:`TRACEABLE_FORMS` is traced from its listed forms."""
    ca = import_casadi()
    names = list(model.params)
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", model.n)
    u = ca.SX.sym("u", model.m)
    p = ca.SX.sym("p", max(len(names), 1))
    p_dict = {name: p[i] for i, name in enumerate(names)}
    dynamics, disturbance = TRACEABLE_FORMS.get(model_ref, (model.dynamics, model.disturbance))
    f = _trace_callback(ca, dynamics, f"{model.name}.dynamics", t, x, u, p_dict, model.n)
    d = _trace_callback(ca, disturbance, f"{model.name}.disturbance", t, x, u, p_dict, model.n)
    return (ca.Function("plant_F", [t, x, u, p], [f], ["t", "x", "u", "p"], ["xdot"]),
            ca.Function("plant_D", [t, x, u, p], [d], ["t", "x", "u", "p"], ["d"]))


def verify_plant_trace(model, functions, n_points: int = 8, seed: int = 0, rtol: float = 1e-9) -> None:
    """Evaluate the traced functions against the Python callbacks at random points around x0."""
    rng = np.random.default_rng(seed)
    names = list(model.params)
    p = {k: float(v) for k, v in model.params.items()}
    pv = np.array([p[k] for k in names] or [0.0])
    for k in range(n_points):
        t = float(rng.uniform(0.0, 10.0))
        x = np.asarray(model.x0, dtype=float) + rng.uniform(-1.0, 1.0, model.n)
        u = rng.uniform(-1.0, 1.0, model.m)
        for fun, py, what in ((functions[0], model.dynamics, "dynamics"), (functions[1], model.disturbance,
                                                                            "disturbance")):
            want = np.asarray(py(t, x.copy(), u.copy(), dict(p)), dtype=float).reshape(-1)
            got = np.asarray(fun(t, x, u, pv)).reshape(-1)
            if not np.allclose(got, want, rtol=rtol, atol=rtol):
                raise TraceError(f"{model.name}.{what}: the CasADi trace gives {got.tolist()} at t = {t}, x = "
                                 f"{x.tolist()}, u = {u.tolist()}, the Python callback {want.tolist()} (a construct "
                                 "the trace turned into a constant or NaN?)")


# --- model descriptions ------------------------------------------------------------------

def _python_plant_description(model_ref: str, fmi_version: int = 2) -> str:

    with tempfile.TemporaryDirectory(prefix="rise_cbf_native_plant_md_") as tmp:
        path = build_plant_fmu(model_ref, Path(tmp), fmi_version=fmi_version)
        with zipfile.ZipFile(path) as z:
            return z.read("modelDescription.xml").decode("utf-8")


def _python_tracker_description() -> str:

    with tempfile.TemporaryDirectory(prefix="rise_cbf_native_tracker_md_") as tmp:
        path = FMU_SOURCES["tracker"].build(Path(tmp))
        with zipfile.ZipFile(path) as z:
            return z.read("modelDescription.xml").decode("utf-8")


def native_description(xml_text: str, guid: str, what: str) -> str:
    """The Python FMU's model description (FMI 2 or 3) for its native build ``what`` ('plant' or
    'tracker'): :func:`rise_cbf.native_controller.generate.native_model_description` (the one the native
    controller uses too) with this build's generationTool."""
    tool = f"rise-cbf native {what} (C{', CasADi-generated functions' if what == 'plant' else ''})"
    return native_model_description(xml_text, guid, tool)


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def _c_double(v: float) -> str:
    v = float(v)
    if v != v:
        return "NAN"
    if v in (float("inf"), float("-inf")):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return repr(v)


def plant_header(model, xml_text: str) -> str:
    """``model.h`` of a native plant: sizes, the variable table by value reference, starts, ranges."""
    variables = read_variables(xml_text)
    by_vr = {v.vr: v for v in variables}
    nvar = max(by_vr) + 1
    if sorted(by_vr) != list(range(nvar)):
        raise NativeBuildError(f"plant {model.name}: value references {sorted(by_vr)}, expected 0 .. n - 1")
    names = list(model.params)
    role_of = {}
    for i, name in enumerate(model.input_names):
        role_of[name] = ("u", i)
    for i, name in enumerate(model.state_names):
        role_of[name] = ("x", i)
    for i in range(model.n):
        role_of[f"d_true[{i + 1}]"] = ("d", i)
        role_of[f"x0[{i + 1}]"] = ("0", i)
    for i, name in enumerate(names):
        role_of[name] = ("p", i)
    role_of["integrator"] = ("I", 0)
    role_of["substeps"] = ("S", 0)
    if any(v.name == "time" for v in variables):  # FMI 3: the independent variable and der(<state>)
        role_of["time"] = ("t", 0)
        for i, name in enumerate(model.state_names):
            role_of[f"der({name})"] = ("D", i)
    start = {v.name: v.start for v in variables}
    rows = []
    for vr in range(nvar):
        v = by_vr[vr]
        if v.name not in role_of:
            raise NativeBuildError(f"plant {model.name}: variable {v.name!r} of the Python FMU has no native "
                                   "counterpart")
        role, index = role_of[v.name]
        kind = {"r": "r", "i": "i", "b": "B", "s": "s"}[v.kind]
        rows.append(f"    {{{_c_string(v.name)}, {vr}, '{kind}', '{role}', {index}}},")
    npar = len(names)
    pad = lambda seq: seq if seq else ["0"]  # noqa: E731
    ranges = [model.ranges.get(k) for k in names]
    lines = [
        "/* Generated by rise_cbf.harness.build.native_plants: do not edit. */",
        "#ifndef NP_MODEL_H", "#define NP_MODEL_H", "#include <math.h>",
        f"#define NP_N {model.n}", f"#define NP_M {model.m}", f"#define NP_NP {npar}", f"#define NP_NVAR {nvar}",
        # FMI 3 lists der(<state>) for every state: fmi3GetNumberOfContinuousStates reports them
        f"#define NP_CONTINUOUS_STATES {model.n if 'time' in role_of else 0}",
        "typedef struct { const char* name; int vr; char kind; char role; int index; } np_var_t;",
        "static const np_var_t NP_VARS[NP_NVAR] = {", *rows, "};",
        "static const double NP_X0_START[NP_N] = {"
        + ", ".join(_c_double(start[f"x0[{i + 1}]"]) for i in range(model.n)) + "};",
        "static const double NP_P_START[] = {" + ", ".join(pad([_c_double(start[k]) for k in names])) + "};",
        "static const char* NP_P_NAME[] = {" + ", ".join(pad([_c_string(k) for k in names])) + "};",
        "static const char* NP_INPUT_NAME[] = {" + ", ".join(_c_string(k) for k in model.input_names) + "};",
        f"static const char* NP_INTEGRATOR_START = {_c_string(str(start['integrator']))};",
        f"static const int NP_SUBSTEPS_START = {int(start['substeps'])};",
        "static const int NP_P_HAS_RANGE[] = {" + ", ".join(pad([str(int(r is not None)) for r in ranges])) + "};",
        "static const int NP_P_HAS_LO[] = {"
        + ", ".join(pad([str(int(r is not None and r.lower is not None)) for r in ranges])) + "};",
        "static const int NP_P_HAS_HI[] = {"
        + ", ".join(pad([str(int(r is not None and r.upper is not None)) for r in ranges])) + "};",
        "static const double NP_P_LO[] = {"
        + ", ".join(pad([_c_double(r.lower) if r is not None and r.lower is not None else "0" for r in ranges])) + "};",
        "static const double NP_P_HI[] = {"
        + ", ".join(pad([_c_double(r.upper) if r is not None and r.upper is not None else "0" for r in ranges])) + "};",
        "static const int NP_P_LO_OPEN[] = {"
        + ", ".join(pad([str(int(r is not None and r.lower_open)) for r in ranges])) + "};",
        "static const int NP_P_HI_OPEN[] = {"
        + ", ".join(pad([str(int(r is not None and r.upper_open)) for r in ranges])) + "};",
        "static const char* NP_P_RANGE_TEXT[] = {"
        + ", ".join(pad([_c_string(r.text() if r is not None else "") for r in ranges])) + "};",
        "#endif", "",
    ]
    return "\n".join(lines)


def _plant_glue(functions) -> str:
    sz_arg = max(f.sz_arg() for f in functions)
    sz_res = max(f.sz_res() for f in functions)
    sz_iw = max(max(f.sz_iw() for f in functions), 1)
    sz_w = max(max(f.sz_w() for f in functions), 1)
    return "\n".join([
        "/* Generated by rise_cbf.harness.build.native_plants: do not edit. */",
        '#include "plantfun.h"', "",
        "int np_eval(int which, double t, const double* x, const double* u, const double* p, double* out) {",
        f"  const casadi_real* arg[{sz_arg}]; casadi_real* res[{sz_res}];",
        f"  casadi_int iw[{sz_iw}]; casadi_real w[{sz_w}];",
        "  arg[0] = &t; arg[1] = x; arg[2] = u; arg[3] = p; res[0] = out;",
        "  return which == 0 ? plant_F(arg, res, iw, w, 0) : plant_D(arg, res, iw, w, 0);",
        "}", "",
    ])


def _copy_sources(src: Path, names, fmi_version: int) -> None:
    """The model's hand-written C and the FMI glue of its version into ``src``."""
    for name in names:
        shutil.copy2(C_DIR / name, src / name)
    copy_glue(src, fmi_version)


@cached_build(toolchain=c_compiler)
def build_native_plant(model_ref: str, out_dir, fmi_version: int = 2, platforms=None) -> Path:
    """Build ``<out_dir>/<identifier>_native.fmu``, the C co-simulation FMU of the PlantModel
    ``model_ref``, with the Python plant FMU's variables of that FMI version; return its path.

    ``fmi_version`` 2: the identifier is the model's name (``PaperPlant_native.fmu``); 3: the
    Python FMI 3 plant's ``<name>Fmi3`` (``PaperPlantFmi3_native.fmu``), co-simulation only
    (the Python FMI 3 plant also offers model exchange). ``platforms``: as for
    :func:`rise_cbf.harness.build.native_controller.build_native_controller` (default: the host's alone).

    Raises
    ------
    NativeBuildError
        ``fmi_version`` other than 2 or 3, no compiler, a compile error, another platform.
    rise_cbf.native_controller.generate.TraceError
        A callback CasADi cannot trace, or a trace that differs from the Python callback.
    """
    if fmi_version not in (2, 3):
        raise NativeBuildError(f"fmi_version: got {fmi_version!r}, expected 2 or 3 (the native plant is "
                               "co-simulation only)")
    c_compiler()  # before any tracing or building: NativeBuildError saying what to install
    cross = cross_platforms(platforms, fmi_version)
    if cross is not None:  # the host's build (cached), then the other binaries from its sources/
        return with_platforms(build_native_plant(model_ref, out_dir, fmi_version), cross)

    ca = import_casadi()
    model = resolve_model(model_ref)
    functions = trace_plant(model, model_ref)
    verify_plant_trace(model, functions)
    xml_python = _python_plant_description(model_ref, fmi_version)
    identifier = ET.fromstring(xml_python).find("CoSimulation").get("modelIdentifier")
    guid = "{" + str(uuid.uuid4()) + "}"
    with tempfile.TemporaryDirectory(prefix="rise_cbf_native_plant_") as tmp:
        root = Path(tmp) / "fmu"
        src = root / "sources"
        src.mkdir(parents=True)
        cg = ca.CodeGenerator("plantfun.c", {"with_header": True, "casadi_int": "long long int"})
        for f in functions:
            cg.add(f)
        cg.generate(str(src) + "/")
        (src / "model.h").write_text(plant_header(model, xml_python))
        (src / "plantglue.c").write_text(_plant_glue(functions))
        _copy_sources(src, PLANT_SOURCES, fmi_version)
        return compile_and_pack(root, identifier, guid, native_description(xml_python, guid, "plant"),
                                Path(out_dir) / f"{identifier}_native.fmu", fmi_version)


def tracker_header(xml_text: str) -> str:
    """``tracker.h``: the tracker's variable table and start values, the spiral's constants."""

    variables = read_variables(xml_text)
    start = {v.name: v.start for v in variables}
    rows = []
    for v in variables:
        if v.name == "gain":
            role, index = "g", 0
        else:
            base, _, rest = v.name.partition("[")
            role = {"x": "x", "u_nom": "u", "xd": "d"}.get(base)
            if role is None or not rest.endswith("]"):
                raise NativeBuildError(f"tracker: variable {v.name!r} of the Python FMU has no native counterpart")
            index = int(rest[:-1]) - 1
        rows.append(f"    {{{v.vr}, '{role}', {index}}},")
    return "\n".join([
        "/* Generated by rise_cbf.harness.build.native_plants: do not edit. */",
        "#ifndef TR_TRACKER_H", "#define TR_TRACKER_H",
        f"#define TR_NVAR {len(variables)}",
        f"#define TR_SPIRAL_RATE {_c_double(SPIRAL_RATE)}",
        f"#define TR_SPIRAL_MAX_RADIUS {_c_double(SPIRAL_MAX_RADIUS)}",
        "typedef struct { int vr; char role; int index; } tr_var_t;",
        "static const tr_var_t TR_VARS[TR_NVAR] = {", *rows, "};",
        f"static const double TR_GAIN_START = {_c_double(start['gain'])};",
        f"static const double TR_X_START[2] = {{{_c_double(start['x[1]'])}, {_c_double(start['x[2]'])}}};",
        f"static const double TR_U_START[2] = {{{_c_double(start['u_nom[1]'])}, {_c_double(start['u_nom[2]'])}}};",
        f"static const double TR_XD_START[2] = {{{_c_double(start['xd[1]'])}, {_c_double(start['xd[2]'])}}};",
        "#endif", "",
    ])


@cached_build(toolchain=c_compiler)
def build_native_tracker(out_dir, platforms=None) -> Path:
    """Build ``<out_dir>/SpiralTracker_native.fmu``, the C spiral tracker (FMI 2 co-simulation)
    with the Python tracker FMU's variables and its sampled-output declaration; return its path.
    ``platforms``: as for :func:`rise_cbf.harness.build.native_controller.build_native_controller` (FMI 2:
    ``linux64``, ``win64``)."""

    c_compiler()  # before building anything: NativeBuildError saying what to install
    cross = cross_platforms(platforms, 2)
    if cross is not None:  # the host's build (cached), then the other binaries from its sources/
        return with_platforms(build_native_tracker(out_dir), cross)
    xml_python = _python_tracker_description()
    identifier = ET.fromstring(xml_python).find("CoSimulation").get("modelIdentifier")
    guid = "{" + str(uuid.uuid4()) + "}"
    xml = native_description(xml_python, guid, "tracker")
    if not outputs_are_sampled(xml.encode("utf-8")):  # the Python FMU's declaration must survive

        root = ET.fromstring(xml)
        declare_sampled_outputs(root)
        ET.indent(root, "\t")
        xml = '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    with tempfile.TemporaryDirectory(prefix="rise_cbf_native_tracker_") as tmp:
        root = Path(tmp) / "fmu"
        src = root / "sources"
        src.mkdir(parents=True)
        (src / "tracker.h").write_text(tracker_header(xml_python))
        _copy_sources(src, TRACKER_SOURCES, 2)
        return compile_and_pack(root, identifier, guid, xml, Path(out_dir) / f"{identifier}_native.fmu", 2)


__all__ = ["build_native_plant", "build_native_tracker", "trace_plant", "verify_plant_trace",
           "native_description"]
