"""The trajectory of a 2-state system in its state plane (``<label>_xy.png``), with the
boundary of S drawn generically: the contour max_i B_i(x1, x2) = 0 on a grid over the
plot range (the unsafe region shaded)."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Mapping, Optional, Sequence

import numpy as np

from rise_cbf.harness.runs.plot_style import MAX_POINTS, axis_label, fmt_barrier, pyplot, save, stride_of, verdict_word

#: Grid points per axis of the contour of max_i B_i.
GRID = 161


def plot_range(x: np.ndarray, pad: float = 0.15, equal: bool = False) -> tuple:
    """((x1 lo, hi), (x2 lo, hi)): the trajectory's extent, padded by ``pad`` of its span
    (at least 0.5 where the span is 0); ``equal`` (both states in one unit): both
    ranges widened about their centres to the larger span."""
    out = []
    for j in range(2):
        lo, hi = float(np.nanmin(x[:, j])), float(np.nanmax(x[:, j]))
        span = hi - lo
        p = pad * span if span > 0 else 0.5 * max(1.0, abs(lo))
        out.append((lo - p, hi + p))
    if equal:
        half = 0.5 * max(hi - lo for lo, hi in out)
        out = [(0.5 * (lo + hi) - half, 0.5 * (lo + hi) + half) for lo, hi in out]
    return tuple(out)


def barrier_grid(barrier: Callable, xlim: Sequence[float], ylim: Sequence[float], n: int = GRID) -> tuple:
    """(X1, X2, M): an n x n grid over the range and M = max_i B_i at each point
    (``barrier(x) -> (r,)``)."""
    g1, g2 = np.linspace(*xlim, n), np.linspace(*ylim, n)
    X1, X2 = np.meshgrid(g1, g2)
    M = np.empty_like(X1)
    for idx in np.ndindex(X1.shape):
        with np.errstate(all="ignore"):
            v = np.asarray(barrier(np.array([X1[idx], X2[idx]])), dtype=float)
        M[idx] = np.max(v) if v.size and np.all(np.isfinite(v)) else np.nan
    return X1, X2, M


def plot_xy(t, x, b, summary: dict, path: Path, max_points: int = MAX_POINTS, *,
            barrier: Optional[Callable] = None, state_names: Sequence[str] = ("x1", "x2"),
            units: Optional[Mapping[str, str]] = None) -> Path:
    """x2 against x1 with x(0), the end, the max-B state, and the boundary of S
    (``barrier(x) -> B(x)`` at the time of max B, for a barrier that moves); without
    ``barrier``, the trajectory alone."""
    plt = pyplot()
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float).reshape(len(t), 2)
    b = np.asarray(b, dtype=float).reshape(len(t), -1)
    units = dict(units or {})
    kk = int(np.unravel_index(int(np.argmax(np.where(np.isfinite(b), b, -np.inf))), b.shape)[0])
    value = float(np.max(b[kk])) if np.all(np.isfinite(b[kk])) else float("nan")
    u1, u2 = units.get(state_names[0]), units.get(state_names[1])
    equal = bool(u1) and u1 == u2
    xlim, ylim = plot_range(x, equal=equal)
    fig, ax = plt.subplots(figsize=(8, 6))
    extra = []
    if barrier is not None:
        X1, X2, M = barrier_grid(barrier, xlim, ylim)
        if np.nanmax(M) > 0:
            ax.contourf(X1, X2, M, levels=[0.0, np.inf], colors=["#d62728"], alpha=0.15, zorder=0)
            extra.append((plt.Rectangle((0, 0), 1, 1, fc="#d62728", alpha=0.15), "outside S (max_i B_i > 0)"))
        if np.nanmin(M) < 0 < np.nanmax(M):
            # dashed over the trajectory: a trajectory sliding along the boundary stays visible under it
            ax.contour(X1, X2, M, levels=[0.0], colors=["#d62728"], linewidths=1.5, linestyles="--", zorder=5)
            extra.append((plt.Line2D([], [], color="#d62728", lw=1.5, ls="--"), "boundary of S (max_i B_i = 0)"))
        elif np.nanmax(M) <= 0:
            ax.text(0.02, 0.02, "boundary of S outside the plotted range", transform=ax.transAxes, fontsize=8)
    k = stride_of(len(t), max_points)
    rows = np.union1d(np.arange(0, len(t), k), [kk, len(t) - 1])
    ax.plot(x[rows, 0], x[rows, 1], color="C0", lw=1.8, zorder=3, label="x(t)")
    ax.plot(x[0, 0], x[0, 1], "o", color="C2", ms=7, zorder=6, label=f"x(0), t = {t[0]:g} s")
    ax.plot(x[-1, 0], x[-1, 1], "s", color="C1", ms=6, zorder=6, label=f"x at t = {t[-1]:.4g} s")
    ax.plot(x[kk, 0], x[kk, 1], "X" if value > 0 else "o", color="#d62728" if value > 0 else "k", mfc="none"
            if value <= 0 else "#d62728", ms=9, mew=1.6, zorder=7,
            label=f"max B = {fmt_barrier(value)} at t = {t[kk]:.4g} s")
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    if equal:
        ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(axis_label(state_names[0], u1))
    ax.set_ylabel(axis_label(state_names[1], u2))
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    ax.legend(handles + [h for h, _ in extra], labels + [lab for _, lab in extra], fontsize=8, loc="best",
              framealpha=0.9)
    fig.suptitle(f"{summary.get('scenario', summary.get('case', ''))} ({summary.get('mode')}): "
                 f"{state_names[1]} against {state_names[0]}, max B = {fmt_barrier(value)} ({verdict_word(summary)})",
                 fontsize=11)
    fig.tight_layout()
    save(fig, path)
    return Path(path)
