"""Write every results table of the README and the docs from its results file.

    python docs/tables.py            # rewrite the tables between their markers
    python docs/tables.py --check    # write nothing; exit 1 and name the stale tables

A generated table sits in its page between two markers::

    <!-- table: NAME (docs/tables.py, from RESULTS FILES) -->
    | ... |
    <!-- end table: NAME -->

and :data:`TABLES` says, for each NAME, its page, the results files it is made from and the
function that makes it. Every figure of such a table comes from those files: to change one,
rerun what wrote the results file (the command is in the page) and then this script.
``tests/test_doc_tables.py`` regenerates each table and compares it with the page, so a table
that no longer matches its results file fails the suite. Tables with no results file behind
them are listed in :data:`UNGENERATED`, with the reason.
"""
from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

ROOT = Path(__file__).resolve().parents[1]

BEGIN = "<!-- table: {name} (docs/tables.py, from {sources}) -->"
END = "<!-- end table: {name} -->"
_BLOCK = re.compile(r"^([ \t]*)<!-- table: (?P<name>[\w-]+) \(docs/tables\.py, from (?P<sources>[^)]*)\) -->\n"
                    r"(?P<body>.*?)^[ \t]*<!-- end table: (?P=name) -->$", re.S | re.M)
_ANY_MARKER = re.compile(r"^[ \t]*<!-- (?:end )?table: ([\w-]+)", re.M)  # a line of its own, not in prose

#: The paper's four cases, in the order of its Sec. V.
CASES = ("dnn-rise", "rise", "dnn-only", "robust")


@dataclass(frozen=True)
class Table:
    """One generated table: where it is, what it is made from, and how."""

    name: str
    page: str
    sources: tuple
    render: Callable[[Path], str]

    def begin(self) -> str:
        return BEGIN.format(name=self.name, sources=", ".join(self.sources))


# --- reading and formatting -----------------------------------------------------------------

def _json(root: Path, name: str):
    return json.loads((root / name).read_text(encoding="utf-8"))


def _csv(root: Path, name: str) -> list:
    with open(root / name, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _by_case(rows: list) -> dict:
    return {row["case"]: row for row in rows}


def _bench_module(root: Path, name: str):
    """A script of ``bench/`` (not a package), loaded by path for its table function; what its
    import sets in this process (``sys.path``, ``OPENBLAS_NUM_THREADS``) is undone."""
    path = (root / "bench" / f"{name}.py").resolve()
    spec = importlib.util.spec_from_file_location(f"_bench_{name}_{abs(hash(str(path)))}", path)
    module = sys.modules.get(spec.name)
    if module is None:
        environment, search_path = dict(os.environ), list(sys.path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses look their module up
        try:
            spec.loader.exec_module(module)
        finally:
            os.environ.clear()
            os.environ.update(environment)
            sys.path[:] = search_path
    return module


def sig(x: float, digits: int, sign: bool = False, keep_zeros: bool = False) -> str:
    """``x`` to ``digits`` significant digits (``'+'`` with ``sign``; trailing zeros kept with
    ``keep_zeros``: 15.0, not 15)."""
    return f"{x:{'+' if sign else ''}{'#' if keep_zeros else ''}.{digits}g}"


def yes_no(value: bool, bold_no: bool = True) -> str:
    return "yes" if value else ("**no**" if bold_no else "no")


def non_optimal(row: dict) -> int:
    """QP solves that did not end optimal."""
    return sum(n for status, n in row.get("qp_status_counts", {}).items() if status != "optimal")


def markdown_table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    lines += [re.sub(r"\|  (?=\|)", "| ", "| " + " | ".join(str(c) for c in row) + " |") for row in rows]
    return "\n".join(lines)


def _paper_max_b(row: dict) -> str:
    """The paper's figure as the summary holds it (it gives no number for 'rise': safe)."""
    value = row["paper"].get("max_barrier")
    return "safe" if value is None else str(value)


def _max_b_short(value: float) -> str:
    """-0.00083, +0.2597: four decimals, five below 0.01."""
    return f"{value:+.5f}" if abs(value) < 0.01 else f"{value:+.4f}"


def _floor(value: float) -> str:
    return sig(value, 2) if value < 0.1 else sig(value, 3)


# --- the paper's Sec. V (docs/paper_summary_50s.json) -----------------------------------------

PAPER_SUMMARY = "docs/paper_summary_50s.json"
TRACKER_GAIN = "docs/studies/tracker_gain.json"


def paper_table(root: Path) -> str:
    """README: the four cases over 50 s against the paper's figures."""
    head = ["case", "max B, ours (t)", "max B, paper", "safe", "floor of ‖d̃‖", "identified",
            "c1 / c2, closed loop", "c1 / c2, training data", "c1 / c2, paper",
            "beta req. (7): closed loop / training / paper", "QP non-optimal", "worst residual"]
    rows = []
    for row in _json(root, PAPER_SUMMARY):
        observer = row["mode"] == "rise"
        paper = row["paper"]
        rows.append([
            f"`{row['case']}`" + (f" (beta {row['beta']:g})" if observer else ""),
            f"{_max_b_short(row['max_barrier'])} ({row['t_max_barrier']:.1f} s)",
            _paper_max_b(row),
            yes_no(row["safe"]),
            _floor(row["dtilde_floor"]),
            yes_no(row["identified"]) if observer else "no observer",
            f"{sig(row['c1'], 3)} / {sig(row['c2'], 3)}",
            f"{sig(row['c1_training'], 3)} / {sig(row['c2_training'], 3)}",
            f"{paper['c1']} / {paper['c2']}" if observer else "-",
            (f"{sig(row['beta_required'], 3)} / {sig(row['beta_required_training'], 3)} / "
             f"{paper['beta_required']}") if observer else "-",
            non_optimal(row),
            f"{row['qp_max_residual']:.1e}",
        ])
    return markdown_table(head, rows)


def paper_rates_table(root: Path) -> str:
    """docs/paper_results.md: c1, c2 and the beta (7) requires, by source, for the two RISE cases."""
    summary = _by_case(_json(root, PAPER_SUMMARY))
    gains = _json(root, TRACKER_GAIN)
    k1 = {r["case"]: r for r in gains if r["K"] == 1 and r["bound"] == "floored"}
    rows = []
    for case, label in (("dnn-rise", "DNN + RISE"), ("rise", "RISE alone")):
        s = summary[case]
        paper = s["paper"]
        beta = f"{s['beta']:g}"
        rows += [
            [label, "paper", str(paper["c1"]), str(paper["c2"]), str(paper["beta_required"]), beta],
            [label, "training data", sig(s["c1_training"], 3), sig(s["c2_training"], 3),
             sig(s["beta_required_training"], 3), beta],
            [label, f"closed loop, {s['stop_time']:g} s, K = {s['tracker_gain']:g}", sig(s["c1"], 3),
             sig(s["c2"], 3), sig(s["beta_required"], 3), beta],
            [label, f"closed loop, {k1[case]['stop_time']:g} s, K = 1", sig(k1[case]["c1"], 3),
             sig(k1[case]["c2"], 3), sig(k1[case]["beta_required"], 3), beta],
        ]
    return markdown_table(["case", "source", "c1", "c2", "beta required by (7)", "beta used"], rows)


def tracker_gain_table(root: Path) -> str:
    """docs/studies.md: the four cases for every tracker gain K and both bound forms."""
    return _bench_module(root, "study_tracker_gain").table(_json(root, TRACKER_GAIN))


# --- the engines (docs/paper_summary_50s.json, docs/paper_summary_50s_jacobi.json) ------------

PAPER_SUMMARY_JACOBI = "docs/paper_summary_50s_jacobi.json"


def engines_table(root: Path) -> str:
    """docs/engines.md: the four cases under Gauss-Seidel and Jacobi coupling (= libcosim)."""
    gs = _by_case(_json(root, PAPER_SUMMARY))
    jacobi = _by_case(_json(root, PAPER_SUMMARY_JACOBI))
    head = ["case", "max B, fmpy Gauss-Seidel (t)", "max B, fmpy Jacobi = libcosim (t)", "safe GS / J",
            "identified GS / J", "(7) met GS / J", "floor of ‖d̃‖ GS / J"]
    rows = []
    for case in CASES:
        g, j = gs[case], jacobi[case]
        observer = g["mode"] == "rise"
        rows.append([
            case,
            f"{_max_b_short(g['max_barrier'])} ({g['t_max_barrier']:.1f} s)",
            f"{_max_b_short(j['max_barrier'])} ({j['t_max_barrier']:.1f} s)",
            f"{yes_no(g['safe'], False)} / {yes_no(j['safe'], False)}",
            f"{yes_no(g['identified'], False)} / {yes_no(j['identified'], False)}",
            f"{yes_no(g['gain_condition_met'], False)} / {yes_no(j['gain_condition_met'], False)}"
            if observer else "n/a",
            f"{sig(g['dtilde_floor'], 3)} / {sig(j['dtilde_floor'], 3)}",
        ])
    return markdown_table(head, rows)


# --- the backends (bench/results_backends.json, bench/results_native_loop.json) ---------------

BACKENDS = "bench/results_backends.json"
NATIVE_LOOP = "bench/results_native_loop.json"


def _runs(results: dict, backend: str) -> list:
    return [run for run in results["runs"] if run["backend"] == backend]


def backends_table(root: Path) -> str:
    """README: ``rise-cbf paper --stop-time 20 --workers 1`` with either backend."""
    results = _json(root, BACKENDS)
    python = _runs(results, "python")[0]["wall_s"]
    native = [run["wall_s"] for run in _runs(results, "native")]
    native_mean = sum(native) / len(native)
    head = ["backend", "what runs", f"`rise-cbf paper --stop-time {results['stop_time']:g} --workers 1` (4 cases)",
            "ratio"]
    rows = [["`--backend python` (default)", "pythonfmu controller, plant and tracker; Python master loop",
             f"{python:.0f} s", "1x"],
            ["`--backend native`", "C controller, plant and tracker (no Python at run time); C stepping loop",
             f"{native_mean:.1f} s", f"{results['ratio']['wall']:.1f}x"]]
    return markdown_table(head, rows)


def backends_detail_table(root: Path) -> str:
    """docs/native_controller.md: the same runs, with the build and the master loop."""
    results = _json(root, BACKENDS)
    python = _runs(results, "python")[0]
    native = _runs(results, "native")
    loops = results["ratio"]["loops"].values()
    n50 = results["native_50"]
    steps = n50["verdicts"]["steps"]
    head = ["backend", "what runs", "wall (build)", "without the build", "master loop per case"]
    rows = [["python", "pythonfmu controller, plant, tracker; Python loop",
             f"{python['wall_s']:.1f} s ({python['build_s']:.1f} s)", f"{python['run_s']:.1f} s",
             f"{min(loops):.0f}-{max(loops):.0f}x the C loop's"],
            ["native", "C controller, plant, tracker; C loop",
             " / ".join(f"{r['wall_s']:.1f}" for r in native) + " s ("
             + " / ".join(f"{r['build_s']:.1f}" for r in native) + " s)",
             " / ".join(f"{r['run_s']:.1f}" for r in native) + " s",
             f"{n50['loop_wall_s']:.2f} s for {steps:,} steps ({n50['case']}, {n50['stop_time']:g} s)"]]
    return markdown_table(head, rows)


_LOOP_SETS = (("python", "Python FMUs"), ("native", "all native"), ("native+c-loop", "all native + C loop"))


def _loop_verdicts(run: dict) -> str:
    words = ["safe" if run["safe"] else "unsafe", "envelope held" if run["envelope_holds"] else "envelope not held"]
    if run["monitor_trips"]:
        words.append(f"{run['monitor_trips']} monitor trips")
    return ", ".join(words)


def _per_step(us: float) -> str:
    """203, 16.3, 1.33, 0.73: three digits, two decimals at most."""
    return f"{us:.0f}" if us >= 100 else f"{us:.1f}" if us >= 10 else f"{us:.2f}"


def native_loop_table(root: Path) -> str:
    """docs/native_plants.md: the 50 s paper cases with the Python FMUs, all native, and the C loop."""
    results = _json(root, NATIVE_LOOP)
    rows = []
    for case in ("rise", "dnn-rise"):
        runs = results["cases"][case]
        reference = _loop_verdicts(runs["python"])
        for key, label in _LOOP_SETS:
            run = runs[key]
            verdicts = _loop_verdicts(run)
            rows.append([case, label, f"{run['wall_total_s']:.1f} s", f"{run['loop_wall_s']:.2g} s"
                         if run["loop_wall_s"] < 1 else f"{run['loop_wall_s']:.1f} s",
                         _per_step(run["us_per_step"]), f"{run['max_barrier']:+.3e}".replace("e-04", "e-4"),
                         "same" if key != "python" and verdicts == reference else verdicts])
    return markdown_table(["case", "set", "run_scenario total", "loop", "us/step", "max B", "verdicts"], rows)


# --- the studies (docs/studies/*.csv, docs/matrix.json) ----------------------------------------

BETA_SWEEP = "docs/studies/beta_paper.csv"
STEP_SWEEPS = ("docs/studies/step_paper.csv", "docs/studies/step_library.csv")
MATRIX = "docs/matrix.json"
#: The betas the page shows (the sweep has 0.2 and 0.3 too).
BETA_COLUMNS = (0.1, 0.35, 0.5, 0.75, 1, 1.5, 2, 2.5, 3, 4, 6)


def _true(value: str) -> bool:
    return value.strip().lower() == "true"


def beta_table(root: Path) -> str:
    """docs/studies.md: the floor of ‖d̃‖ (bold: identified) and max B (bold: the smallest safe
    beta) against beta, with and without the DNN."""
    rows = _csv(root, BETA_SWEEP)
    lines = []
    for dnn, label in (("True", "with DNN"), ("False", "without")):
        points = {float(r["beta"]): r for r in rows if r["secondary_model"] == dnn and r["scenario"] == "paper"}
        floors, maxima, safe_seen = [], [], False
        for beta in BETA_COLUMNS:
            r = points[beta]
            floor = float(r["dtilde_floor"])
            text = f"{floor:#.2g}" if floor < 0.1 else f"{floor:.3f}"
            floors.append(f"**{text}**" if _true(r["identified"]) else text)
            value = float(r["max_barrier"])
            text = f"{value:+.4f}" if abs(value) < 0.01 else f"{value:+.3f}"
            first_safe = value <= 0 and not safe_seen
            safe_seen |= value <= 0
            maxima.append(f"**{text}**" if first_safe else text)
        lines += [[f"{label}: floor of ‖d̃‖", *floors], [f"{label}: max B", *maxima]]
    return markdown_table(["beta", *(f"{b:g}" for b in BETA_COLUMNS)], lines)


def _step_cell(row: Optional[dict]) -> str:
    if row is None:
        return ""
    closest = float(row["closest_approach"])
    text = f"{closest:.1e}".replace("e-0", "e-") if abs(closest) < 1e-3 else f"{closest:.4f}"
    return f"{float(row['dtilde_floor']):.4f} / " + (f"**{text}**" if closest < 0 else text)


def step_table(root: Path) -> str:
    """docs/studies.md: the floor of ‖d̃‖ and the closest approach against the communication step."""
    rows = [r for name in STEP_SWEEPS for r in _csv(root, name)]
    steps = sorted({float(r["step"]) for r in rows})
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    head = ["h (s)", *(_step_label(h) for h in steps)]
    table = []
    for scenario in scenarios:
        by_step = {float(r["step"]): r for r in rows if r["scenario"] == scenario}
        table.append([f"{scenario}: floor / closest approach", *(_step_cell(by_step.get(h)) for h in steps)])
    return markdown_table(head, table)


def _step_label(h: float) -> str:
    mantissa, exponent = f"{h:e}".split("e")
    return f"{float(mantissa):g}e{int(exponent)}"


def matrix_table(root: Path) -> str:
    """docs/studies.md: every library scenario in every mode, the FMI variants compared."""
    rows = _json(root, MATRIX)
    groups = {}
    for r in rows:
        groups.setdefault((r["case"], r["mode"]), []).append(r)
    compared = ("safe", "max_barrier", "closest_approach", "mean_du_norm", "identified", "dtilde_floor",
                "worst_envelope_ratio", "gain_condition_met", "beta_required")
    head = ["scenario", "mode", "safe", "max B", "closest approach", "mean ‖u - u_nom‖", "identified",
            "floor of ‖d̃‖", "envelope ratio", "(7) met (beta req.)", "QP non-optimal",
            "FMI 2 CS = FMI 3 CS = FMI 3 ME"]
    table = []
    for (scenario, mode), runs in groups.items():
        r = runs[0]
        same = all(all(other[k] == r[k] for k in compared) for other in runs[1:])
        table.append([
            f"`{scenario}`", mode, yes_no(r["safe"]), sig(r["max_barrier"], 4, sign=True),
            sig(r["closest_approach"], 4), sig(r["mean_du_norm"], 3), yes_no(r["identified"]),
            sig(r["dtilde_floor"], 3), sig(r["worst_envelope_ratio"], 3),
            f"{yes_no(r['gain_condition_met'])} ({sig(r['beta_required'], 3)})" if mode == "rise" else "n/a",
            max(non_optimal(run) for run in runs),
            f"{'identical' if same else 'different'} ({len(runs)} runs)"])
    return markdown_table(head, table)


# --- the reproducibility study (docs/studies/reproducibility.json) ------------------------------

REPRODUCIBILITY = "docs/studies/reproducibility.json"


def reproducibility_table(root: Path) -> str:
    """docs/developers.md: verdicts, figures and goldens over the study's variants."""
    study = _bench_module(root, "study_reproducibility")
    measured = _json(root, REPRODUCIBILITY)["measured"]
    return study.markdown(measured, study.tolerances(measured))


# --- the secondary model (its training report, stored in the shipped weights) ------------------

SECONDARY_MODEL = "fmu_src/rise_cbf_filter/data/secondary_model.npz"


def secondary_model_table(root: Path) -> str:
    """docs/secondary_model.md: the training report of the shipped weights (``meta_report_*``)."""
    import numpy as np

    with np.load(root / SECONDARY_MODEL) as weights:
        report = {k[len("meta_report_"):]: weights[k] for k in weights.files if k.startswith("meta_report_")}

    def pair(values, digits: int) -> str:
        return ", ".join(f"{v:.{digits}f}" for v in values)

    rows = [
        ["initial loss (MSE vs noisy labels)", f"{float(report['initial_loss']):.2f}"],
        [f"final loss (MSE vs noisy labels, mean over {int(report['n_samples'])} x 2 entries)",
         f"{float(report['final_loss']):.4f}"],
        ["MSE of the true f_k vs the labels (noise level, for scale)", f"{float(report['label_noise_mse']):.3f}"],
        ["RMS of f_k - f_hat on the training states, sqrt(mean ‖·‖²)",
         f"{float(report['rms_error_train']):.3f} (per component {pair(report['rms_error_train_per_component'], 4)})"],
        ["max ‖f_k - f_hat‖₂ on a 101 x 101 grid of [-1, 1]²",
         f"{float(report['max_error_square']):.3f} (max abs per component "
         f"{pair(report['max_abs_error_square_per_component'], 3)})"],
        ["mean residual f_k - f_hat on that grid", f"({pair(report['mean_residual_square'], 4)})"],
        ["max spectral norm of d(f_k - f_hat)/dx on that grid",
         f"{float(report['max_residual_jacobian_norm_square']):.3f}"],
    ]
    return markdown_table(["quantity", "value"], rows)


# --- the QP's scaling (bench/results_qp_scaling.json) -----------------------------------------

QP_SCALING = "bench/results_qp_scaling.json"
SWARM = "bench/results_swarm.json"


def qp_scaling_table(root: Path) -> str:
    """docs/qp_scaling.md: the step's cost against the QP's size, per solver."""
    return _bench_module(root, "bench_qp_scaling").markdown(_json(root, QP_SCALING))


def swarm_table(root: Path) -> str:
    """docs/speed.md: the swarm's regular and relaxed steps against N, Python and native."""
    return _bench_module(root, "bench_swarm").markdown(_json(root, SWARM))


TABLES = {t.name: t for t in [
    Table("paper", "README.md", (PAPER_SUMMARY,), paper_table),
    Table("backends", "README.md", (BACKENDS,), backends_table),
    Table("paper-rates", "docs/paper_results.md", (PAPER_SUMMARY, TRACKER_GAIN), paper_rates_table),
    Table("engines", "docs/engines.md", (PAPER_SUMMARY, PAPER_SUMMARY_JACOBI), engines_table),
    Table("backends-detail", "docs/native_controller.md", (BACKENDS,), backends_detail_table),
    Table("native-loop", "docs/native_plants.md", (NATIVE_LOOP,), native_loop_table),
    Table("tracker-gain", "docs/studies.md", (TRACKER_GAIN,), tracker_gain_table),
    Table("beta", "docs/studies.md", (BETA_SWEEP,), beta_table),
    Table("step", "docs/studies.md", STEP_SWEEPS, step_table),
    Table("matrix", "docs/studies.md", (MATRIX,), matrix_table),
    Table("reproducibility", "docs/developers.md", (REPRODUCIBILITY,), reproducibility_table),
    Table("qp-scaling", "docs/qp_scaling.md", (QP_SCALING,), qp_scaling_table),
    Table("secondary-model", "docs/secondary_model.md", (SECONDARY_MODEL,), secondary_model_table),
    Table("swarm", "docs/speed.md", (SWARM,), swarm_table),
]}

#: Tables with figures that are not generated: (page, the table's first cell) -> why. Either
#: they are not results (settings, definitions), or no results file holds their figures today.
UNGENERATED = {
    ("README.md", "file"): "not results: the files a run writes",
    ("README.md", "verdict"): "not results: what each verdict means",
    ("docs/developers.md", "#"): "no results file: two runs' pytest --durations, copied by hand",
    ("docs/developers.md", "folder"): "not results: the layout",
    ("docs/engines.md", "what"): "not results: how the model-exchange engine integrates and handles events",
    ("docs/failure_policy.md", "code"): "not results: the fault and QP status codes",
    ("docs/failure_policy.md", "case tried"): "not results: the inputs tried, each with the test that shows it",
    ("docs/failure_policy.md", "case (issue 12)"): "not results: what changed, each with the test that shows it",
    ("docs/failure_policy.md", "build"): "no results file: bench/bench_instantiate.py prints its figures",
    ("docs/native_controller.md", "case"): "no results file: the deviations tests/test_native_controller.py "
                                           "measured, copied by hand",
    ("docs/native_controller.md", "platform"): "no results file: the deviations tests/test_native_platforms.py "
                                               "prints, copied by hand",
    ("docs/native_plants.md", "plant"): "no results file: the deviations tests/test_native_plants.py measured",
    ("docs/paper_results.md", "case"): "not results: the four cases' settings",
    ("docs/qp_scaling.md", "value"): "not results: the solver settings",
    ("docs/remark7_search.md", "design"): "no results file: validate_description's margins and times, by hand",
    ("docs/remark7_search.md", "description"): "no results file: validate_description's margins and times, by hand",
    ("docs/remark7_search.md", "jet width (m)"): "no results file: counted by hand from the search",
    ("docs/secondary_model.md", "noise mean"): "no results file: exploratory in-process calibration runs",
    ("docs/secondary_model.md", "model"): "no results file for the previous DNN's row (the other two are "
                                          "docs/paper_summary_50s.json's)",
    ("docs/speed.md", "figure"): "no results file for the 'before' column (bench/results_full.json holds "
                                 "the 'after' one)",
    ("docs/speed.md", "kernel"): "no results file: bench/bench_kernels.py prints its figures",
    ("docs/studies.md", "study"): "not results: the list of studies",
    ("docs/studies.md", "run (K = 5, 50 s, h = 1e-4 unless said)"): "no results file for most rows (runs with "
                                                                     "the previous DNN; the first rows are "
                                                                     "docs/studies/tracker_gain.json's)",
    ("docs/studies/sampled.md", "case"): "no results file: study_sampled_bound.py's table of runs not kept "
                                         "(previous DNN)",
    ("docs/user_guide.md", "name"): "not results: the FMU's variables and parameters",
    ("docs/user_guide.md", "scenario"): "not results: the scenarios' settings",
    ("docs/user_guide.md", "option"): "not results: the run options",
    ("docs/user_guide.md", "file (in `--out`)"): "not results: the files a run writes",
}

#: A figure: a decimal or scientific number, outside inline code.
_FIGURE = re.compile(r"(?<![\w.])[-+]?(?:\d+\.\d+|\d+(?:\.\d+)?e[-+]?\d+)(?![\d.])")
_RULE = re.compile(r"\s*\|(?:\s*:?-+:?\s*\|)+\s*$")


# --- pages --------------------------------------------------------------------------------------

def result_pages(root: Path = ROOT) -> list:
    """The pages whose tables are checked: the README and every page under docs/."""
    return ["README.md", *sorted(p.relative_to(root).as_posix() for p in (root / "docs").rglob("*.md"))]


def figure_tables(root: Path = ROOT) -> list:
    """(page, first cell, generated) of every Markdown table with a figure in its rows."""
    found = []
    for page in result_pages(root):
        lines = (root / page).read_text(encoding="utf-8").split("\n")
        generated, i = None, 0
        while i < len(lines):
            line = lines[i].strip()
            if line.startswith("<!-- table:"):
                generated = line
            elif line.startswith("<!-- end table:"):
                generated = None
            elif line.startswith("|") and i + 1 < len(lines) and _RULE.match(lines[i + 1]):
                j = i + 2
                while j < len(lines) and lines[j].strip().startswith("|"):
                    j += 1
                rows = re.sub(r"`[^`]*`", "", "\n".join(lines[i + 2:j]))
                if _FIGURE.search(rows):
                    found.append((page, line.split("|")[1].strip(), generated is not None))
                i = j
                continue
            i += 1
    return found


def blocks(text: str) -> dict:
    """name -> (indent, sources, body) of the generated tables in a page's text."""
    found = {}
    for match in _BLOCK.finditer(text):
        if match.group("name") in found:
            raise ValueError(f"table {match.group('name')!r}: got two blocks in one page, expected one")
        found[match.group("name")] = (match.group(1), match.group("sources"), match.group("body"))
    return found


def markers(text: str) -> list:
    """Every table name a marker in the text names (opening and closing)."""
    return _ANY_MARKER.findall(text)


def block_text(table: Table, body: str, indent: str = "") -> str:
    lines = [table.begin(), *body.split("\n"), END.format(name=table.name)]
    return "\n".join(indent + line if line else line for line in lines)


def rewrite(text: str, tables: Sequence[Table], root: Path) -> str:
    """The page's text with each of ``tables`` regenerated between its markers."""
    for table in tables:
        found = blocks(text)
        if table.name not in found:
            raise ValueError(f"table {table.name!r}: got no markers in {table.page}, expected "
                             f"'{table.begin()}' ... '{END.format(name=table.name)}'")
        indent = found[table.name][0]
        match = next(m for m in _BLOCK.finditer(text) if m.group("name") == table.name)
        text = text[:match.start()] + block_text(table, table.render(root), indent) + text[match.end():]
    return text


def _pages(tables: Sequence[Table]) -> dict:
    pages = {}
    for table in tables:
        pages.setdefault(table.page, []).append(table)
    return pages


def stale(root: Path = ROOT, tables: Optional[Sequence[Table]] = None) -> list:
    """Names of the tables whose page does not hold what their results files give."""
    found = []
    for page, group in _pages(tables or list(TABLES.values())).items():
        text = (root / page).read_text(encoding="utf-8")
        fresh = rewrite(text, group, root)
        now, then = blocks(text), blocks(fresh)
        found += [t.name for t in group if now.get(t.name) != then.get(t.name)]
    return found


def write(root: Path = ROOT, tables: Optional[Sequence[Table]] = None) -> list:
    """Rewrite the tables in their pages (all made first: an error writes nothing); the pages changed."""
    fresh = {}
    for page, group in _pages(tables or list(TABLES.values())).items():
        text = (root / page).read_text(encoding="utf-8")
        new = rewrite(text, group, root)
        if new != text:
            fresh[page] = new
    for page, text in fresh.items():
        (root / page).write_text(text, encoding="utf-8")
    return sorted(fresh)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a table is stale")
    args = parser.parse_args(argv)
    if args.check:
        names = stale()
        for name in names:
            table = TABLES[name]
            print(f"stale: table {name!r} in {table.page} (from {', '.join(table.sources)}): "
                  f"run python docs/tables.py")
        return 1 if names else 0
    for page in write():
        print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
