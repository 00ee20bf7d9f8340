"""The outputs of ``rise-cbf sweep``: one table (CSV always, Parquet when pandas and
pyarrow are importable), one plot per varied parameter, and the failure summary."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Optional, Sequence

from rise_cbf.harness.runs.plot_style import pyplot

#: The verdict keys every row carries (None where a run produced no verdict).
VERDICT_KEYS = ("safe", "max_barrier", "closest_approach", "identified", "dtilde_floor", "worst_envelope_ratio",
                "settle_time", "gain_condition_met", "beta_required", "c1", "c2", "qp_failures", "bound", "noise_bound",
                "input_delay", "max_barrier_measured", "mean_d_ub", "max_d_ub", "mean_d_residual", "max_d_residual",
                "monitor_trips", "guarantee_lost_fraction", "completed", "error", "wall_s", "us_per_step")
#: Columns that identify a point (before the varied parameters).
POINT_KEYS = ("point", "scenario", "mode", "tool", "fmi", "interface", "sample", "step", "stop_time")
#: Columns written after the verdicts: how the task ran.
TASK_KEYS = ("task_s", "worker")
#: Categories that label a plot's series when more than one value is swept.
SERIES_KEYS = ("scenario", "mode", "tool", "fmi", "interface")
#: The ||d_tilde|| tolerance of the identification verdict (drawn on the floor plot).
TOLERANCE = 0.01
#: More lines than this in one panel and the panel becomes a scatter coloured by series.
MAX_LINES = 10


def table_columns(rows: Sequence[dict]) -> list:
    """Point keys, then the other parameters (first-seen order), verdicts, task keys."""
    fixed = set(POINT_KEYS) | set(VERDICT_KEYS) | set(TASK_KEYS)
    present = {k for r in rows for k in r}
    extra = []
    for r in rows:
        extra += [k for k in r if k not in fixed and k not in extra]
    return ([k for k in POINT_KEYS if k in present] + extra + list(VERDICT_KEYS)
            + [k for k in TASK_KEYS if k in present])


def _cell(value):
    if isinstance(value, (tuple, list)):
        return json.dumps([float(v) for v in value])
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return value


def write_csv(rows: Sequence[dict], path: Path) -> Path:
    """One row per point, every column of :func:`table_columns` (empty cell for None;
    vectors such as ``x0`` as JSON lists)."""
    columns = table_columns(rows)
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for r in rows:
            writer.writerow([_cell(r.get(k)) for k in columns])
    return Path(path)


def write_parquet(rows: Sequence[dict], path: Path) -> Optional[Path]:
    """The same table as Parquet, if pandas and pyarrow are importable (optional: None otherwise)."""
    try:  # optional dependencies: not among the project's
        import pandas as pd
        import pyarrow  # noqa: F401  (pandas' Parquet engine)
    except ImportError:
        return None
    columns = table_columns(rows)
    frame = pd.DataFrame([{k: (json.dumps(list(v)) if isinstance(v, (tuple, list)) else v)
                           for k, v in ((k, r.get(k)) for k in columns)} for r in rows], columns=columns)
    frame.to_parquet(path, index=False)
    return Path(path)


def _number(value) -> Optional[float]:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return float(value)


def _spans_decade(values) -> bool:
    values = [v for v in values if v is not None]
    return bool(values) and min(values) > 0 and max(values) / min(values) > 10.0


def _series_label(row: dict, keys: Sequence[str]) -> str:
    return " ".join(f"fmi{row[k]}" if k == "fmi" else str(row[k]) for k in keys) or "all points"


def plot_parameter(rows: Sequence[dict], name: str, varied: Sequence[str], path: Path, kind: str = "grid") -> \
        Optional[Path]:
    """``max_barrier`` and ``dtilde_floor`` against parameter ``name`` (two panels).

    One series per swept category (scenario, mode, tool, FMI version, interface, where more
    than one is swept); in a grid sweep one line per combination of the other varied
    parameters, unless that makes more than :data:`MAX_LINES` lines (then markers only, as in
    a random sweep). Log axes where the values span more than a decade. Returns None when
    the parameter has no numeric values in completed rows.
    """
    plt = pyplot()
    done = [r for r in rows if r.get("completed") and _number(r.get(name)) is not None]
    if not done:
        return None
    series_keys = [k for k in SERIES_KEYS if len({r.get(k) for r in rows}) > 1]
    others = [k for k in varied if k != name]
    groups = {}
    for r in done:
        key = (_series_label(r, series_keys),) + (tuple(repr(r.get(k)) for k in others) if kind == "grid" else ())
        groups.setdefault(key, []).append(r)
    as_lines = kind == "grid" and len(groups) <= MAX_LINES
    if not as_lines:  # markers coloured by series only
        merged = {}
        for key, members in groups.items():
            merged.setdefault(key[:1], []).extend(members)
        groups = merged
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    xs_all = [_number(r[name]) for r in done]
    for (key, members), colour in zip(sorted(groups.items()), _colours(len(groups))):
        members = sorted(members, key=lambda r: _number(r[name]))
        label = key[0]
        if as_lines and others:
            values = ", ".join(f"{k}={_short(members[0].get(k))}" for k in others)
            label = values if not series_keys else f"{label} | {values}"
        x = [_number(r[name]) for r in members]
        for ax, metric in zip(axes, ("max_barrier", "dtilde_floor")):
            pairs = [(xi, _number(r.get(metric))) for xi, r in zip(x, members) if _number(r.get(metric)) is not None]
            if not pairs:
                continue
            px, py = zip(*pairs)
            ax.plot(px, py, "o-" if as_lines else "o", color=colour, ms=4, lw=1.2, label=label, alpha=0.85)
    for ax, metric, title in ((axes[0], "max_barrier", "max over t, i of B_i(x(t))  (safe iff <= 0)"),
                              (axes[1], "dtilde_floor", "floor of ||d_tilde|| (identified needs < tolerance)")):
        ax.set_xlabel(name)
        ax.set_ylabel(metric)
        ax.set_title(title, fontsize=9)
        ax.grid(True, alpha=0.3)
        if _spans_decade(xs_all):
            ax.set_xscale("log")
    axes[0].axhline(0.0, color="k", lw=0.8, ls="--")
    axes[1].axhline(TOLERANCE, color="k", lw=0.8, ls="--", label=f"tolerance {TOLERANCE:g}")
    if _spans_decade([_number(r.get("dtilde_floor")) for r in done] + [TOLERANCE]):
        axes[1].set_yscale("log")
    failed = sum(1 for r in rows if not r.get("completed"))
    fig.suptitle(f"sweep over {name}: {len(done)} completed points" + (f", {failed} failed" if failed else ""),
                 fontsize=10)
    handles, labels = axes[1].get_legend_handles_labels()
    if len(labels) <= 14:
        axes[1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _short(value) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _colours(n: int) -> list:
    cmap = pyplot().colormaps["tab10" if n <= 10 else "viridis"]
    return [cmap(i if n <= 10 else i / max(1, n - 1)) for i in range(n)]


def plot_sweep(rows: Sequence[dict], varied: Sequence[str], out_dir: Path, kind: str = "grid") -> list:
    """``<out>/sweep_<param>.png`` for every varied numeric parameter (:func:`plot_parameter`)."""
    paths = []
    for name in varied:
        safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in name)
        path = plot_parameter(rows, name, varied, Path(out_dir) / f"sweep_{safe}.png", kind)
        if path is not None:
            paths.append(path)
    return paths


def point_text(row: dict, varied: Sequence[str]) -> str:
    """``point 4 (robot rise fmpy fmi2 cs, beta=0, step=0.003)``."""
    head = " ".join(str(row.get(k)) for k in ("scenario", "mode", "tool")) + f" fmi{row.get('fmi')} " + \
        str(row.get("interface"))
    params = ", ".join(f"{k}={_short(row.get(k))}" for k in varied if k in row)
    return f"point {row.get('point')} ({head}{', ' + params if params else ''})"


def failure_summary(rows: Sequence[dict], varied: Sequence[str]) -> str:
    """One line per failed point: its parameters and its error; empty when none failed."""
    failed = [r for r in rows if not r.get("completed")]
    if not failed:
        return ""
    lines = [f"{len(failed)} of {len(rows)} points failed:"]
    # the first line of each error (the table has all of it)
    lines += [f"  {point_text(r, varied)}: {(r.get('error') or 'stopped early').splitlines()[0]}" for r in failed]
    return "\n".join(lines)
