"""``rise-cbf paper --backend native`` against ``--backend python`` (issue 14, the speed targets).

1. The four paper cases over ``--stop-time`` (default 20 s) with ``--workers 1``, once per
   backend, interleaved in this process (native, python, native by default: ``--order``),
   through the CLI (``rise_cbf.harness.cli.main``: the same jobs, SSP, engine, verdicts, CSV and plots
   as a user's run). The FMU build is timed separately (``rise_cbf.harness.runs.jobs.build_job_fmus``
   wrapped with a timer) and the wall ratio python / native is printed with and without it
   (target >= 5x without), with every verdict compared and max B within 1e-5.
2. The 50 s all-native 'dnn-rise' case through our master with the C loop
   (``run_scenario`` on the native FMUs, as bench/bench_native_loop.py measures it; target
   <= 8 s), and the same case through the CLI for context, against the Python FMUs'
   verdicts: from ``--python-50`` (a summary.json of ``rise-cbf paper`` with the defaults,
   e.g. /tmp/kstudy/K5-floored/summary.json) or, with ``--run-python-50``, a run here.

    /work/venv/bin/python bench/bench_backends.py [--stop-time 20] [--order native,python,native]
        [--python-50 /tmp/kstudy/K5-floored/summary.json | --run-python-50] [--json bench/results_backends.json]

Shared 2-core machine: the load average is recorded next to every run; compare ratios of
interleaved runs, not absolute times across sessions.
"""
from __future__ import annotations

import argparse
import contextlib
import io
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

#: Verdicts that must be equal between the backends (summary.json keys).
VERDICTS = ("completed", "safe", "identified", "gain_condition_met", "qp_failures", "envelope_holds",
            "xtilde_bound_met", "monitor_trips", "steps")
CASES = ("dnn-rise", "rise", "dnn-only", "robust")


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def paper_cli(backend: str, out: Path, stop_time: float, cases=CASES) -> dict:
    """``rise-cbf paper --backend B --stop-time T --workers 1``; wall, build, summaries."""
    import rise_cbf.harness.runs.jobs as jobs
    from rise_cbf.harness.cli import main

    built = {}
    inner = jobs.build_job_fmus

    def timed(*a, **kw):
        t = time.perf_counter()
        try:
            return inner(*a, **kw)
        finally:
            built["s"] = time.perf_counter() - t

    load = _load()
    jobs.build_job_fmus = timed
    try:
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()) as text:
            rc = main(["paper", "--backend", backend, "--stop-time", f"{stop_time:g}", "--workers", "1",
                       "--cases", ",".join(cases), "--out", str(out), "--force", "--no-progress"])
        wall = time.perf_counter() - t0
    finally:
        jobs.build_job_fmus = inner
    if rc != 0:
        raise SystemExit(f"rise-cbf paper --backend {backend} failed ({rc}):\n{text.getvalue()}")
    summaries = {s["label"]: s for s in json.loads((out / "summary.json").read_text())}
    return {"backend": backend, "wall_s": round(wall, 2), "build_s": round(built["s"], 2),
            "run_s": round(wall - built["s"], 2), "load_before": load, "load_after": _load(),
            "header": [line for line in text.getvalue().splitlines() if line.startswith("backend ")],
            "cases": {k: {**{v: s.get(v) for v in VERDICTS}, "max_barrier": s.get("max_barrier"),
                          "loop_wall_s": s.get("wall_s"), "us_per_step": s.get("us_per_step"),
                          "stepping_loop": s.get("stepping_loop"), "components": s.get("components")}
                      for k, s in summaries.items()}}


def compare(a: dict, b: dict, tolerance: float = 1e-5) -> dict:
    """Per case: the verdicts that differ and |max B difference|."""
    out = {}
    for case, x in a["cases"].items():
        y = b["cases"][case]
        out[case] = {"verdicts_differ": [k for k in VERDICTS if x[k] != y[k]],
                     "max_barrier_gap": abs(x["max_barrier"] - y["max_barrier"])}
        out[case]["agree"] = not out[case]["verdicts_differ"] and out[case]["max_barrier_gap"] <= tolerance
    return out


def native_50(out: Path, stop_time: float = 50.0, preset: str = "dnn-rise") -> dict:
    """The all-native case through run_scenario (our master, the C loop), and through the CLI."""
    from rise_cbf.harness.runs.scenario_run import RunOptions, build_scenario_fmus, run_scenario
    from rise_cbf.scenarios.library import SCENARIOS

    t = time.perf_counter()
    fmus = build_scenario_fmus(SCENARIOS["paper"], out / "fmus", 2, backend="native")
    build = time.perf_counter() - t
    load = _load()
    t = time.perf_counter()
    record, summary = run_scenario(SCENARIOS["paper"], fmus, RunOptions(preset=preset, stop_time=stop_time,
                                                                        step=1e-4, backend="native"))
    total = time.perf_counter() - t
    del record
    cli = paper_cli("native", out / "cli", stop_time, cases=(preset,))
    return {"case": preset, "stop_time": stop_time, "build_s": round(build, 2), "run_scenario_s": round(total, 2),
            "loop_wall_s": summary["wall_s"], "us_per_step": summary["us_per_step"],
            "stepping_loop": summary["stepping_loop"], "components": summary["components"],
            "load_before": load, "load_after": _load(),
            "verdicts": {**{v: summary.get(v) for v in VERDICTS}, "max_barrier": summary["max_barrier"]},
            "cli": {k: cli[k] for k in ("wall_s", "build_s", "run_s", "load_before", "load_after")}}


def python_50(path: Path | None, run_here: bool, out: Path, preset: str = "dnn-rise") -> dict | None:
    if run_here:
        res = paper_cli("python", out, 50.0, cases=(preset,))
        c = res["cases"][preset]
        return {"source": "run here", **{k: res[k] for k in ("wall_s", "build_s", "run_s")},
                "verdicts": {**{v: c[v] for v in VERDICTS}, "max_barrier": c["max_barrier"]},
                "loop_wall_s": c["loop_wall_s"]}
    if path is None or not Path(path).is_file():
        return None
    rows = {s["label"]: s for s in json.loads(Path(path).read_text())}
    s = rows[preset]
    return {"source": str(path), "verdicts": {**{v: s.get(v) for v in VERDICTS}, "max_barrier": s["max_barrier"]},
            "loop_wall_s": s.get("wall_s"), "us_per_step": s.get("us_per_step"),
            "tracker_gain": s.get("tracker_gain"), "bound_form": s.get("bound_form")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--order", default="native,python,native",
                    help="the interleaved runs of part 1 (comma-separated backends)")
    ap.add_argument("--python-50", default="/tmp/kstudy/K5-floored/summary.json",
                    help="summary.json of a 50 s Python paper run with the defaults (for part 2's verdicts)")
    ap.add_argument("--run-python-50", action="store_true", help="run the 50 s Python dnn-rise case here instead")
    ap.add_argument("--skip-50", action="store_true", help="part 1 only")
    ap.add_argument("--json", default=str(ROOT / "bench" / "results_backends.json"))
    args = ap.parse_args(argv)

    results = {"machine": {"cpus": os.cpu_count(), "load_at_start": _load()}, "stop_time": args.stop_time,
               "runs": []}
    with tempfile.TemporaryDirectory(prefix="bench_backends_") as tmp:
        tmp = Path(tmp)
        for i, backend in enumerate(args.order.split(",")):
            r = paper_cli(backend, tmp / f"{i}-{backend}", args.stop_time)
            results["runs"].append(r)
            print(f"{backend:7s} paper {args.stop_time:g} s, 4 cases, --workers 1: {r['wall_s']:7.1f} s "
                  f"(build {r['build_s']:.1f} s, without it {r['run_s']:.1f} s; load {r['load_before']}"
                  f"->{r['load_after']})", flush=True)
        by = {b: [r for r in results["runs"] if r["backend"] == b] for b in ("python", "native")}
        mean = lambda rs, k: sum(r[k] for r in rs) / len(rs)  # noqa: E731
        py, nat = by["python"], by["native"]
        ratio = {"wall": round(mean(py, "wall_s") / mean(nat, "wall_s"), 2),
                 "without_build": round(mean(py, "run_s") / mean(nat, "run_s"), 2),
                 "loops": {c: round(py[0]["cases"][c]["loop_wall_s"] / nat[0]["cases"][c]["loop_wall_s"], 1)
                           if nat[0]["cases"][c]["loop_wall_s"] else None for c in CASES}}
        agreement = compare(py[0], nat[0])
        results.update(ratio=ratio, agreement=agreement, all_agree=all(v["agree"] for v in agreement.values()))
        print(f"ratio python / native: {ratio['wall']:.2f}x wall, {ratio['without_build']:.2f}x without the build "
              f"(target >= 5x); master loop per case {ratio['loops']}")
        for case, v in agreement.items():
            print(f"  {case:9s} verdicts {'equal' if not v['verdicts_differ'] else 'DIFFER: ' + ', '.join(v['verdicts_differ'])}"
                  f", |max B gap| {v['max_barrier_gap']:.2e} ({'ok' if v['agree'] else 'over 1e-5'})")
        if not args.skip_50:
            n50 = native_50(tmp / "n50")
            p50 = python_50(Path(args.python_50) if args.python_50 else None, args.run_python_50, tmp / "p50")
            results["native_50"] = n50
            results["python_50"] = p50
            print(f"dnn-rise 50 s all native, C loop ({n50['stepping_loop']}): run_scenario {n50['run_scenario_s']:.2f} s "
                  f"(loop {n50['loop_wall_s']:.2f} s, {n50['us_per_step']} us/step; target <= 8 s), CLI "
                  f"{n50['cli']['wall_s']:.1f} s (build {n50['cli']['build_s']:.1f} s); load {n50['load_before']}"
                  f"->{n50['load_after']}")
            if p50 is not None:
                gap = abs(n50["verdicts"]["max_barrier"] - p50["verdicts"]["max_barrier"])
                differ = [k for k in VERDICTS if n50["verdicts"][k] != p50["verdicts"].get(k)]
                results["agreement_50"] = {"verdicts_differ": differ, "max_barrier_gap": gap}
                print(f"  against Python ({p50['source']}): verdicts {'equal' if not differ else 'DIFFER: ' + ', '.join(differ)}"
                      f", max B {n50['verdicts']['max_barrier']:+.4e} vs {p50['verdicts']['max_barrier']:+.4e} "
                      f"(gap {gap:.1e})")
            else:
                print("  no Python 50 s figures (--python-50 FILE or --run-python-50)")
    Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
