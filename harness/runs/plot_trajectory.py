"""The paper's figure (Figs. 2a, 3): the closed-loop trajectory in the safe set over the
desired spiral (``<case>_trajectory.png``), with the boundary of S drawn above x(t) and
the max-B state marked and annotated with its value."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

from rise_cbf.harness.engines.master import Record
from rise_cbf.harness.runs.plot_style import MAX_POINTS, fmt_barrier, pyplot, save, stride_of, verdict_word

#: The boundary of S is drawn above the trajectory in this colour.
BOUNDARY_COLOUR = "#d62728"


def _square(ax, c: float = 1.0, label: Optional[str] = "boundary of S (B = 0)"):
    ax.plot([-c, c, c, -c, -c], [-c, -c, c, c, -c], color=BOUNDARY_COLOUR, lw=1.6, zorder=5, label=label)


def _decimated(x: np.ndarray, k_keep: int, max_points: int) -> np.ndarray:
    """Every k-th row plus the row ``k_keep`` (the max-B state), in time order."""
    k = stride_of(len(x), max_points)
    rows = np.union1d(np.arange(0, len(x), k), [k_keep, len(x) - 1])
    return x[rows]


def plot_trajectory(record: Record, summary: dict, path: Path, max_points: int = MAX_POINTS, *,
                    b: Optional[np.ndarray] = None) -> Path:
    """x(t) in the (x1, x2) plane over the desired spiral, the square S of half side
    ``c`` (the description's parameter, 1 by default) above it, and the state at max B
    (``b``: B(x(t)), (N, r); the summary's ``t_max_barrier`` locates it when None)."""
    plt = pyplot()
    x = record.columns_like("plant.x", 2)
    xd = record.columns_like("tracker.xd", 2)
    c = float((summary.get("description_parameters") or {}).get("c", 1.0))
    if b is not None and len(b) == len(x):
        filled = np.where(np.isfinite(b), b, -np.inf)
        k = int(np.unravel_index(int(np.argmax(filled)), filled.shape)[0])
    else:
        k = int(np.argmin(np.abs(record.t - summary.get("t_max_barrier", record.t[-1]))))
    value = summary.get("max_barrier", float("nan"))
    xs, xds = _decimated(x, k, max_points), _decimated(xd, k, max_points)
    fig, all_axes = plt.subplots(1, 3, figsize=(14, 5.2), gridspec_kw={"width_ratios": (1.0, 1.0, 0.8)})
    axes = all_axes[:2]
    outside = value is not None and value > 0
    marker = dict(marker="X" if outside else "o", color=BOUNDARY_COLOUR if outside else "k", ms=8, ls="none",
                  mec="white", mew=0.8, zorder=7)
    for ax, lim in zip(axes, (5.6 * c, 1.15 * c)):
        ax.plot(xds[:, 0], xds[:, 1], color="0.7", lw=0.8, ls="--", zorder=1, label="desired spiral x_d")
        ax.plot(xs[:, 0], xs[:, 1], color="C0", lw=0.9, zorder=2, label="x(t)")
        _square(ax, c)
        ax.plot(x[0, 0], x[0, 1], "o", color="C2", zorder=6, label="x(0)")
        ax.plot(x[k, 0], x[k, 1], **marker, label=f"max B = {fmt_barrier(value)} at t = {record.t[k]:.4g} s")
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel("x1")
        ax.set_ylabel("x2")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, framealpha=0.9)
    zoom = axes[1]
    zoom.set_title("zoom on S", fontsize=10)
    # the max-B state, annotated; its neighbourhood in an inset (a margin of 1e-3 is invisible at this scale)
    px, py = float(x[k, 0]), float(x[k, 1])
    tx = -0.55 * c if px > 0 else 0.15 * c
    ty = -0.35 * c if py > 0 else 0.35 * c
    zoom.annotate(f"max B = {fmt_barrier(value)}\nat t = {record.t[k]:.4g} s\nx = ({px:.4f}, {py:.4f})",
                  xy=(px, py), xytext=(tx, ty), fontsize=8, zorder=8,
                  arrowprops=dict(arrowstyle="->", color="k", lw=0.8),
                  bbox=dict(boxstyle="round", fc="white", ec="0.6", alpha=0.9))
    half = float(np.clip(1.6 * abs(value) if value is not None and np.isfinite(value) else 0.02, 2e-3, 0.3 * c))
    ins = all_axes[2]
    near = (np.abs(x[:, 0] - px) <= 2 * half) & (np.abs(x[:, 1] - py) <= 2 * half)
    seg = x[near][::stride_of(int(np.count_nonzero(near)), max_points)]
    ins.plot(seg[:, 0], seg[:, 1], ".", color="C0", ms=2.5, zorder=2, label="x(t) (every sample)")
    _square(ins, c)
    ins.plot(px, py, **marker, label="max-B state")
    ins.set_xlim(px - half, px + half)
    ins.set_ylim(py - half, py + half)
    ins.set_aspect("equal")
    ins.ticklabel_format(useOffset=False)
    ins.tick_params(labelsize=7)
    ins.tick_params(axis="x", labelrotation=30)
    ins.set_xlabel("x1")
    ins.grid(alpha=0.3)
    ins.set_title(f"around the max-B state (+-{half:.2g})", fontsize=10)
    ins.legend(loc="best", fontsize=7, framealpha=0.9)
    fig.suptitle(f"{summary['case']}: {summary.get('description', '')} | max B = {fmt_barrier(value)} "
                 f"({verdict_word(summary)})", fontsize=11)
    fig.tight_layout()
    save(fig, path)
    return Path(path)
