"""B(t): max_i B_i(x(t)) against time, with the zero line (the boundary of S), the
max-B point marked, and an inset zoomed on it (``<label>_barrier.png``, every run)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from rise_cbf.harness.runs.plot_style import FIGSIZE, MAX_POINTS, axis_label, fmt_barrier, peak_decimate, pyplot, save, \
    verdict_word


def max_barrier_point(t: np.ndarray, b: np.ndarray) -> tuple:
    """(k, i, value): the sample, the component (0-based) and the value of max_k max_i
    B_i; NaN samples are skipped (all NaN: (0, 0, nan))."""
    b = np.atleast_2d(np.asarray(b, dtype=float))
    if b.shape[0] != len(t):
        b = b.reshape(len(t), -1)
    filled = np.where(np.isfinite(b), b, -np.inf)
    if not np.any(np.isfinite(b)):
        return 0, 0, float("nan")
    k, i = np.unravel_index(int(np.argmax(filled)), filled.shape)
    return int(k), int(i), float(b[k, i])


def zoom_window(t: np.ndarray, m: np.ndarray, k: int, fraction: float = 0.03) -> tuple:
    """((t0, t1), (y0, y1)) of the inset: ``fraction`` of the run either side of sample
    ``k``, and the range of max_i B_i there padded so that both the point and the zero
    line show when the point is near it."""
    t = np.asarray(t, dtype=float)
    span = max(float(t[-1] - t[0]), 1e-12)
    half = max(fraction * span, 5 * (float(np.median(np.diff(t))) if len(t) > 1 else 0.0))
    t0, t1 = max(float(t[0]), float(t[k]) - half), min(float(t[-1]), float(t[k]) + half)
    inside = (t >= t0) & (t <= t1) & np.isfinite(m)
    window = m[inside] if np.any(inside) else m[k:k + 1]
    peak = float(m[k])
    lo = float(np.min(window))
    # show zero when the peak is within a few of its distances from it (the margin is the story)
    hi = peak
    if abs(peak) <= 3 * max(peak - lo, 1e-15):
        lo, hi = min(lo, 0.0), max(hi, 0.0)
    pad = 0.15 * max(hi - lo, abs(peak) * 1e-3, 1e-12)
    return (t0, t1), (lo - pad, hi + pad)


def plot_barrier(t, b, summary: dict, path: Path, max_points: int = MAX_POINTS, *,
                 barrier_names: Optional[Sequence[str]] = None, unit: Optional[str] = None) -> Path:
    """max_i B_i(x(t)) over time (safe iff <= 0 throughout)."""
    plt = pyplot()
    t = np.asarray(t, dtype=float)
    b = np.atleast_2d(np.asarray(b, dtype=float)).reshape(len(t), -1)
    m = np.max(np.where(np.isfinite(b), b, -np.inf), axis=1)
    m = np.where(np.isfinite(m), m, np.nan)
    k, i, value = max_barrier_point(t, b)
    names = list(barrier_names) if barrier_names is not None else [f"B[{j + 1}]" for j in range(b.shape[1])]
    which = names[i] if i < len(names) else f"B[{i + 1}]"
    td, md = peak_decimate(t, np.where(np.isnan(m), -np.inf, m), max_points)
    md = np.where(np.isfinite(md), md, np.nan)

    fig, ax = plt.subplots(figsize=FIGSIZE)
    ax.plot(td, md, color="C0", lw=1.1, label="max_i B_i(x(t))")
    ax.axhline(0.0, color="C3", lw=1.2, ls="--", label="B = 0 (boundary of S)")
    ax.axhspan(0.0, max(1.0, abs(np.nanmax(md)) if np.any(np.isfinite(md)) else 1.0) * 10, color="C3", alpha=0.06,
               lw=0)
    hi = np.nanmax(md) if np.any(np.isfinite(md)) else 0.0
    lo = np.nanmin(md) if np.any(np.isfinite(md)) else -1.0
    span = max(hi - lo, abs(hi) * 0.1, 1e-9)
    ax.set_ylim(min(lo, 0.0) - 0.08 * span, max(hi, 0.0) + 0.15 * span)
    ax.set_xlim(t[0], t[-1])
    if np.isfinite(value):
        ax.plot(t[k], value, "o", color="C3" if value > 0 else "k", ms=7, mfc="none", mew=1.8, zorder=6,
                label=f"max B = {fmt_barrier(value)} at t = {t[k]:.4g} s ({which})")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(axis_label("max_i B_i (safe <= 0)", unit))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best", framealpha=0.9)

    if np.isfinite(value) and len(t) > 2:
        (t0, t1), (y0, y1) = zoom_window(t, m, k)
        inset = ax.inset_axes([0.56, 0.30, 0.40, 0.36])
        sel = (t >= t0) & (t <= t1)
        ts, ms_ = peak_decimate(t[sel], np.where(np.isnan(m[sel]), -np.inf, m[sel]), 4000)
        inset.plot(ts, np.where(np.isfinite(ms_), ms_, np.nan), color="C0", lw=1.0)
        inset.axhline(0.0, color="C3", lw=1.0, ls="--")
        inset.plot(t[k], value, "o", color="C3" if value > 0 else "k", ms=6, mfc="none", mew=1.5)
        inset.set_xlim(t0, t1)
        inset.set_ylim(y0, y1)
        inset.tick_params(labelsize=7)
        inset.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3), useOffset=False)
        inset.grid(alpha=0.3)
        inset.set_xlabel("zoom on max B, t [s]", fontsize=7, labelpad=1)
        ax.indicate_inset_zoom(inset, edgecolor="0.4")
    name = summary.get("case") or summary.get("scenario") or ""
    fig.suptitle(f"{name}: max B = {fmt_barrier(value)} at t = {t[k]:.4g} s ({verdict_word(summary)})", fontsize=11)
    ax.set_title(f"{which} attains it; mode {summary.get('mode', '?')}", fontsize=9)
    fig.tight_layout()
    save(fig, path)
    return Path(path)
