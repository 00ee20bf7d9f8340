"""The paper loop all-native vs all-Python through the harness (issue 14).

Builds the paper's Python FMUs (rise_cbf.harness.build.paper_fmus.build_all) and the native ones (native
controller of scenarios/descriptions/paper.py, native plant, native tracker), runs the 50 s
paper cases ('rise', 'dnn-rise' by default) at h = 1e-4 with
``rise_cbf.harness.runs.scenario_run.run_scenario`` for each set and prints, per case: total wall time
of run_scenario (s), the master loop's wall time and us/step (the summary's ``wall_s``,
``us_per_step``), the verdicts, max B, and the Python / native ratio. ``native+c-loop`` is the
native set with the master's stepping loop in C (:mod:`rise_cbf.harness.engines.c_loop`, the same calls, the
same record).

    /work/venv/bin/python bench/bench_native_loop.py [--stop-time 50] [--presets rise dnn-rise]
                                                     [--skip-python] [--json out.json]

Noisy on a shared 2-core machine: note the load next to any figure quoted.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the checkout, for bench.checkout
from bench.checkout import use_checkout  # noqa: E402

use_checkout(ROOT)  # this checkout, installed or not

VERDICTS = ("completed", "safe", "envelope_holds", "xtilde_bound_met", "identified", "gain_condition_met",
            "qp_failures", "monitor_trips")


def build(out: Path) -> dict:
    from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION, build_all
    from rise_cbf.harness.build.native_controller import build_native_controller
    from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker
    from rise_cbf.scenarios.library import SCENARIOS

    t0 = time.perf_counter()
    python = build_all(out / "python")
    t1 = time.perf_counter()
    native = {"controller": build_native_controller(PAPER_DESCRIPTION, out / "native"),
              "plant": build_native_plant(SCENARIOS["paper"].plant_ref, out / "native"),
              "tracker": build_native_tracker(out / "native")}
    t2 = time.perf_counter()
    print(f"build: python {t1 - t0:.1f} s, native {t2 - t1:.1f} s")
    return {"python": python, "native": native}


def run(fmus: dict, preset: str, stop_time: float, step: float, c_loop: bool = False) -> dict:
    import rise_cbf.harness.engines.master as master
    from rise_cbf.harness.engines.c_loop import run_master_c
    from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario
    from rise_cbf.scenarios.library import SCENARIOS

    python_run = master.CoSimulation.run
    if c_loop:  # the stepping loop in C (rise_cbf.harness.engines.c_loop), not yet wired into the harness
        master.CoSimulation.run = lambda self, *a, **kw: run_master_c(self, *a, **kw)
    try:
        t0 = time.perf_counter()
        _, summary = run_scenario(SCENARIOS["paper"], fmus, RunOptions(preset=preset, stop_time=stop_time,
                                                                       step=step))
        wall = time.perf_counter() - t0
    finally:
        master.CoSimulation.run = python_run
    out = {"wall_total_s": round(wall, 3), "loop_wall_s": summary.get("wall_s"),
           "us_per_step": summary.get("us_per_step"), "max_barrier": summary.get("max_barrier"),
           "t_max_barrier": summary.get("t_max_barrier"), "final_dtilde": summary.get("final_dtilde"),
           "steps": summary.get("steps")}
    out.update({k: summary.get(k) for k in VERDICTS})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=50.0)
    ap.add_argument("--step", type=float, default=1e-4)
    ap.add_argument("--presets", nargs="+", default=["rise", "dnn-rise"])
    ap.add_argument("--skip-python", action="store_true")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    results = {"stop_time": args.stop_time, "step": args.step, "loadavg": os.getloadavg(), "cases": {}}
    with tempfile.TemporaryDirectory(prefix="bench_native_loop_") as tmp:
        sets = build(Path(tmp))
        for preset in args.presets:
            case = {}
            for label in ("native", "native+c-loop") + (() if args.skip_python else ("python",)):
                case[label] = r = run(sets[label.split("+")[0]], preset, args.stop_time, args.step,
                                      c_loop=label.endswith("c-loop"))
                print(f"{preset:9s} {label:13s} total {r['wall_total_s']:7.2f} s  loop {r['loop_wall_s']:7.2f} s  "
                      f"{r['us_per_step']:7.2f} us/step  max B {r['max_barrier']:+.6e}  "
                      + " ".join(f"{k}={r[k]}" for k in VERDICTS), flush=True)
            if "python" in case:
                n, p = case["native"], case["python"]
                case["ratio_total"] = round(p["wall_total_s"] / n["wall_total_s"], 2)
                case["ratio_loop"] = round(p["loop_wall_s"] / n["loop_wall_s"], 2)
                case["same_verdicts"] = all(n[k] == p[k] for k in VERDICTS)
                case["max_barrier_diff"] = abs(n["max_barrier"] - p["max_barrier"])
                c = case["native+c-loop"]
                case["ratio_total_c_loop"] = round(p["wall_total_s"] / c["wall_total_s"], 2)
                case["c_loop_same_as_native"] = all(c[k] == n[k] for k in VERDICTS + ("max_barrier", "final_dtilde"))
                print(f"{preset:9s} ratio python/native: total {case['ratio_total']}x, loop {case['ratio_loop']}x; "
                      f"same verdicts: {case['same_verdicts']}; |max B diff| {case['max_barrier_diff']:.3e}; with the C "
                      f"loop: total {case['ratio_total_c_loop']}x (same figures as native: {case['c_loop_same_as_native']})")
            results["cases"][preset] = case
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
