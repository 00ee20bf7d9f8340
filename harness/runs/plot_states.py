"""A run against time (``<label>_states.png``): the states in their units, one axis per
unit; the barrier components by name; each input u against its nominal u_nom with the
input limits."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Optional, Sequence

import numpy as np

from rise_cbf.harness.runs.plot_style import MAX_POINTS, axis_label, fmt_barrier, pyplot, save, stride_of, verdict_word


def group_by_unit(names: Sequence[str], units: Optional[Mapping[str, str]] = None) -> list:
    """[(unit or None, [indices of the names with that unit])], in the order the units
    first appear; names without a unit form one group (unit None)."""
    units = units or {}
    groups: dict = {}
    for i, name in enumerate(names):
        groups.setdefault(units.get(name) or None, []).append(i)
    return list(groups.items())


def common_unit(names: Sequence[str], units: Optional[Mapping[str, str]] = None) -> Optional[str]:
    """The unit all ``names`` share, or None."""
    found = {(units or {}).get(n) for n in names}
    return found.pop() if len(found) == 1 else None


def _limits(values, m: int) -> np.ndarray:
    if values is None:
        return np.full(m, np.nan)
    return np.broadcast_to(np.asarray(values, dtype=float), (m,))


def plot_scenario(t, x, b, state_names, summary: dict, path: Path, max_points: int = MAX_POINTS, *,
                  units: Optional[Mapping[str, str]] = None, barrier_names: Optional[Sequence[str]] = None,
                  u: Optional[np.ndarray] = None, u_nom: Optional[np.ndarray] = None,
                  input_names: Optional[Sequence[str]] = None, input_lower=None, input_upper=None) -> Path:
    """States (one axis per unit, y label the unit, legend the names), barriers B_i by
    name (safe iff every B_i <= 0), and, when ``u`` is given, u against u_nom with the
    finite input limits (inputs grouped by unit too). ``units``: name -> unit of the
    states, inputs and ``B[i]`` (the description's)."""
    plt = pyplot()
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float).reshape(len(t), -1)
    b = np.asarray(b, dtype=float).reshape(len(t), -1)
    units = dict(units or {})
    k = slice(None, None, stride_of(len(t), max_points))
    state_groups = group_by_unit(state_names, units)
    input_names = list(input_names) if input_names is not None else \
        ([f"u[{j + 1}]" for j in range(u.shape[1])] if u is not None else [])
    input_groups = group_by_unit(input_names, units) if u is not None else []
    rows = len(state_groups) + 1 + len(input_groups)
    fig, axes = plt.subplots(rows, 1, figsize=(9, max(5.0, 1.75 * rows + 0.9)), sharex=True, squeeze=False)
    axes = axes[:, 0]
    row = 0
    for unit, idx in state_groups:
        ax = axes[row]
        for i in idx:
            ax.plot(t[k], x[k, i], lw=1.1, label=state_names[i])
        ax.set_ylabel(f"[{unit}]" if unit else "state (no unit)")
        ax.legend(fontsize=8, loc="best")
        row += 1
    ax = axes[row]
    names = list(barrier_names) if barrier_names is not None else [f"B[{i + 1}]" for i in range(b.shape[1])]
    for i in range(b.shape[1]):
        ax.plot(t[k], b[k, i], lw=1.1, label=names[i] if i < len(names) else f"B[{i + 1}]")
    ax.axhline(0.0, color="C3", lw=1.0, ls="--", label="B = 0 (boundary of S)")
    if np.any(np.isfinite(b)):
        kk, ii = np.unravel_index(int(np.argmax(np.where(np.isfinite(b), b, -np.inf))), b.shape)
        ax.plot(t[kk], b[kk, ii], "o", mfc="none", color="C3" if b[kk, ii] > 0 else "k", ms=7, mew=1.5,
                label=f"max B = {fmt_barrier(b[kk, ii])}")
    b_unit = common_unit([f"B[{i + 1}]" for i in range(b.shape[1])], units)
    ax.set_ylabel(axis_label("B_i (safe <= 0)", b_unit))
    ax.legend(fontsize=8, loc="best")
    row += 1
    lower, upper = _limits(input_lower, len(input_names)), _limits(input_upper, len(input_names))
    for unit, idx in input_groups:
        ax = axes[row]
        for c, j in enumerate(idx):
            colour = f"C{c % 10}"
            ax.plot(t[k], u[k, j], lw=1.1, color=colour, label=f"{input_names[j]} (filtered u)")
            if u_nom is not None:
                ax.plot(t[k], u_nom[k, j], lw=1.0, ls="--", color=colour, alpha=0.8, label=f"{input_names[j]} nominal")
        labelled = False
        for bound in sorted({float(v) for j in idx for v in (lower[j], upper[j]) if np.isfinite(v)}):
            ax.axhline(bound, color="0.3", lw=1.0, ls=":", label="_limit" if labelled else "input limits")
            labelled = True
        ax.set_ylabel(f"input [{unit}]" if unit else "input")
        ax.legend(fontsize=8, loc="best", ncol=2)
        row += 1
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[-1].set_xlim(t[0], t[-1])
    fig.suptitle(f"{summary.get('scenario', summary.get('case', ''))} ({summary.get('mode')}, FMI {summary.get('fmi', 2)} "
                 f"{summary.get('interface', 'cs')}): max B = {fmt_barrier(summary.get('max_barrier'))} "
                 f"({verdict_word(summary)})", fontsize=11)
    fig.tight_layout()
    save(fig, path)
    return Path(path)
