"""What every report plot shares: the Agg backend, size and resolution, decimation that
keeps peaks, axis labels with units, the legend of what is in view, and how a barrier
value and a verdict are written."""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

#: Resolution and size of every report figure (readable at 100 % zoom).
DPI = 120
FIGSIZE = (8.0, 5.0)
#: Most samples a curve is drawn with.
MAX_POINTS = 20000


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed), imported on the first plot:
    pyplot costs about 0.9 s to import (measured), and the runs, the sweep workers and the
    summaries import the report modules without always plotting."""
    import matplotlib  # start-up cost, see above
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after the backend is chosen

    return plt


def save(fig, path) -> None:
    fig.savefig(path, dpi=DPI)
    pyplot().close(fig)


def stride_of(n: int, max_points: int = MAX_POINTS) -> int:
    return max(1, int(np.ceil(n / max(1, int(max_points)))))


def peak_decimate(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS) -> tuple:
    """(t, y) with at most about ``max_points`` samples, each the maximum of its block
    (at the block's first time), so decimation never hides a peak; the last samples
    that do not fill a block form one more block."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    k = stride_of(len(t), max_points)
    if k == 1:
        return t, y
    n_full = (len(y) // k) * k
    peaks = y[:n_full].reshape(-1, k).max(axis=1)
    times = t[:n_full:k]
    if n_full < len(y):
        peaks = np.append(peaks, np.max(y[n_full:]))
        times = np.append(times, t[n_full])
    return times, peaks


def axis_label(name: str, unit: Optional[str]) -> str:
    """``"v [m/s]"``, or the name alone when there is no unit."""
    return f"{name} [{unit}]" if unit else name


def fmt_barrier(value) -> str:
    """A barrier value to the digits that matter (margins are about 1e-3): ``+5.888e-04``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "n/a"
    return "nan" if np.isnan(v) else format(v, "+.3e")


def verdict_word(summary: dict) -> str:
    return "safe" if summary.get("safe") else "UNSAFE"


def curve_in_view(x, y, xlim: Sequence[float], ylim: Sequence[float]) -> bool:
    """Whether any finite sample (x_k, y_k) lies inside the axes limits, or the curve
    crosses the view between two samples (a line from below the view to above it)."""
    x = np.broadcast_to(np.asarray(x, dtype=float), np.shape(y)).ravel()
    y = np.asarray(y, dtype=float).ravel()
    x_lo, x_hi = sorted(xlim)
    y_lo, y_hi = sorted(ylim)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    in_x = (x >= x_lo) & (x <= x_hi)
    if not np.any(in_x):
        return False
    ys = y[in_x]
    if np.any((ys >= y_lo) & (ys <= y_hi)):
        return True
    below, above = ys < y_lo, ys > y_hi
    return bool(np.any(below[:-1] & above[1:]) or np.any(above[:-1] & below[1:]))


def legend_in_view(ax, extra=(), **kwargs):
    """A legend naming only the labelled lines of ``ax`` that are in view (after the
    limits are set), then the ``extra`` (handle, label) pairs; None (no legend) when
    there is nothing to name. Returns the legend."""
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    handles, labels = [], []
    for line in ax.get_lines():
        label = line.get_label()
        if not label or label.startswith("_"):
            continue
        xd, yd = line.get_xdata(), line.get_ydata()
        if line.get_transform() != ax.transData:  # axhline / axvline: in axes coordinates along one axis
            xd = np.asarray(xd, dtype=float)
            yd = np.asarray(yd, dtype=float)
            if np.all((xd >= 0) & (xd <= 1)) and len(set(np.asarray(yd).tolist())) == 1:  # horizontal
                xd = np.asarray(xlim)
            elif np.all((yd >= 0) & (yd <= 1)) and len(set(np.asarray(xd).tolist())) == 1:  # vertical
                yd = np.asarray(ylim)
        if curve_in_view(xd, yd, xlim, ylim):
            handles.append(line)
            labels.append(label)
    for handle, label in extra:  # proxies of what is not a line (a filled region), always in view
        handles.append(handle)
        labels.append(label)
    if not handles:
        return None
    return ax.legend(handles, labels, **kwargs)
