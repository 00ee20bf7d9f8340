"""How ``paper``, ``run`` and ``matrix`` run their jobs and report them: the backend's header
line, the jobs, the JSON of their summaries, the table, what was written, the exit code."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from rise_cbf.harness.runs.jobs import run_jobs
from rise_cbf.harness.runs.loop_settings import SettingError
from rise_cbf.harness.runs.plant_binding import CouplingError
from rise_cbf.harness.runs.processes import was_interrupted
from rise_cbf.harness.runs.scenario_run import backend_plan, plan_text


def wrote_line(json_path: Path, summaries, out: Path, t0: float) -> str:
    """``wrote ...``: the JSON and the CSVs and plots the runs actually wrote."""
    csvs = sum(1 for s in summaries if s.get("csv"))
    plots = sum(len(s.get("plots") or ()) for s in summaries)
    files = f"{csvs} CSV{'' if csvs == 1 else 's'} and {plots} PNG plot{'' if plots == 1 else 's'} into {out}" \
        if csvs or plots else "no CSV or plot (no run recorded enough steps)"
    return f"wrote {json_path}, {files} ({time.perf_counter() - t0:.0f} s)"


def matrix_table(summaries) -> str:
    """The table ``matrix`` prints: one row per run, then the runs that stopped and the engine comparisons."""
    columns = ("label", "tool", "bound", "safe", "max_barrier", "closest_approach", "mean_du_norm", "identified",
               "dtilde_floor", "worst_envelope_ratio", "gain_condition_met", "beta_required", "qp_failures")
    header = ["run", "tool", "bound", "safe", "max B", "closest", "mean|u-u_nom|", "ident.", "floor", "env.ratio",
              "(7) met", "beta req", "QP fails"]
    formats = {"max_barrier": "+.3e", "closest_approach": ".3e"}  # margins of ~1e-3 need the digits
    #: without ground truth, the measured figures (rise_cbf.harness.runs.verdicts.MeasuredIdentification)
    measured = {"dtilde_floor": "d_residual_floor", "worst_envelope_ratio": "xtilde_worst_ratio"}
    rows = []
    for s in summaries:
        cells = []
        for key in columns:
            v = s.get(measured[key] if s.get("identification_basis") == "measured" and key in measured else key)
            if isinstance(v, bool):
                cells.append("yes" if v else "NO")
            elif isinstance(v, float):
                cells.append(format(v, formats.get(key, ".4g")))
            elif v is None:
                cells.append("n/a")
            else:
                cells.append(str(v))
        rows.append(cells)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    line = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, widths))  # noqa: E731
    out = [line(header), line(["-" * w for w in widths])] + [line(r) for r in rows]
    out += [f"{s['label']}: stopped: {s['error']}" for s in summaries if s.get("error")]
    out += [f"{s['label']}: against {s['engine_reference']['label']} ({s['engine_reference']['coupling']}): verdicts "
            f"{'agree' if s['verdicts_agree'] else 'DIFFER'}, largest gap in plant outputs and B "
            f"{s.get('engine_gap', float('nan')):.3g}" for s in summaries if s.get("engine_reference")]
    return "\n".join(out)


def run_jobs_and_report(jobs, args, json_name, keep_ssp: bool, table=None, csv_interval: float = 0.01,
                        augment=None) -> int:
    """Run the jobs (:func:`rise_cbf.harness.runs.jobs.run_jobs`), write ``json_name``, print
    ``table(summaries)`` (the matrix table by default) and what was written; for a
    ``run`` or ``paper`` whose runs all failed before recording, only their errors.
    ``augment(summaries)`` adds figures that are not a run's own before they are written."""
    out = Path(args.out)
    t0 = time.perf_counter()
    try:
        summaries = run_jobs(jobs, out, workers=args.workers, csv_interval=csv_interval,
                             show_progress=not args.no_progress, keep_ssp=keep_ssp)
    except (SettingError, CouplingError) as err:  # raised after the build, before any run
        print(f"rise-cbf {args.command}: {err}", file=sys.stderr)
        return 2
    if args.command in ("run", "paper") and not any(s.get("csv") for s in summaries):
        # the runs failed before they recorded anything: their errors, and no results to write
        for s in summaries:
            print(f"rise-cbf {args.command}: {s['label']}: {s.get('error') or 'recorded fewer than 3 steps'}",
                  file=sys.stderr)
        return exit_code(summaries) or 1
    if augment is not None:
        augment(summaries)
    with open(out / json_name, "w") as fh:
        json.dump(summaries, fh, indent=2)
        fh.write("\n")
    print((table or matrix_table)(summaries))
    print(wrote_line(out / json_name, summaries, out, t0))
    return exit_code(summaries)


def exit_code(summaries) -> int:
    """0 all completed, 130 interrupted by the user (what a shell reports for SIGINT), 1 otherwise."""
    if was_interrupted(summaries):
        return 130
    return 0 if all(s.get("completed") for s in summaries) else 1


def print_backend(jobs) -> None:
    """The header line(s) of a native run: what each component is, which stepping loop runs."""
    lines = []
    for job in jobs:
        if job.options.backend == "python":
            continue
        text = plan_text(backend_plan(job.definition, job.options), job.options)
        label = f"{job.name} fmi{job.options.fmi}-{job.options.interface} {job.options.tool}: "
        if (label, text) not in lines:
            lines.append((label, text))
    if len({t for _, t in lines}) == 1:
        print(lines[0][1])
    else:
        for label, text in lines:
            print(label + text)
