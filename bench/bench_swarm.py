"""The swarm (issue 23): regular against relaxed filter steps for N in {5, 10, 20, 50, 100}, Python and native.

System: the swarm description (``scenarios/descriptions/swarm.py``, written for each N by
:func:`rise_cbf.scenarios.swarm.write_swarm_description`): n = m = 2N, r = N (N - 1) / 2 + 2N.

Loop (both variants, both backends): the agents start on a jittered grid at spacing 0.6 m
about the origin (seeded) and follow the description's nominal law (each to its antipode on
the start circle), so the paths cross and the QP is active at every timed step; the plant is
the swarm plant's dynamics, one Euler step of h = 1e-3 s per filter step (outside the timer).

* ``regular``: the description's gains (d_bar = 1.1 * 0.05 sqrt(N)); the QP is feasible and
  active (status OPTIMAL).
* ``relaxed``: d_bar = ``RELAXED_D_BAR`` (3 m/s): the rows of the crowded pairs cannot all be
  met in the box, the QP is infeasible at every timed step and the filter returns the
  slack-relaxed u (status INFEASIBLE): ``SafetyQP._solve_relaxed`` (fmu_src/rise_cbf_filter/qp.py).

Timed in this process, one after the other (a shared machine: ratios are what carry over):
Python ``SafetyFilter.step_values``; native ``fmi2DoStep`` of the native controller FMU
(:func:`rise_cbf.harness.build.native_controller.build_native_controller`), with its inputs set and
outputs read around it. The figure per cell is the median step over ``--steps`` timed steps
after ``--warmup``, in CPU time of the timing thread (``time.thread_time``: on a machine shared
by many processes a wall-clock step longer than a scheduler slice waits for the CPU, which
inflated the longer relaxed steps far more than the short regular ones; the wall-clock median
is recorded beside it, ``wall_median_us``); cells marked "(wall)" are wall-clock figures of an
earlier run; the machine's 1-minute load average after each size is recorded
(``--append`` merges sizes measured in separate processes into one JSON).

    .venv/bin/python bench/bench_swarm.py [--agents 5,10,20,50,100] [--steps 40] [--native]
        [--json bench/results_swarm.json]
    python docs/tables.py          # the table of docs/speed.md, from the JSON
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread (see bench/bench_qp_scaling.py)

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "fmu_src"))

from rise_cbf.plants.models.swarm import swarm_plant  # noqa: E402
from rise_cbf.rise_cbf_filter.system import load_description  # noqa: E402
from rise_cbf.scenarios.swarm import write_swarm_description  # noqa: E402

H = 1e-3
RELAXED_D_BAR = 3.0
SPACING = 0.6
STATUS_NAMES = {1: "OPTIMAL", 2: "INFEASIBLE", 3: "INACCURATE", 4: "FAILED"}


def grid_start(agents: int, seed: int = 0) -> np.ndarray:
    """The agents on a jittered square grid at spacing :data:`SPACING` about the origin, (2N,)."""
    side = int(np.ceil(np.sqrt(agents)))
    cells = np.array([(i, j) for i in range(side) for j in range(side)][:agents], dtype=float)
    pos = (cells - cells.mean(axis=0)) * SPACING
    pos += np.random.default_rng(seed).uniform(-0.02, 0.02, pos.shape)
    return pos.ravel()


def params_for(agents: int) -> dict:
    """Description parameters of the benchmark: the defaults up to 50 agents; from there a
    larger arena and start circle (100 agents do not fit 0.5 m apart on the circle of 4 m)."""
    return {} if agents <= 50 else {"arena": 10.0, "circle": 8.5}


def run_python(system, plant, x0, d_bar, warmup: int, steps: int) -> dict:
    """The loop with the in-process filter: median and mean step (us), statuses."""
    import dataclasses

    cfg = dataclasses.replace(system.config, d_bar=float(d_bar))
    params = params_for(system.n // 2)
    filt = system.build_filter(params, cfg)
    p = system.bound_params(params)
    x = np.array(x0, dtype=float)
    times, walls, statuses = [], [], {}
    clock, cpu = time.perf_counter, time.thread_time
    for k in range(warmup + steps):
        t = k * H
        u_nom = np.asarray(system.nominal(t, x, p), dtype=float)
        t0, c0 = clock(), cpu()
        v = filt.step_values(t, x, u_nom, H)
        dt, dc = clock() - t0, cpu() - c0
        if k >= warmup:
            times.append(dc)
            walls.append(dt)
            statuses[v.status.name] = statuses.get(v.status.name, 0) + 1
        x = x + H * np.asarray(plant.dynamics(t, x, v.u, plant.params))
    return {"median_us": 1e6 * float(np.median(times)), "mean_us": 1e6 * float(np.mean(times)),
            "wall_median_us": 1e6 * float(np.median(walls)), "clock": "thread", "statuses": statuses}


def run_native(fmu: Path, system, plant, x0, d_bar, warmup: int, steps: int, name: str) -> dict:
    """The loop with the native controller FMU (its built-in nominal): set x, fmi2DoStep, get u."""
    from rise_cbf.harness.fmi.fmi2_instance import FmuInstance

    with FmuInstance(fmu, name, parameters={"d_bar": float(d_bar), **params_for(system.n // 2)}) as c:
        inp = c.real_port(list(system.state_names))
        out = c.real_port(list(system.input_names))
        ints = c.integer_port(["qp_status"])
        x = np.array(x0, dtype=float)
        times, walls, statuses = [], [], {}
        clock, cpu = time.perf_counter, time.thread_time
        for k in range(warmup + steps):
            t = k * H
            inp.values[:] = x.tolist()
            inp.set(t)
            t0, c0 = clock(), cpu()
            c.do_step(t, H)
            dt, dc = clock() - t0, cpu() - c0
            u = np.array(out.get(), dtype=float)
            if k >= warmup:
                times.append(dc)
                walls.append(dt)
                st = STATUS_NAMES.get(int(ints.get()[0]), "?")
                statuses[st] = statuses.get(st, 0) + 1
            x = x + H * np.asarray(plant.dynamics(t, x, u, plant.params))
    return {"median_us": 1e6 * float(np.median(times)), "mean_us": 1e6 * float(np.mean(times)),
            "wall_median_us": 1e6 * float(np.median(walls)), "clock": "thread", "statuses": statuses}


def measure(agents: int, workdir: Path, warmup: int, steps: int, native: bool) -> dict:
    desc = write_swarm_description(agents, workdir / "descriptions")
    system = load_description(desc)
    plant = swarm_plant(agents)
    x0 = grid_start(agents)
    row = {"agents": agents, "n": system.n, "r": int(len(system.barrier_value(x0, system.params))),
           "params": params_for(agents),
           "d_bar": system.config.d_bar, "relaxed_d_bar": RELAXED_D_BAR}
    row["python"] = {"regular": run_python(system, plant, x0, system.config.d_bar, warmup, steps),
                     "relaxed": run_python(system, plant, x0, RELAXED_D_BAR, warmup, steps)}
    py = row["python"]
    py["ratio"] = py["relaxed"]["median_us"] / py["regular"]["median_us"]
    print(f"N = {agents:3d} python: regular {py['regular']['median_us']:9.1f} us {py['regular']['statuses']}, "
          f"relaxed {py['relaxed']['median_us']:9.1f} us {py['relaxed']['statuses']} (x{py['ratio']:.2f})",
          flush=True)
    if native:
        try:
            from rise_cbf.harness.build.native_controller import build_native_controller

            t0 = time.perf_counter()
            fmu = build_native_controller(desc, workdir / f"native_{agents}")
            build_s = time.perf_counter() - t0
            nat = {"regular": run_native(fmu, system, plant, x0, system.config.d_bar, warmup, steps, f"r{agents}"),
                   "relaxed": run_native(fmu, system, plant, x0, RELAXED_D_BAR, warmup, steps, f"x{agents}"),
                   "build_s": round(build_s, 1)}
            nat["ratio"] = nat["relaxed"]["median_us"] / nat["regular"]["median_us"]
            row["native"] = nat
            print(f"N = {agents:3d} native: regular {nat['regular']['median_us']:9.1f} us "
                  f"{nat['regular']['statuses']}, relaxed {nat['relaxed']['median_us']:9.1f} us "
                  f"{nat['relaxed']['statuses']} (x{nat['ratio']:.2f}; build {build_s:.0f} s)", flush=True)
        except Exception as exc:  # noqa: BLE001 - a size the native backend cannot build is recorded as such
            row["native"] = f"not built: {type(exc).__name__}: {str(exc)[:400]}"
            print(f"N = {agents:3d} native: {row['native']}", flush=True)
    return row


def _cell(v) -> str:
    return f"{v:,.0f}" if v >= 100 else f"{v:.1f}"


def _backend_cells(entry) -> list:
    if not isinstance(entry, dict):
        return ["not built", "", ""]
    reg, rel = entry["regular"], entry["relaxed"]
    mark = "" if reg.get("clock") == "thread" else " (wall)"
    return [_cell(reg["median_us"]) + mark, _cell(rel["median_us"]) + mark, f"{entry['ratio']:.2f}"]


def _statuses(entry) -> str:
    if not isinstance(entry, dict):
        return ""
    return ", ".join(f"{k} {v}" for k, v in sorted(entry["relaxed"]["statuses"].items()))


def markdown(results: dict) -> str:
    """The table of docs/speed.md (median us per step; ratio = relaxed / regular, same process)."""
    head = ("agents N", "n = m", "r", "Python regular (us)", "Python relaxed (us)", "ratio",
            "native regular (us)", "native relaxed (us)", "ratio", "relaxed statuses (Python)", "load avg")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in sorted(results["rows"], key=lambda r: r["agents"]):
        load = row.get("load_average")
        cells = [str(row["agents"]), str(row["n"]), f"{row['r']:,}", *_backend_cells(row["python"]),
                 *_backend_cells(row.get("native")), _statuses(row["python"]),
                 f"{load[0]:.1f}" if load else ""]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="5,10,20,50,100")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--native", action="store_true")
    ap.add_argument("--json", default=str(ROOT / "bench" / "results_swarm.json"))
    ap.add_argument("--append", action="store_true", help="keep the JSON's rows of other N")
    args = ap.parse_args(argv)
    sizes = [int(a) for a in args.agents.split(",")]
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_swarm_") as tmp:
        for n in sizes:
            row = measure(n, Path(tmp), args.warmup, args.steps, args.native)
            row.update(load_average=[round(v, 2) for v in os.getloadavg()], steps=args.steps, warmup=args.warmup)
            rows.append(row)
    if args.append and Path(args.json).is_file():
        kept = [r for r in json.loads(Path(args.json).read_text())["rows"] if r["agents"] not in sizes]
        rows = kept + rows
    out = {"machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()},
           "h": H, "rows": sorted(rows, key=lambda r: r["agents"])}
    Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    print(markdown(out))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
