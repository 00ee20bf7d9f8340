"""QP scaling: the filter step on random polytopes of growing size, per QP solver (issue 14, item 5).

Systems (seeded, :func:`polytope_system`): n = m states and inputs, xdot = u + d(x) with
g = I, f = 0, a bounded disturbance d(x) = 0.3 sin(x + 1); r barriers B(x) = A x - 1 with
random unit rows A (a random polytope around the origin, a constant Jacobian); box inputs
|u_i| <= 20; the paper's gains otherwise (RISE, floored bound, d_bar = 1). The nominal input
drives x towards a target circling outside the polytope, so x rides along its faces and
the QP is active in the timed window (the JSON records how many timed steps had an active
QP and their statuses).

Sizes: n = m in {2, 3, 4, 8, 16, 32} with r = 2 n, and n = 8 with r in {16, 50, 100, 200, 400}.

Timed (in this process, one after the other, so ratios are meaningful on a shared
machine; absolute numbers are not portable):

* ``SafetyFilter.step_values`` per solver (``qp_solver`` = 'osqp', 'daqp', 'auto'): the
  same closed loop is run (warm-up, then ``--steps`` timed steps; only the filter call
  is inside the timer); the best of ``--repeat`` runs. Ratios are against the n = 2,
  r = 4 OSQP step of the same run.
* with ``--native``: the native (C) controller FMU built from a generated description
  per size (:func:`rise_cbf.harness.build.native_controller.build_native_controller`), its
  ``fmi2DoStep`` (with the input set and output get around it, the harness's raw ports)
  in the same closed loop.

    /work/venv/bin/python bench/bench_qp_scaling.py [--steps 1000] [--repeat 3] [--native]
        [--json bench/results_qp_scaling.json]
    python docs/tables.py                  # the table of docs/qp_scaling.md, from the JSON
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import textwrap
import time
from pathlib import Path

# One BLAS thread, set before numpy loads: these matrices are small, and OpenBLAS's idle
# worker threads spin after each call; on a 2-core machine they took the CPU from the timed
# thread (the native n = 32 step read 55 us with them, 29 us without, in the same process).
# An explicit OPENBLAS_NUM_THREADS in the environment wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the checkout, for bench.checkout
from bench.checkout import use_checkout  # noqa: E402

use_checkout(ROOT)  # this checkout, installed or not

from rise_cbf.rise_cbf_filter.barrier import Barrier  # noqa: E402
from rise_cbf.rise_cbf_filter.config import FilterConfig  # noqa: E402
from rise_cbf.rise_cbf_filter.input_constraints import BoxInputConstraints  # noqa: E402
from rise_cbf.rise_cbf_filter.qp import AUTO_DAQP_MIN_M  # noqa: E402
from rise_cbf.rise_cbf_filter.safety_filter import SafetyFilter  # noqa: E402

H = 1e-3
U_MAX = 20.0
D_BAR = 1.0
K_NOM = 5.0
SOLVERS = ("osqp", "daqp", "auto")
SQUARE_SIZES = [(n, 2 * n) for n in (2, 3, 4, 8, 16, 32)]
WIDE_SIZES = [(8, r) for r in (16, 50, 100, 200, 400)]


def polytope_rows(n: int, r: int, seed: int) -> np.ndarray:
    """r random unit rows in R^n (seeded); the polytope {A x <= 1} contains the unit ball."""
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((r, n))
    return a / np.linalg.norm(a, axis=1)[:, None]


def target(t: float, n: int) -> np.ndarray:
    """A point circling at radius 3 (outside the polytope) in the plane of e_1, e_2, and
    slowly along the other axes, so that many faces are visited."""
    w = np.zeros(n)
    w[0], w[1] = 3.0 * math.cos(2.0 * t), 3.0 * math.sin(2.0 * t)
    for j in range(2, n):
        w[j] = 1.5 * math.sin(0.7 * (j + 1) * t + j)
    return w


def disturbance(x: np.ndarray) -> np.ndarray:
    return 0.3 * np.sin(x + 1.0)


def polytope_system(n: int, r: int, seed: int = 0, solver: str = "auto"):
    """(SafetyFilter, A): the filter on the polytope {A x <= 1} with box inputs."""
    a = polytope_rows(n, r, seed)
    a.setflags(write=False)
    barrier = Barrier(n, r, lambda t, x: a @ x - 1.0, lambda t, x: a)
    cfg = FilterConfig(d_bar=D_BAR, qp_solver=solver)
    box = BoxInputConstraints(np.full(n, -U_MAX), np.full(n, U_MAX))
    return SafetyFilter(cfg, barrier, n, input_constraints=box), a


def run_python(n: int, r: int, solver: str, warmup: int, steps: int, seed: int = 0) -> dict:
    """One closed loop: warm-up steps, then ``steps`` timed filter steps."""
    filt, a = polytope_system(n, r, seed, solver)
    x = np.zeros(n)
    t = 0.0
    elapsed = 0.0
    active = 0
    statuses: dict = {}
    max_b = -math.inf
    clock = time.perf_counter
    for k in range(warmup + steps):
        u_nom = -K_NOM * (x - target(t, n))
        if k >= warmup:
            t0 = clock()
            v = filt.step_values(t, x, u_nom, H)
            elapsed += clock() - t0
            if v.u_list != u_nom.tolist() or v.status.value != 1:
                active += 1
            statuses[v.status.name] = statuses.get(v.status.name, 0) + 1
            max_b = max(max_b, max(v.b))
        else:
            v = filt.step_values(t, x, u_nom, H)
        x = x + H * (v.u + disturbance(x))
        t = (k + 1) * H
    return {"us_per_step": 1e6 * elapsed / steps, "active_steps": active, "statuses": statuses,
            "max_B": max_b, "solver_used": filt.qp.solver}


# --- native ----------------------------------------------------------------------------

def description_source(n: int, r: int, seed: int) -> str:
    """A description file (scenarios/descriptions style) of the polytope system, its rows
    written out as constants (the generator traces the callbacks with CasADi symbols)."""
    a = polytope_rows(n, r, seed)
    rows = ",\n".join("    [" + ", ".join(repr(float(v)) for v in row) + "]" for row in a)
    return textwrap.dedent(f'''\
        """Random polytope, n = m = {n}, r = {r} (bench/bench_qp_scaling.py, seed {seed})."""
        import numpy as np

        from rise_cbf.rise_cbf_filter.config import FilterConfig
        from rise_cbf.rise_cbf_filter.system import SystemDescription

        ROWS = np.array([
        {{rows}}
        ])
        ROWS.setflags(write=False)


        def barrier(t, x, p):
            return ROWS @ x - 1.0


        def jacobian(t, x, p):
            return ROWS


        def describe(resources):
            return SystemDescription(
                name="Polytope{n}x{r}", n={n}, m={n}, barrier=barrier, barrier_jacobian=jacobian,
                config=FilterConfig(d_bar={D_BAR}), input_lower=({-U_MAX},) * {n}, input_upper=({U_MAX},) * {n},
                sample_lower=(-1.0,) * {n}, sample_upper=(1.0,) * {n},
                description="random polytope for the QP scaling benchmark")
        ''').replace("{rows}", rows)


def run_native(fmu: Path, n: int, warmup: int, steps: int, name: str) -> dict:
    """The same closed loop with the native controller FMU: set x and u_nom, doStep, get u
    (timed, through the harness's raw ports), outside the timer the plant step."""
    from rise_cbf.harness.fmi.fmi2_instance import FmuInstance

    with FmuInstance(fmu, name) as c:
        inp = c.real_port([f"x[{i + 1}]" for i in range(n)] + [f"u_nom[{i + 1}]" for i in range(n)])
        out = c.real_port([f"u[{i + 1}]" for i in range(n)])
        ints = c.integer_port(["qp_status", "n_active"])
        x = np.zeros(n)
        t = 0.0
        elapsed = elapsed_step = 0.0
        active = 0
        statuses: dict = {}
        clock = time.perf_counter
        for k in range(warmup + steps):
            u_nom = -K_NOM * (x - target(t, n))
            t0 = clock()
            inp.values[:] = [*x, *u_nom]
            inp.set(t)
            t1 = clock()
            c.do_step(t, H)
            t2 = clock()
            u = np.array(out.get(), dtype=float)
            dt = clock() - t0
            if k >= warmup:
                elapsed += dt
                elapsed_step += t2 - t1
                st, na = (int(v) for v in ints.get())
                if not np.array_equal(u, u_nom) or st != 1:
                    active += 1
                name_st = {1: "OPTIMAL", 2: "INFEASIBLE", 3: "INACCURATE", 4: "FAILED"}.get(st, str(st))
                statuses[name_st] = statuses.get(name_st, 0) + 1
            x = x + H * (u + disturbance(x))
            t = (k + 1) * H
    return {"us_per_step": 1e6 * elapsed / steps, "do_step_us": 1e6 * elapsed_step / steps, "active_steps": active,
            "statuses": statuses}


def build_native(n: int, r: int, workdir: Path, seed: int = 0) -> tuple:
    from rise_cbf.harness.build.native_controller import build_native_controller

    desc = workdir / f"polytope_{n}_{r}.py"
    desc.write_text(description_source(n, r, seed))
    t_build = time.perf_counter()
    fmu = build_native_controller(desc, workdir / f"fmu_{n}_{r}")
    return fmu, time.perf_counter() - t_build


# --- report ----------------------------------------------------------------------------

def markdown(results: dict) -> str:
    base = results["baseline_us"]
    lines = [
        "| n = m | r | osqp us/step | daqp us/step | auto us/step (runs) | osqp / base | daqp / base | auto / base |"
        " native us/step (doStep alone) | QP active (osqp, daqp, native) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in results["python"]:
        o, d, a = (row[s]["us_per_step"] for s in SOLVERS)
        nat = row.get("native")
        if isinstance(nat, dict):
            nat_s, nat_a = f"{nat['us_per_step']:.1f} ({nat['do_step_us']:.1f})", str(nat["active_steps"])
        else:
            nat_s, nat_a = (nat if isinstance(nat, str) else "-"), "-"
        lines.append(f"| {row['n']} | {row['r']} | {o:.1f} | {d:.1f} | {a:.1f} ({row['auto']['solver_used']}) | "
                     f"{o / base:.2f} | {d / base:.2f} | {a / base:.2f} | {nat_s} | "
                     f"{row['osqp']['active_steps']}, {row['daqp']['active_steps']}, {nat_a} of {results['steps']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--warmup", type=int, default=300)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--native", action="store_true", help="also build and time the native controller FMU per size")
    p.add_argument("--json", type=Path, default=ROOT / "bench" / "results_qp_scaling.json")
    args = p.parse_args(argv)

    sizes = SQUARE_SIZES + [s for s in WIDE_SIZES if s not in SQUARE_SIZES]
    results = {"steps": args.steps, "warmup": args.warmup, "repeat": args.repeat, "h": H,
               "auto_daqp_min_m": AUTO_DAQP_MIN_M, "python": [],
               "machine": {"platform": platform.platform(), "python": platform.python_version(),
                           "cpus": os.cpu_count(), "load_avg_start": os.getloadavg(),
                           "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS")}}
    run_python(2, 4, "osqp", args.warmup, args.steps)  # untimed: imports, caches, allocator
    run_python(2, 4, "daqp", args.warmup, args.steps)
    tmp = tempfile.TemporaryDirectory(prefix="qp_scaling_") if args.native else None
    for n, r in sizes:
        row = {"n": n, "r": r}
        runs = {solver: [] for solver in SOLVERS}
        for _ in range(args.repeat):  # interleaved, so that a noisy spell hits every solver
            for solver in SOLVERS:
                runs[solver].append(run_python(n, r, solver, args.warmup, args.steps))
        for solver in SOLVERS:
            best = dict(min(runs[solver], key=lambda d: d["us_per_step"]))
            best["us_per_step_runs"] = [round(d["us_per_step"], 2) for d in runs[solver]]
            row[solver] = best
            print(f"n = {n:2d} r = {r:3d} {solver:4s} ({best['solver_used']}): {best['us_per_step']:8.1f} us/step, "
                  f"QP active in {best['active_steps']}/{args.steps}, {best['statuses']}", flush=True)
        if args.native:
            try:
                fmu, build_s = build_native(n, r, Path(tmp.name))
                nat = [run_native(fmu, n, args.warmup, args.steps, f"poly{n}x{r}_{i}") for i in range(args.repeat)]
                row["native"] = dict(min(nat, key=lambda d: d["us_per_step"]), build_s=round(build_s, 1),
                                     us_per_step_runs=[round(d["us_per_step"], 2) for d in nat])
                print(f"n = {n:2d} r = {r:3d} native: {row['native']['us_per_step']:8.1f} us/step, QP active in "
                      f"{row['native']['active_steps']}/{args.steps}, {row['native']['statuses']} "
                      f"(build {row['native']['build_s']} s)", flush=True)
            except Exception as exc:  # report what the generator cannot do, keep going
                row["native"] = f"not built: {type(exc).__name__}: {str(exc)[:300]}"
                print(f"n = {n:2d} r = {r:3d} native: {row['native']}", flush=True)
        results["python"].append(row)
    results["baseline_us"] = results["python"][0]["osqp"]["us_per_step"]
    results["machine"]["load_avg_end"] = os.getloadavg()
    for row in results["python"]:
        for solver in SOLVERS:
            row[solver]["ratio_to_n2_osqp"] = round(row[solver]["us_per_step"] / results["baseline_us"], 3)
    big = next(row for row in results["python"] if (row["n"], row["r"]) == (32, 64))
    results["target_python_n32_le_5x"] = {s: big[s]["ratio_to_n2_osqp"] <= 5.0 for s in SOLVERS}
    if isinstance(big.get("native"), dict):
        results["target_native_n32_le_30us"] = big["native"]["us_per_step"] <= 30.0
    table = markdown(results)
    print(table)
    args.json.write_text(json.dumps(results, indent=1) + "\n")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
