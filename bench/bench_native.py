"""us/step of the native (C) controller FMU against the Python (pythonfmu) one, through fmpy.

Both controllers of the paper (``scenarios/descriptions/paper.py``) are built into a
temporary folder and run in this process, each in a closed loop with the paper's Euler
plant (the harness's raw ctypes ports of :class:`rise_cbf.harness.fmi.fmi2_instance.FmuInstance`, one
set of inputs, one doStep, one get of the outputs per step). Two nominal laws: the
paper's tracker (the QP stays inactive: u = u_nom, the solver is skipped) and a push out
of the square (the QP is active in most steps). The loop without any FMU is timed too,
so the controller's own share can be read off.

    /work/venv/bin/python bench/bench_native.py [--steps 20000] [--repeat 3] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the checkout, for bench.checkout
from bench.checkout import use_checkout  # noqa: E402

use_checkout(ROOT)  # this checkout, installed or not

from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION  # noqa: E402
from rise_cbf.harness.build.native_controller import build_native_controller  # noqa: E402
from rise_cbf.harness.build.controller import build_controller_fmu  # noqa: E402
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance  # noqa: E402
from rise_cbf.plants.models.paper_example import euler_step, nominal_tracker  # noqa: E402

H = 1e-4
INPUTS = ["x[1]", "x[2]", "u_nom[1]", "u_nom[2]"]
OUTPUTS = ["u[1]", "u[2]", "x_hat[1]", "x_hat[2]", "d_hat[1]", "d_hat[2]", "B[1]", "B[2]", "B[3]", "B[4]", "d_ub"]


def push(t, x):
    return nominal_tracker(t, x) + min(1.0, max(0.0, (t - 0.05) / 0.05)) * np.array([12.0, -9.0])


def loop(c, nominal, steps):
    """Seconds for ``steps`` closed-loop steps (c None: the plant and nominal law alone)."""
    x = np.zeros(2)
    if c is None:
        u = np.zeros(2)
        t0 = time.perf_counter()
        for k in range(steps):
            t = k * H
            _ = [*x, *nominal(t, x)]
            x = euler_step(x, u, H)
        return time.perf_counter() - t0
    inp, out = c.real_port(INPUTS), c.real_port(OUTPUTS)
    t0 = time.perf_counter()
    for k in range(steps):
        t = k * H
        inp.values[:] = [*x, *nominal(t, x)]
        inp.set(t)
        c.do_step(t, H)
        x = euler_step(x, out.get()[:2], H)
    return time.perf_counter() - t0


def step_alone(c, steps, x=(0.95, -0.2), u_nom=(8.0, -3.0)):
    """Seconds for ``steps`` doSteps with fixed inputs (near the boundary, pushed out: the QP is active)."""
    inp, out = c.real_port(INPUTS), c.real_port(OUTPUTS)
    inp.values[:] = [*x, *u_nom]
    inp.set(0.0)
    do_step = c.do_step
    t0 = time.perf_counter()
    for k in range(steps):
        do_step(k * H, H)
        out.get()
    return time.perf_counter() - t0


#: A minimal C host (no Python in the loop): dlopen the FMU's library, one instance, the
#: paper's Euler plant x += h u in C, inputs set / doStep / outputs read each step.
C_HOST = r"""
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "fmi2FunctionTypes.h"
static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)n; (void)s; (void)c; (void)m; }
#define SYM(T, name) T name = (T)dlsym(lib, #name); if (!name) { fprintf(stderr, "no %s\n", #name); return 2; }
int main(int argc, char** argv) {
    void* lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    long steps = atol(argv[3]);
    SYM(fmi2InstantiateTYPE*, fmi2Instantiate) SYM(fmi2SetupExperimentTYPE*, fmi2SetupExperiment)
    SYM(fmi2EnterInitializationModeTYPE*, fmi2EnterInitializationMode)
    SYM(fmi2ExitInitializationModeTYPE*, fmi2ExitInitializationMode) SYM(fmi2SetRealTYPE*, fmi2SetReal)
    SYM(fmi2GetRealTYPE*, fmi2GetReal) SYM(fmi2DoStepTYPE*, fmi2DoStep) SYM(fmi2FreeInstanceTYPE*, fmi2FreeInstance)
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("bench", fmi2CoSimulation, argv[2], "", &cb, fmi2False, fmi2False);
    if (!c) return 3;
    fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    fmi2EnterInitializationMode(c);
    if (fmi2ExitInitializationMode(c) != fmi2OK) return 4;
    const fmi2ValueReference in[4] = {IN0, IN1, IN2, IN3}, out[2] = {OUT0, OUT1};
    double h = 1e-4, x[2] = {0.95, -0.2}, v[4], u[2];
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (long k = 0; k < steps; k++) {
        v[0] = x[0]; v[1] = x[1]; v[2] = 8.0; v[3] = -3.0;   /* pushed out of the square: QP active */
        fmi2SetReal(c, in, 4, v);
        if (fmi2DoStep(c, k * h, h, fmi2True) > fmi2Warning) return 5;
        fmi2GetReal(c, out, 2, u);
        x[0] += h * u[0]; x[1] += h * u[1];
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    printf("%.6f\n", ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / 1e3 / steps);
    fmi2FreeInstance(c);
    return 0;
}
"""


def build_c_host(native_fmu: Path, folder: Path) -> list:
    """Unzip ``native_fmu`` into ``folder`` and compile :data:`C_HOST` for it (gcc); the command
    that runs it, less the number of steps: ``[host, library, guid]``."""
    import subprocess
    import zipfile

    from fmpy import read_model_description

    from rise_cbf.harness.build.native_controller import c_compiler, fmi_headers

    md = read_model_description(str(native_fmu), validate=False)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    with zipfile.ZipFile(native_fmu) as z:
        z.extractall(folder / "fmu")
    defines = [f"-DIN{i}={vr[n]}" for i, n in enumerate(INPUTS)] + [f"-DOUT{i}={vr[n]}" for i, n in
                                                                    enumerate(("u[1]", "u[2]"))]
    (folder / "host.c").write_text(C_HOST)
    subprocess.run([c_compiler(), "-O2", "-std=c99", "-D_POSIX_C_SOURCE=199309L", f"-I{fmi_headers()}", *defines,
                    "-o", str(folder / "host"), str(folder / "host.c"), "-ldl"], check=True)
    lib = folder / "fmu" / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    return [str(folder / "host"), str(lib), md.guid]


def c_host_us_per_step(native_fmu: Path, steps: int) -> float:
    """us/step of the native FMU driven from a C host (compiled here with gcc)."""
    import subprocess

    with tempfile.TemporaryDirectory(prefix="bench_native_c_") as tmp:
        command = build_c_host(native_fmu, Path(tmp))
        proc = subprocess.run([*command, str(steps)], capture_output=True, text=True, check=True)
        return float(proc.stdout.strip())


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_native_") as tmp:
        fmus = {"python": build_controller_fmu(PAPER_DESCRIPTION, Path(tmp), validate=False),
                "native": build_native_controller(PAPER_DESCRIPTION, Path(tmp))}
        result = {"steps": args.steps, "repeat": args.repeat, "h": H, "cases": {}}
        for case, nominal in (("tracker (QP inactive)", nominal_tracker), ("push (QP active)", push)):
            row = {"loop_without_fmu_us": 1e6 * min(loop(None, nominal, args.steps) for _ in range(args.repeat))
                   / args.steps}
            for which, path in fmus.items():
                times = []
                for r in range(args.repeat):
                    with FmuInstance(path, f"{which}{r}") as c:
                        times.append(loop(c, nominal, args.steps))
                row[f"{which}_us"] = 1e6 * statistics.median(times) / args.steps
            row["ratio_python_over_native"] = row["python_us"] / row["native_us"]
            own = {w: row[f"{w}_us"] - row["loop_without_fmu_us"] for w in fmus}
            row["controller_share_ratio"] = own["python"] / own["native"] if own["native"] > 0 else float("nan")
            result["cases"][case] = row
            print(f"{case:24s} loop alone {row['loop_without_fmu_us']:7.1f} us/step | python {row['python_us']:7.1f} "
                  f"| native {row['native_us']:7.1f} | ratio {row['ratio_python_over_native']:5.2f} "
                  f"(controller share {row['controller_share_ratio']:5.2f})")
        row = {}
        for which, path in fmus.items():
            times = []
            for r in range(args.repeat):
                with FmuInstance(path, f"{which}s{r}") as c:
                    times.append(step_alone(c, args.steps))
            row[f"{which}_us"] = 1e6 * statistics.median(times) / args.steps
        row["ratio_python_over_native"] = row["python_us"] / row["native_us"]
        result["cases"]["doStep + get, fixed inputs (QP active)"] = row
        print(f"{'doStep alone (QP active)':24s} python {row['python_us']:7.1f} us/step | native "
              f"{row['native_us']:7.1f} | ratio {row['ratio_python_over_native']:5.2f}")
        times = [c_host_us_per_step(fmus["native"], max(args.steps, 100000)) for _ in range(args.repeat)]
        result["cases"]["native from a C host (QP active)"] = {"native_us": statistics.median(times)}
        print(f"{'native, C host':24s} native {statistics.median(times):7.3f} us/step (no Python in the loop)")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
