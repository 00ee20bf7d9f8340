"""||d_tilde(t)|| against Theorem 1's envelope ||d_tilde(0)|| exp(-lambda t) (``<label>_dtilde.png``),
with the d_UB floor and the tolerance labelled, and a title that says why a case is
not identified (the keys of :mod:`rise_cbf.harness.runs.verdicts`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rise_cbf.harness.engines.master import Record
from rise_cbf.harness.runs.plot_style import FIGSIZE, MAX_POINTS, legend_in_view, peak_decimate, pyplot, save, stride_of

#: Floor and tolerance closer than this factor get their labels pushed apart.
CLOSE_FACTOR = 2.0


def _g(v, spec=".3g") -> str:
    return "n/a" if v is None else format(float(v), spec)


def identification_reasons(summary: dict) -> list:
    """Why the case is not identified, each reason a short text ("floor 0.11 > 0.01");
    empty when it is (``identified`` true). Reads the keys of
    :class:`rise_cbf.harness.runs.verdicts.IdentificationVerdict` or, with no ground truth
    (``identification_basis`` 'measured'), :class:`~rise_cbf.harness.runs.verdicts.MeasuredIdentification`."""
    if summary.get("identified"):
        return []
    tol = summary.get("tolerance", 0.01)
    rtol = summary.get("envelope_rtol", 0.01)
    reasons = []
    if summary.get("mode") not in (None, "rise"):
        reasons.append(f"no observer (mode {summary['mode']})")
    if summary.get("identification_basis") == "measured":
        ratio, met = summary.get("xtilde_worst_ratio"), summary.get("xtilde_bound_met")
        floor, settle = summary.get("d_residual_floor"), summary.get("d_residual_settle_time")
        if met is False and ratio is not None:
            reasons.append(f"||x_tilde|| envelope ratio {_g(ratio)} > {1 + rtol:g}")
        what = "residual"
    else:
        ratio, met = summary.get("worst_envelope_ratio"), summary.get("envelope_holds")
        floor, settle = summary.get("dtilde_floor"), summary.get("settle_time")
        if met is False and ratio is not None:
            reasons.append(f"envelope ratio {_g(ratio)} > {1 + rtol:g}")
        what = "||d_tilde||"
    if floor is not None and floor > tol:
        reasons.append(f"floor {_g(floor, '.2g')} > {tol:g}")
    if settle is None and (floor is None or floor <= tol):
        reasons.append(f"{what} does not settle below {tol:g}")
    if not reasons:
        reasons.append("verdict false")
    return reasons


def identification_title(summary: dict) -> str:
    """``"<case>: NOT identified: floor 0.67 > 0.01; envelope ratio 7.06 > 1.01"``, or
    ``"<case>: identified: settles below 0.01 at 1.44 s, floor 0.0093, envelope ratio 1"``."""
    measured = summary.get("identification_basis") == "measured"
    case = summary.get("case") or summary.get("scenario") or ""
    tail = " (measured: no ground truth)" if measured else ""
    if not summary.get("identified"):
        return f"{case}: NOT identified: " + "; ".join(identification_reasons(summary)) + tail
    tol = summary.get("tolerance", 0.01)
    settle = summary.get("d_residual_settle_time" if measured else "settle_time")
    floor = summary.get("d_residual_floor" if measured else "dtilde_floor")
    ratio = summary.get("xtilde_worst_ratio" if measured else "worst_envelope_ratio")
    return (f"{case}: identified: settles below {tol:g} at {_g(settle, '.3g')} s, floor {_g(floor, '.2g')}, "
            f"envelope ratio {_g(ratio)}" + tail)


def envelope_label(rate: float, measured: bool) -> str:
    """The envelope's legend: the formula with lambda, then lambda's value."""
    d0 = "(d_bar + ||d_hat(0)||)" if measured else "||d_tilde(0)||"
    return f"envelope {d0} exp(-lambda t), lambda = {rate:g} 1/s"


def per_second(unit: str) -> str:
    """The unit of a rate of ``unit`` (FMI syntax): m -> m/s, m/s -> m/s2, rad/s -> rad/s2."""
    if unit.endswith("/s"):
        return unit + "2"
    return f"{unit}/s" if "/" not in unit else f"({unit})/s"


def level_labels(levels) -> list:
    """[(text, value, vertical alignment)]: the labels of horizontal levels ((name,
    value) pairs, e.g. the floor of ||d_tilde||, the d_UB floor and the tolerance),
    highest first. Equal levels share one label naming all ("d_UB floor = tolerance =
    0.01"); of two levels closer than ``CLOSE_FACTOR`` the higher is written above its
    line and the lower below, so the labels do not overlap."""
    groups = []  # [[value, [names]]]
    for name, value in levels:
        value = float(value)
        for g in groups:
            if np.isclose(g[0], value, rtol=1e-9, atol=0.0):
                g[1].append(name)
                break
        else:
            groups.append([value, [name]])
    groups.sort(key=lambda g: -g[0])
    out, below = [], False
    for j, (value, names) in enumerate(groups):
        va = "top" if below else "bottom"  # the level above was close: this label goes under its line
        below = j + 1 < len(groups) and groups[j + 1][0] > 0 and value <= CLOSE_FACTOR * groups[j + 1][0]
        out.append((" = ".join(names) + f" = {value:.2g}", value, va))
    return out


def plot_identification(record: Record, summary: dict, path: Path, max_points: int = MAX_POINTS, *,
                        signals: dict, unit=None) -> Path:
    """||d_tilde(t)|| against ||d_tilde(0)|| exp(-lambda t), log axis, with the floor
    (``signals``: d_tilde and ||x_tilde||, :func:`rise_cbf.harness.runs.scenario_run.scenario_signals`;
    ``unit``: the states' common unit, when they have one: d_tilde is in it per second)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=FIGSIZE)
    draw_identification(ax, record, summary, signals, max_points, unit)
    fig.tight_layout()
    save(fig, path)
    return Path(path)


def draw_identification(ax, record: Record, summary: dict, signals: dict, max_points: int = MAX_POINTS,
                        unit=None):
    """The curves, levels, labels and title of :func:`plot_identification` on ``ax``;
    returns the legend (only what is in view), or None."""
    sig = signals
    norm = np.linalg.norm(sig["d_tilde"], axis=1)
    # the running max over each block so decimation never hides a peak
    t, peaks = peak_decimate(record.t, norm, max_points)
    k = stride_of(len(record.t), max_points)
    xt = np.asarray(sig["x_tilde_norm"])[::k][:len(t)]
    d_ub = record.column("controller.d_ub")[::k][:len(t)]
    measured = summary.get("identification_basis") == "measured"  # no ground truth: estimates
    rate = summary["rate"]
    d0 = summary["dtilde0_bound"] if measured else summary["dtilde0"]
    floor = summary["d_residual_floor"] if measured else summary["dtilde_floor"]
    tol = summary["tolerance"]
    tiny = 1e-12
    ax.semilogy(t, np.maximum(peaks, tiny), color="C0", lw=1.0,
                label="||d_est(t) - d_hat(t)|| (d_est from the increments)" if measured else "||d_tilde(t)||")
    ax.semilogy(t[:len(xt)], np.maximum(xt, tiny), color="C1", lw=0.8, alpha=0.8, label="||x_tilde(t)|| (measurable)")
    ax.semilogy(t, np.maximum(d0 * np.exp(-rate * (t - t[0])), tiny), color="k", ls="--", lw=1.0,
                label=envelope_label(rate, measured))
    if summary.get("mode") == "rise":
        ax.semilogy(t[:len(d_ub)], np.maximum(d_ub, tiny), color="C3", ls=":", lw=1.2, label="d_UB(t) used by the QP"
                    + (f" (floor {summary['d_ub_floor']:g})" if summary.get("d_ub_floor") else ""))
    what = "the residual" if measured else "||d_tilde||"
    ax.axhline(floor, color="C2", ls="-.", lw=1.0, label=f"floor of {what} (last quarter) {floor:.2g}"
               + (" = tolerance" if floor == tol else ""))
    if tol != floor:  # wide and pale under the rest: a d_UB floor at the same level stays visible on it
        ax.axhline(tol, color="0.55", ls="-", lw=2.5, alpha=0.45, zorder=1, label=f"tolerance {tol:g}")
    positive = peaks[peaks > 0]
    lowest = min([v for v in (floor, tol) if v > 0] + ([float(np.min(positive))] if len(positive) else [1e-6]))
    lo = max(tiny, lowest / 10)
    ax.set_ylim(lo, max(10 * d0, 10 * max(floor, tol), 1.0))
    ax.set_xlim(t[0], t[-1])
    levels = [(f"floor of {what}", floor), ("tolerance", tol)]
    d_ub_floor = summary.get("d_ub_floor")
    if summary.get("mode") == "rise" and d_ub_floor and len(d_ub) and np.isclose(np.min(d_ub), d_ub_floor, rtol=1e-6):
        levels.insert(1, ("d_UB floor", d_ub_floor))  # d_UB(t) reached its floor: name it
    colours = {f"floor of {what}": "C2", "tolerance": "0.25", "d_UB floor": "C3"}
    trans = ax.get_yaxis_transform()
    for text, value, va in level_labels(levels):
        first = text.split(" = ")[0]
        ax.text(0.995, value, text, transform=trans, ha="right", va=va, fontsize=8, color=colours.get(first, "k"),
                bbox=dict(fc="white", ec="none", alpha=0.7, pad=0.5))
    settle = summary.get("d_residual_settle_time" if measured else "settle_time")
    if settle is not None and settle > t[0]:
        ax.axvline(settle, color="0.5", lw=0.8, ls="--", label=f"settle time {settle:.3g} s")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("norm" if not unit else f"norm [{per_second(unit)}]")
    ax.grid(alpha=0.3, which="both")
    ax.set_title(identification_title(summary), fontsize=10)
    return legend_in_view(ax, fontsize=8, loc="upper right", framealpha=0.9)
