"""Study of the sampled-data bound (docs/sampled_bound.md): where each bound form is safe.

Two parts, both through the real FMUs and ``rise-cbf`` (nothing here re-implements a
run):

``sweep``
    ``rise-cbf sweep`` of the paper scenario (DNN + RISE, 50 s) over bound_form x beta x
    step, and over bound_form x sensor noise x step x sampled_window at the paper's beta
    (10 s), then a heatmap per form of max_t max_i B_i (unsafe cells boxed), written to
    ``OUT/safe_region_beta_step.png`` and ``OUT/safe_region_noise_step_w<W>.png``, with the
    sweeps' own tables in ``OUT/<sweep>/sweep.csv``.
``table``
    The per-form table (max B, closest approach, mean and max d_UB, against the robust
    bound of the same runs) from the ``summary.json`` of ``rise-cbf paper`` runs given
    as ``FORM=DIR`` (e.g. ``floored=results sampled=results-sampled``), as Markdown.

Usage::

    python bench/study_sampled_bound.py sweep --out docs/studies/sampled [--workers 2] [--stop-time 50]
        [--noise-stop-time 10] [--part all|beta|noise]
    python bench/study_sampled_bound.py table floored=DIR sampled=DIR
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

FORMS = ("floored", "sampled")
BETAS = "0.5,1,1.5,3,6"
STEPS = "1e-4,5e-4,1e-3,2e-3,5e-3"
NOISES = "0,1e-5,1e-4"
NOISE_STEPS = "1e-4,1e-3"
NOISE_WINDOWS = "1,10"


def _rise_cbf() -> list:
    return [sys.executable, "-c", "import sys; from rise_cbf.harness.cli import main; sys.exit(main())"]


def run_sweep(out: Path, name: str, vary: list, stop_time: float, workers: int, run: bool = True) -> Path:
    """One ``rise-cbf sweep`` of the paper scenario; returns its sweep.csv (only the path
    when ``run`` is False: the plots are redrawn from an earlier sweep)."""
    target = out / name
    if not run:
        return target / "sweep.csv"
    cmd = _rise_cbf() + ["sweep", "--scenarios", "paper", "--stop-time", str(stop_time), "--workers", str(workers),
                         "--out", str(target), "--no-progress"]
    for v in vary:
        cmd += ["--vary", v]
    print("$", " ".join(cmd[3:]), flush=True)
    subprocess.run(cmd, check=False)
    return target / "sweep.csv"


def read_rows(path: Path) -> list:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def heatmap(rows: list, x_key: str, y_key: str, path: Path, title: str) -> Path:
    """max B per (x, y) cell, one panel per bound form; 'safe' cells (max B <= 0) ringed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import TwoSlopeNorm

    xs = sorted({float(r[x_key]) for r in rows})
    ys = sorted({float(r[y_key]) for r in rows})
    values = {}
    for r in rows:
        b = r.get("max_barrier")
        values[r["bound_form"], float(r[x_key]), float(r[y_key])] = float(b) if b not in ("", None) else math.nan
    finite = [v for v in values.values() if math.isfinite(v)]
    lim = max(1e-4, max(abs(v) for v in finite)) if finite else 1.0
    fig, axes = plt.subplots(1, len(FORMS), figsize=(5.2 * len(FORMS), 4.2), sharey=True, constrained_layout=True)
    norm = TwoSlopeNorm(vcenter=0.0, vmin=-lim, vmax=lim)
    for ax, form in zip(axes, FORMS):
        grid = np.array([[values.get((form, x, y), math.nan) for x in xs] for y in ys])
        im = ax.imshow(grid, origin="lower", cmap="RdBu_r", norm=norm, aspect="auto")
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                v = grid[i, j]
                text = "n/a" if not math.isfinite(v) else f"{v:+.1e}"
                ax.text(j, i, text, ha="center", va="center", fontsize=7,
                        color="black", fontweight="bold" if (math.isfinite(v) and v <= 0) else "normal")
                if math.isfinite(v) and v > 0:
                    ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="black", lw=1.5))
        ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
        ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
        ax.set_xlabel(x_key)
        ax.set_title(f"bound_form = {form}")
    axes[0].set_ylabel(y_key)
    fig.colorbar(im, ax=axes, label="max_t max_i B_i(x(t))  (> 0: left S, boxed)")
    fig.suptitle(title)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def cmd_sweep(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    forms = "bound_form=" + ",".join(FORMS)
    plots = []
    if args.part in ("all", "beta"):
        csv_path = run_sweep(out, "beta_step", [forms, f"beta={BETAS}", f"step={STEPS}"], args.stop_time,
                             args.workers, run=not args.plot_only)
        plots.append((csv_path, "beta", "step", None, "safe_region_beta_step.png",
                      f"paper (DNN + RISE), {args.stop_time:g} s: max B over beta x h"))
    if args.part in ("all", "noise"):
        csv_path = run_sweep(out, "noise_step", [forms, f"sensor_noise={NOISES}", f"step={NOISE_STEPS}",
                                                 f"sampled_window={NOISE_WINDOWS}"], args.noise_stop_time,
                             args.workers, run=not args.plot_only)
        for window in NOISE_WINDOWS.split(","):
            plots.append((csv_path, "sensor_noise", "step", ("sampled_window", window),
                          f"safe_region_noise_step_w{window}.png",
                          f"paper (DNN + RISE, beta 1.5), {args.noise_stop_time:g} s, sampled_window = {window}: "
                          "max B over sensor noise x h"))
    for csv_path, x_key, y_key, where, name, title in plots:
        if csv_path.is_file():
            rows = read_rows(csv_path)
            if where is not None:
                rows = [r for r in rows if str(r.get(where[0])) in (where[1], f"{float(where[1]):g}",
                                                                     str(float(where[1])))]
            print("wrote", heatmap(rows, x_key, y_key, out / name, title))
    return 0


def cmd_table(args) -> int:
    """Markdown table from paper summaries: FORM=DIR pairs."""
    runs = dict(item.split("=", 1) for item in args.runs)
    print("| case | bound | max B | closest approach | mean d_UB | max d_UB | monitor trips |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for form, folder in runs.items():
        summaries = json.loads((Path(folder) / "summary.json").read_text())
        for s in summaries:
            if s.get("mode") == "model":
                continue
            label = "robust (d_bar)" if s.get("mode") == "robust" else form

            def fmt(key, spec="+.2e"):
                v = s.get(key)
                return "n/a" if v is None else format(v, spec)

            closest = s.get("closest_approach")
            if closest is None and s.get("max_barrier") is not None:
                closest = -s["max_barrier"]
            print(f"| {s['case']} | {label} | {fmt('max_barrier')} | {'n/a' if closest is None else f'{closest:.2e}'} "
                  f"| {fmt('mean_d_ub', '.3g')} | {fmt('max_d_ub', '.3g')} | {s.get('monitor_trips', 'n/a')} |")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("sweep", help="the two sweeps and their heatmaps")
    s.add_argument("--out", default="docs/studies/sampled")
    s.add_argument("--stop-time", type=float, default=50.0, help="horizon of the beta x h sweep (default 50 s)")
    s.add_argument("--noise-stop-time", type=float, default=10.0, help="horizon of the noise sweep (default 10 s)")
    s.add_argument("--part", choices=("all", "beta", "noise"), default="all")
    s.add_argument("--plot-only", action="store_true", help="redraw the heatmaps from the sweeps already in OUT")
    s.add_argument("--workers", type=int, default=2)
    s.set_defaults(func=cmd_sweep)
    t = sub.add_parser("table", help="the per-form table from paper summaries")
    t.add_argument("runs", nargs="+", metavar="FORM=DIR")
    t.set_defaults(func=cmd_table)
    args = p.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
