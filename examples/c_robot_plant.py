"""A plant FMU written in C, as another tool would export it: the robot scenario's plant
(``plants/models/robot.py``: p_dot = u + w(p), w = (wind_1 sin p2, wind_2 cos p1)) as an FMI 2
co-simulation FMU, generated at test time and compiled with the system C compiler
against the FMI 2 headers shipped in the fmpy wheel (``fmpy/c-code``).

Its variables are those of the library's generic plant FMU of the same model (inputs
``v1``, ``v2``; outputs ``p1``, ``p2``, ``d_true[1..2]``; parameters ``x0[1..2]``,
``wind_1``, ``wind_2``, ``integrator`` ('euler' or 'rk4'), ``substeps``), so the harness
couples it by name, like any plant FMU from another exporter. With
``--truth-name wind`` the ground truth is called ``wind[1..2]`` instead: the harness then
judges identification from measurable signals only, unless a ``--connect`` map names
``"d_true[1]" = "wind[1]"``.

Build it (needs gcc; the FMI headers come with fmpy)::

    python examples/c_robot_plant.py OUT_DIR [--truth-name wind]

and couple it with the robot's controller (docs/user_guide.md, "Couple your plant FMU")::

    rise-cbf run --system scenarios/descriptions/robot.py --plant OUT_DIR/CRobotPlant.fmu --stop-time 10
"""
from __future__ import annotations

import math
import re
import shutil
import subprocess
import uuid
import zipfile
from pathlib import Path

NAME = "CRobotPlant"
#: (name, causality, variability, FMI type, start) in value-reference order.
X0, WIND = (-3.0, 1.5), (0.3, 0.2)
VARIABLES = (
    ("v1", "input", "continuous", "Real", 0.0), ("v2", "input", "continuous", "Real", 0.0),
    ("p1", "output", "continuous", "Real", X0[0]), ("p2", "output", "continuous", "Real", X0[1]),
    ("{truth}[1]", "output", "continuous", "Real", WIND[0] * math.sin(X0[1])),
    ("{truth}[2]", "output", "continuous", "Real", WIND[1] * math.cos(X0[0])),
    ("x0[1]", "parameter", "fixed", "Real", X0[0]), ("x0[2]", "parameter", "fixed", "Real", X0[1]),
    ("wind_1", "parameter", "fixed", "Real", WIND[0]), ("wind_2", "parameter", "fixed", "Real", WIND[1]),
    ("integrator", "parameter", "fixed", "String", "euler"), ("substeps", "parameter", "fixed", "Integer", 10),
)

C_SOURCE = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

/* value references: 0 v1, 1 v2, 2 p1, 3 p2, 4 d1, 5 d2, 6 x01, 7 x02, 8 wind_1, 9 wind_2 (Real);
   10 integrator (String); 11 substeps (Integer) */
#define N_REAL 10
typedef struct {
    double r[N_REAL];
    int substeps;
    char integrator[16];
    double time;
    fmi2CallbackFunctions cb;
    char name[64];
} Plant;

static void logf2(Plant *s, fmi2Status status, const char *text) {
    if (s->cb.logger) s->cb.logger(s->cb.componentEnvironment, s->name, status, "error", text);
}

static void deriv(const Plant *s, const double *x, double *dx) {
    dx[0] = s->r[0] + s->r[8] * sin(x[1]);
    dx[1] = s->r[1] + s->r[9] * cos(x[0]);
}

static void update_d(Plant *s) {
    s->r[4] = s->r[8] * sin(s->r[3]);
    s->r[5] = s->r[9] * cos(s->r[2]);
}

static void defaults(Plant *s) {
    s->r[0] = 0.0; s->r[1] = 0.0; s->r[6] = %(x01)r; s->r[7] = %(x02)r; s->r[8] = %(w1)r; s->r[9] = %(w2)r;
    s->r[2] = s->r[6]; s->r[3] = s->r[7];
    update_d(s);
    s->substeps = 10;
    strcpy(s->integrator, "euler");
    s->time = 0.0;
}

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions* cb, fmi2Boolean visible, fmi2Boolean logging) {
    Plant *s;
    if (type != fmi2CoSimulation || strcmp(guid, "%(guid)s") != 0) return NULL;
    s = (Plant*) calloc(1, sizeof(Plant));
    if (!s) return NULL;
    s->cb = *cb;
    strncpy(s->name, name ? name : "plant", sizeof(s->name) - 1);
    defaults(s);
    return s;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) { ((Plant*) c)->time = start; return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Plant *s = (Plant*) c;
    if (strcmp(s->integrator, "euler") != 0 && strcmp(s->integrator, "rk4") != 0) {
        logf2(s, fmi2Error, "invalid parameter 'integrator': expected euler or rk4");
        return fmi2Error;
    }
    if (s->substeps < 1) { logf2(s, fmi2Error, "invalid parameter 'substeps': expected an integer >= 1"); return fmi2Error; }
    s->r[2] = s->r[6]; s->r[3] = s->r[7];
    update_d(s);
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { defaults((Plant*) c); return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    size_t i;
    for (i = 0; i < n; i++) { if (vr[i] >= N_REAL) return fmi2Error; v[i] = ((Plant*) c)->r[vr[i]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    size_t i;
    for (i = 0; i < n; i++) { if (vr[i] >= N_REAL) return fmi2Error; ((Plant*) c)->r[vr[i]] = v[i]; }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    size_t i;
    for (i = 0; i < n; i++) { if (vr[i] != 11) return fmi2Error; v[i] = ((Plant*) c)->substeps; }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    size_t i;
    for (i = 0; i < n; i++) { if (vr[i] != 11) return fmi2Error; ((Plant*) c)->substeps = v[i]; }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    size_t i;
    for (i = 0; i < n; i++) { if (vr[i] != 10) return fmi2Error; v[i] = ((Plant*) c)->integrator; }
    return fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] != 10 || strlen(v[i]) >= 16) return fmi2Error;
        strcpy(((Plant*) c)->integrator, v[i]);
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior) {
    Plant *s = (Plant*) c;
    double x[2] = {s->r[2], s->r[3]}, k1[2], k2[2], k3[2], k4[2], y[2];
    int i, k, n;
    if (!(h > 0.0) || !isfinite(s->r[0]) || !isfinite(s->r[1])) {
        logf2(s, fmi2Error, "invalid step or input");
        return fmi2Error;
    }
    if (strcmp(s->integrator, "euler") == 0) {
        deriv(s, x, k1);
        for (i = 0; i < 2; i++) x[i] = x[i] + h * k1[i];
    } else {
        n = s->substeps;
        double dt = h / n;
        for (k = 0; k < n; k++) {
            deriv(s, x, k1);
            for (i = 0; i < 2; i++) y[i] = x[i] + 0.5 * dt * k1[i];
            deriv(s, y, k2);
            for (i = 0; i < 2; i++) y[i] = x[i] + 0.5 * dt * k2[i];
            deriv(s, y, k3);
            for (i = 0; i < 2; i++) y[i] = x[i] + dt * k3[i];
            deriv(s, y, k4);
            for (i = 0; i < 2; i++) x[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    s->r[2] = x[0]; s->r[3] = x[1];
    update_d(s);
    s->time = t + h;
    return fmi2OK;
}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status* v) { return fmi2Discard; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real* v) {
    if (k == fmi2LastSuccessfulTime) { *v = ((Plant*) c)->time; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer* v) { return fmi2Discard; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean* v) {
    if (k == fmi2Terminated) { *v = fmi2False; return fmi2OK; }
    return fmi2Discard;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String* v) { return fmi2Discard; }
"""


def _model_description(guid: str, truth_name: str) -> str:
    rows = []
    for vr, (name, causality, variability, kind, start) in enumerate(VARIABLES):
        name = name.format(truth=truth_name)
        initial = ' initial="exact"' if causality == "output" else ""
        value = repr(float(start)) if kind == "Real" else str(start)
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}" '
                    f'variability="{variability}"{initial}><{kind} start="{value}"/></ScalarVariable>')
    outputs = "".join(f'<Unknown index="{i + 1}"/>' for i, v in enumerate(VARIABLES) if v[1] == "output")
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" modelName="{NAME}" '
            f'guid="{guid}" generationTool="rise-cbf-fmu tests (C, gcc)" variableNamingConvention="structured">\n'
            f'  <CoSimulation modelIdentifier="{NAME}" canHandleVariableCommunicationStepSize="true"/>\n'
            f'  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.001"/>\n  <ModelVariables>\n'
            + "\n".join(rows) + f"\n  </ModelVariables>\n  <ModelStructure><Outputs>{outputs}</Outputs>"
            "</ModelStructure>\n</fmiModelDescription>\n")


def build_c_robot_plant(out_dir: Path, compiler: str = "gcc", truth_name: str = "d_true") -> Path:
    """Generate, compile (``compiler``, against fmpy's FMI 2 headers) and zip the C plant
    FMU into ``out_dir``; returns the ``.fmu`` path. ``truth_name``: the name of the
    ground-truth outputs (``<truth_name>[1]``, ``[2]``)."""
    if not truth_name.isidentifier():
        raise ValueError(f"truth_name: got {truth_name!r}, expected an identifier such as 'd_true' or 'wind'")
    guid = "{" + str(uuid.uuid4()) + "}"
    source = C_SOURCE % {"guid": guid, "x01": X0[0], "x02": X0[1], "w1": WIND[0], "w2": WIND[1]}
    source += refusing_functions(source, 2)
    return compile_fmu(Path(out_dir), NAME, source, _model_description(guid, truth_name), compiler)


#: ``typedef <return type> fmi<N><Name>TYPE(<parameters>);`` in fmpy's ``fmi<N>FunctionTypes.h``.
_TYPEDEF = re.compile(r"typedef\s+(\w[\w\s*]*?)\s*\b(fmi[23]\w+)TYPE\s*\(([^;]*?)\)\s*;")
#: What a function that an FMU does not offer returns, by its return type.
_REFUSALS = {"fmi2Status": "fmi2Error", "fmi3Status": "fmi3Error", "fmi2Component": "NULL", "fmi3Instance": "NULL"}


def _named_parameters(parameters: str) -> str:
    """A typedef's parameter list as a definition's: a parameter given as a type alone
    (``fmi2Byte[]`` in fmi2FunctionTypes.h) gets a name, which C99 requires in a definition."""
    named = []
    for i, parameter in enumerate(p.strip() for p in " ".join(parameters.split()).split(",")):
        if parameter != "void" and len([w for w in re.findall(r"\w+", parameter) if w != "const"]) == 1:
            parameter = f"{parameter[:-2].rstrip()} unnamed{i}[]" if parameter.endswith("[]") \
                else f"{parameter} unnamed{i}"
        named.append(parameter)
    return ", ".join(named)


def refusing_functions(defined: str, fmi_version: int) -> str:
    """C definitions of every function of fmpy's ``fmi<fmi_version>FunctionTypes.h`` that the C
    source ``defined`` does not define: each returns the error status (an instantiation
    function: NULL). fmpy binds every function of the FMU's interfaces when it loads an FMU,
    so all must exist; the ones a plant does not offer are written here, not by hand."""
    import fmpy

    header = (Path(fmpy.__file__).parent / "c-code" / f"fmi{fmi_version}FunctionTypes.h").read_text()
    rows = []
    for returns, name, parameters in _TYPEDEF.findall(header):
        if re.search(rf"\b{name}\s*\(", defined):
            continue
        refusal = _REFUSALS.get(" ".join(returns.split()))
        if refusal is None:
            raise ValueError(f"{name}: got return type {returns!r}, expected one of {', '.join(_REFUSALS)} "
                             "(define the function in the FMU's source)")
        rows.append(f"{returns} {name}({_named_parameters(parameters)}) {{ return {refusal}; }}")
    return "\n/* not offered by this FMU */\n" + "\n".join(rows) + "\n"


def compile_fmu(out_dir: Path, name: str, source: str, model_description: str, compiler: str = "gcc",
                flags=("-Wno-unused-parameter",), platform: str = "linux64") -> Path:
    """Write ``source`` to ``out_dir/<name>.c``, compile it with ``compiler`` against the FMI
    headers that ship in the fmpy wheel (``fmpy/c-code``), and zip ``<name>.fmu`` with the model
    description, the library under ``binaries/<platform>/`` (FMI 2: ``linux64``, FMI 3:
    ``x86_64-linux``) and the source under ``sources/``."""
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    if shutil.which(compiler) is None:
        raise RuntimeError(f"C compiler: got no {compiler!r} on PATH, expected one to build {name}")
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.c"
    path.write_text(source)
    library = out_dir / f"{name}.so"
    subprocess.run([compiler, "-std=c99", "-O2", "-shared", "-fPIC", "-Wall", *flags, f"-I{headers}", str(path),
                    "-o", str(library), "-lm"], check=True, capture_output=True, text=True)
    fmu = out_dir / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("modelDescription.xml", model_description)
        zf.write(library, f"binaries/{platform}/{name}.so")
        zf.write(path, f"sources/{name}.c")
    return fmu


def main(argv=None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python examples/c_robot_plant.py",
                                     description="Build the robot plant as a C FMU (FMI 2 co-simulation).")
    parser.add_argument("out", help="output folder")
    parser.add_argument("--truth-name", default="d_true", help="name of the ground-truth outputs (default d_true)")
    parser.add_argument("--compiler", default="gcc")
    args = parser.parse_args(argv)
    try:
        print(build_c_robot_plant(Path(args.out), args.compiler, args.truth_name))
    except (RuntimeError, ValueError, subprocess.CalledProcessError) as err:
        print(f"c_robot_plant: {getattr(err, 'stderr', None) or err}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
