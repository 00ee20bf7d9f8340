"""Native (C) plant and tracker FMUs: no Python at run time (issue 14).

:func:`build_native_plant` builds an FMI 2 or FMI 3 co-simulation FMU in C from a library
:class:`~plants.plant_model.PlantModel` (``"module.path:ATTRIBUTE"``). Its variables are the
Python plant FMU's of the same FMI version (:func:`harness.build.plants.build_plant_fmu`, built
into a temporary folder only to read its ``modelDescription.xml``: names, value references,
causalities, start values, units, ranges, documentation texts; FMI 3 adds the independent
``time`` and the ``der(<state>)`` locals), with a new GUID (FMI 3: instantiation token),
``needsExecutionTool="false"``, FMU state get/set/serialize, and the Python runtime
requirements removed (FMI 3: also the model-exchange interface: the native FMI 3 plant is
co-simulation only). The model's ``dynamics`` and ``disturbance`` are traced with CasADi SX symbols at
build time (as :mod:`native_controller.generate` traces a description; parameters are
symbols, so they can be set at run time) and written as C by CasADi's code generator; each
trace is checked numerically against the Python callback at sample points (a trace that
silently differs is an error). The hand-written model ``fmu_src/native_plant/c/plant_core.h``
repeats :mod:`plants.fmu.core`: ``'euler'`` one Euler step per communication step, ``'rk4'``
``substeps`` RK4 steps, in the Python code's operation order. Its FMI facades are
``fmu_src/native_plant/c/plant_fmi2.c`` (with the FMI 2 code it shares with the tracker and the
native controller, ``fmu_src/native_controller/c/nc_fmi2_common.h``) and
``fmu_src/native_plant/c/plant_fmi3.c`` (with the FMI 3 code it shares with the native FMI 3
controller, ``nc_fmi3_common.h``); both common headers and the model include the
version-independent ``nc_fmi_common.h``. Both versions share this module's tracing, header
generation and packing.

:func:`build_native_tracker` builds the spiral tracker (:mod:`plants.fmu.spiral_tracker`) in C
(``fmu_src/native_plant/c/tracker_fmi2.c``, the math of :mod:`plants.models.paper_example`), with
the Python tracker FMU's variables and its sampled-output declaration
(:mod:`harness.fmi.output_timing`).

The model identifiers are the Python FMUs'; the files are ``<identifier>_native.fmu``
(FMI 3: the identifier is ``<name>Fmi3``, so ``<name>Fmi3_native.fmu``, beside the FMI 2
``<name>_native.fmu`` in one folder). The tracker is FMI 2 only.
"""
from __future__ import annotations

import contextlib
import subprocess
import tempfile
import uuid
import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from native_controller.generate import C_DIR as NATIVE_CONTROLLER_C, native_model_description
from native_plant import C_DIR as NATIVE_PLANT_C

from harness.build.cache import cached_build
from harness.build.native_archive import pack_fmu
from harness.build.native_controller import CFLAGS, NativeBuildError, c_compiler, fmi_headers, platform_folder


#: The hand-written C of the native plant and tracker.
C_DIR = NATIVE_PLANT_C

#: The FMI 2 wrapper code the native plant and tracker share with the native controller
#: (header-only, included by plant_fmi2.c and tracker_fmi2.c; copied into every FMU's sources/).
FMI2_COMMON = NATIVE_CONTROLLER_C / "nc_fmi2_common.h"

#: Its FMI 3 twin, shared with the native FMI 3 controller (included by plant_fmi3.c).
FMI3_COMMON = NATIVE_CONTROLLER_C / "nc_fmi3_common.h"

#: The version-independent helpers both common headers and the plant model include.
FMI_COMMON = NATIVE_CONTROLLER_C / "nc_fmi_common.h"

#: The plant model both plant wrappers include (plants/fmu/core.py in C).
PLANT_CORE = NATIVE_PLANT_C / "plant_core.h"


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
    from native_controller.generate import TraceError, _HINT, _to_sx, symbolic_builtins

    errors = []
    for form in ("column", "object array"):
        if form == "column":
            xx, uu = x, u
        else:
            xx = np.array([x[i] for i in range(x.shape[0])], dtype=object)
            uu = np.array([u[i] for i in range(u.shape[0])], dtype=object)
        try:
            with symbolic_builtins(fun), _object_asarray(ca):
                value = fun(t, xx, uu, dict(p_dict))
            return _to_sx(ca, value, (n, 1), what)
        except TraceError:
            raise
        except Exception as err:  # noqa: BLE001 - reported with the construct
            errors.append(f"{type(err).__name__}: {err}".strip().splitlines()[0][:300])
    raise TraceError(f"cannot trace {what} with CasADi SX symbols (x, u as SX columns: {errors[0]}; as object arrays "
                     f"of SX: {errors[1]}); {_HINT}")


def _paper_f_k(x):
    """plants.models.paper_example.f_k on symbols (its float() calls do not trace), same operation order."""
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
TRACEABLE_FORMS = {"plants.models.paper:PAPER_PLANT": (_paper_dynamics, _paper_disturbance)}


def trace_plant(model, model_ref: str = ""):
    """CasADi functions ``plant_F(t, x, u, p)`` (the dynamics) and ``plant_D(t, x, u, p)`` (the
    ground truth) of a :class:`PlantModel`; ``p`` holds ``model.params`` in their order.
    A model listed in :data:`TRACEABLE_FORMS` is traced from its listed forms."""
    from native_controller.generate import _casadi

    ca = _casadi()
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
    from native_controller.generate import TraceError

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
    from harness.build.plants import build_plant_fmu

    with tempfile.TemporaryDirectory(prefix="rise_cbf_native_plant_md_") as tmp:
        path = build_plant_fmu(model_ref, Path(tmp), fmi_version=fmi_version)
        with zipfile.ZipFile(path) as z:
            return z.read("modelDescription.xml").decode("utf-8")


def _python_tracker_description() -> str:
    from harness.build.paper_fmus import FMU_SOURCES

    with tempfile.TemporaryDirectory(prefix="rise_cbf_native_tracker_md_") as tmp:
        path = FMU_SOURCES["tracker"].build(Path(tmp))
        with zipfile.ZipFile(path) as z:
            return z.read("modelDescription.xml").decode("utf-8")


def native_description(xml_text: str, guid: str, what: str) -> str:
    """The Python FMU's model description (FMI 2 or 3) for its native build ``what`` ('plant' or
    'tracker'): :func:`native_controller.generate.native_model_description` (the one the native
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


def _variables(xml_text: str) -> list:
    from native_controller.generate import read_variables

    return read_variables(xml_text)


def plant_header(model, xml_text: str) -> str:
    """``model.h`` of a native plant: sizes, the variable table by value reference, starts, ranges."""
    variables = _variables(xml_text)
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
        "/* Generated by harness.build.native_plants: do not edit. */",
        "#ifndef NP_MODEL_H", "#define NP_MODEL_H", "#include <math.h>",
        f"#define NP_N {model.n}", f"#define NP_M {model.m}", f"#define NP_NP {npar}", f"#define NP_NVAR {nvar}",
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
        "/* Generated by harness.build.native_plants: do not edit. */",
        '#include "plantfun.h"', "",
        "int np_eval(int which, double t, const double* x, const double* u, const double* p, double* out) {",
        f"  const casadi_real* arg[{sz_arg}]; casadi_real* res[{sz_res}];",
        f"  casadi_int iw[{sz_iw}]; casadi_real w[{sz_w}];",
        "  arg[0] = &t; arg[1] = x; arg[2] = u; arg[3] = p; res[0] = out;",
        "  return which == 0 ? plant_F(arg, res, iw, w, 0) : plant_D(arg, res, iw, w, 0);",
        "}", "",
    ])


def _compile_and_pack(root: Path, sources: list, identifier: str, guid_macro: str, guid: str, xml: str,
                      out_path: Path, fmi_version: int = 2) -> Path:
    cc = c_compiler()
    headers = fmi_headers()
    binary = root / "binaries" / platform_folder(fmi_version) / f"{identifier}.so"
    binary.parent.mkdir(parents=True, exist_ok=True)
    src = root / "sources"
    cmd = [cc, *CFLAGS, f"-I{src}", f"-I{headers}", "-DCASADI_SYMBOL_EXPORT=", f'-D{guid_macro}="{guid}"',
           "-o", str(binary), *[str(s) for s in sources], "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"gcc failed ({proc.returncode}) building {identifier}:\n{proc.stderr[-6000:]}")
    (root / "modelDescription.xml").write_text(xml, encoding="utf-8")
    return pack_fmu(root, out_path)


#: The hand-written wrapper of each FMI version and the shared headers it includes (copied
#: into the FMU's sources/ beside it).
_PLANT_WRAPPERS = {2: ("plant_fmi2.c", (PLANT_CORE, FMI2_COMMON, FMI_COMMON)),
                   3: ("plant_fmi3.c", (PLANT_CORE, FMI3_COMMON, FMI_COMMON))}


def _copy_headers(src: Path, headers) -> None:
    for header in headers:
        (src / header.name).write_text(header.read_text())


@cached_build(toolchain=c_compiler)
def build_native_plant(model_ref: str, out_dir, fmi_version: int = 2) -> Path:
    """Build ``<out_dir>/<identifier>_native.fmu``, the C co-simulation FMU of the PlantModel
    ``model_ref``, with the Python plant FMU's variables of that FMI version; return its path.

    ``fmi_version`` 2: the identifier is the model's name (``PaperPlant_native.fmu``); 3: the
    Python FMI 3 plant's ``<name>Fmi3`` (``PaperPlantFmi3_native.fmu``), co-simulation only
    (the Python FMI 3 plant also offers model exchange).

    Raises
    ------
    NativeBuildError
        ``fmi_version`` other than 2 or 3, no compiler, a compile error, another platform.
    native_controller.generate.TraceError
        A callback CasADi cannot trace, or a trace that differs from the Python callback.
    """
    if fmi_version not in _PLANT_WRAPPERS:
        raise NativeBuildError(f"fmi_version: got {fmi_version!r}, expected 2 or 3 (the native plant is "
                               "co-simulation only)")
    c_compiler()  # before any tracing or building: NativeBuildError saying what to install
    from native_controller.generate import _casadi
    from plants.plant_model import resolve_model

    ca = _casadi()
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
        wrapper, headers = _PLANT_WRAPPERS[fmi_version]
        (src / wrapper).write_text((C_DIR / wrapper).read_text())
        _copy_headers(src, headers)
        sources = sorted(src.glob("*.c"))
        return _compile_and_pack(root, sources, identifier, "NP_GUID", guid,
                                 native_description(xml_python, guid, "plant"),
                                 Path(out_dir) / f"{identifier}_native.fmu", fmi_version)


def tracker_header(xml_text: str) -> str:
    """``tracker.h``: the tracker's variable table and start values, the spiral's constants."""
    from plants.models.paper_example import SPIRAL_MAX_RADIUS, SPIRAL_RATE

    variables = _variables(xml_text)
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
        "/* Generated by harness.build.native_plants: do not edit. */",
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
def build_native_tracker(out_dir) -> Path:
    """Build ``<out_dir>/SpiralTracker_native.fmu``, the C spiral tracker (FMI 2 co-simulation)
    with the Python tracker FMU's variables and its sampled-output declaration; return its path."""
    from harness.fmi.output_timing import outputs_are_sampled

    c_compiler()  # before building anything: NativeBuildError saying what to install
    xml_python = _python_tracker_description()
    identifier = ET.fromstring(xml_python).find("CoSimulation").get("modelIdentifier")
    guid = "{" + str(uuid.uuid4()) + "}"
    xml = native_description(xml_python, guid, "tracker")
    if not outputs_are_sampled(xml.encode("utf-8")):  # the Python FMU's declaration must survive
        from harness.fmi.output_timing import declare_sampled_outputs

        root = ET.fromstring(xml)
        declare_sampled_outputs(root)
        ET.indent(root, "\t")
        xml = '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    with tempfile.TemporaryDirectory(prefix="rise_cbf_native_tracker_") as tmp:
        root = Path(tmp) / "fmu"
        src = root / "sources"
        src.mkdir(parents=True)
        (src / "tracker.h").write_text(tracker_header(xml_python))
        (src / "tracker_fmi2.c").write_text((C_DIR / "tracker_fmi2.c").read_text())
        _copy_headers(src, (FMI2_COMMON, FMI_COMMON))
        return _compile_and_pack(root, [src / "tracker_fmi2.c"], identifier, "TR_GUID", guid, xml,
                                 Path(out_dir) / f"{identifier}_native.fmu")


__all__ = ["build_native_plant", "build_native_tracker", "trace_plant", "verify_plant_trace",
           "native_description"]
