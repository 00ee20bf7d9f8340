"""Reports of a run: CSV of trajectories, PNG plots (matplotlib; one module per plot:
:mod:`rise_cbf.harness.runs.plot_states`, ``plot_trajectory``, ``plot_identification``,
``plot_barrier``, ``plot_xy``), the verdict table."""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from rise_cbf.harness.engines.master import Record
from rise_cbf.harness.runs.plot_barrier import plot_barrier
from rise_cbf.harness.runs.plot_identification import plot_identification
from rise_cbf.harness.runs.plot_states import common_unit, plot_scenario
from rise_cbf.harness.runs.plot_swarm import plot_swarm
from rise_cbf.harness.runs.plot_style import fmt_barrier
from rise_cbf.harness.runs.plot_trajectory import plot_trajectory
from rise_cbf.harness.runs.plot_xy import plot_xy

__all__ = ["write_record_csv", "write_csv", "write_run_reports", "verdict_table", "plot_trajectory",
           "plot_identification", "plot_scenario", "plot_barrier", "plot_xy"]


def write_record_csv(record: Record, path: Path, every: int = 1, extra_names=(), extra=None) -> Path:
    """Every recorded column, one row every ``every`` samples, plus optional derived columns."""
    rows = slice(0, len(record.t), max(1, int(every)))
    extra = np.zeros((len(record.t), 0)) if extra is None else extra
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time"] + list(record.columns) + list(extra_names))
        for k in range(len(record.t))[rows]:
            w.writerow([f"{record.t[k]:.6g}"] + [f"{v:.10g}" for v in record.data[k]] + [f"{v:.10g}" for v in extra[k]])
    return Path(path)


def write_csv(record: Record, path: Path, every: int = 1, *, signals: dict) -> Path:
    """Trajectories, one row every ``every`` samples, plus ||d_tilde||, d and, when the
    signals have it (``b_true``), B at the plant's true state as ``B_true[i]``.

    ``signals``: d and d_tilde (:func:`rise_cbf.harness.runs.scenario_run.scenario_signals`)."""
    sig = signals
    n = sig["d"].shape[1]
    # without ground truth d and d_tilde are the increment estimates: named so
    d_name, dt_name = ("d", "d_tilde") if sig.get("ground_truth", True) else ("d_estimate", "d_residual")
    extra_names = [f"{d_name}[{i + 1}]" for i in range(n)] + [f"{dt_name}[{i + 1}]" for i in range(n)] + \
        [f"{dt_name}_norm"]
    columns = [sig["d"], sig["d_tilde"], np.linalg.norm(sig["d_tilde"], axis=1)]
    if sig.get("b_true") is not None and len(sig["b_true"]) == len(record.t):
        extra_names += [f"B_true[{i + 1}]" for i in range(sig["b_true"].shape[1])]
        columns.append(sig["b_true"])
    extra = np.column_stack(columns)
    return write_record_csv(record, path, every, extra_names, extra)


def write_run_reports(record: Record, summary: dict, signals: dict, state_names, out: Path, label: str,
                      every: int = 1, trajectory: bool = False, system=None) -> None:
    """Write into ``out`` and name in ``summary`` (``csv``, ``plots``): ``<label>.csv``;
    ``<label>_states.png`` (``<label>_trajectory.png``, the paper's figure, when
    ``trajectory``); ``<label>_dtilde.png``; ``<label>_barrier.png`` (max_i B_i(t));
    and, for a 2-state system without the paper's figure, ``<label>_xy.png``.

    ``system``: the run's :class:`rise_cbf.rise_cbf_filter.system.SystemDescription`, for units,
    barrier names, input names and limits and the boundary of S in the x-y plane
    (without it: ``B[i]``, ``u[i]``, no units, no boundary)."""
    out = Path(out)
    write_csv(record, out / f"{label}.csv", every=every, signals=signals)
    units = dict(getattr(system, "units", None) or {})
    barrier_names = getattr(system, "barrier_names", None)
    b = signals["b"]
    if trajectory:
        states = plot_trajectory(record, summary, out / f"{label}_trajectory.png", b=b)
    elif summary.get("agents") and system is not None:  # a swarm: its paths instead of 2N state panels
        p = system.bound_params({k: v for k, v in (summary.get("description_parameters") or {}).items()
                                 if k in system.params})
        states = plot_swarm(record.t, signals["x"], summary, out / f"{label}_swarm.png", arena=float(p["arena"]),
                            r0=float(p["radius"]))
    else:
        u = signals.get("u")
        states = plot_scenario(record.t, signals["x"], b, state_names, summary, out / f"{label}_states.png",
                               units=units, barrier_names=barrier_names, u=u, u_nom=signals.get("u_nom"),
                               input_names=getattr(system, "input_names", None),
                               input_lower=getattr(system, "input_lower", None),
                               input_upper=getattr(system, "input_upper", None))
    plots = [states,
             plot_identification(record, summary, out / f"{label}_dtilde.png", signals=signals,
                                 unit=common_unit(state_names, units)),
             plot_barrier(record.t, b, summary, out / f"{label}_barrier.png", barrier_names=barrier_names,
                          unit=common_unit([f"B[{i + 1}]" for i in range(np.shape(b)[1])], units))]
    if not trajectory and np.shape(signals["x"])[1] == 2 and not summary.get("agents"):
        plots.append(plot_xy(record.t, signals["x"], b, summary, out / f"{label}_xy.png",
                             barrier=_barrier_at_max(system, summary, record.t, b), state_names=state_names,
                             units=units))
    summary["plots"] = [p.name for p in plots]
    summary["csv"] = f"{label}.csv"


def _barrier_at_max(system, summary: dict, t, b):
    """x -> B(x) of the description with the run's parameters, at the time of max B (a
    barrier that moves is drawn where the run came closest); None without ``system``."""
    if system is None or not hasattr(system, "barrier_value"):
        return None
    p = system.bound_params({k: v for k, v in (summary.get("description_parameters") or {}).items()
                             if k in system.params})
    k = int(np.unravel_index(int(np.argmax(np.where(np.isfinite(b), b, -np.inf))), np.shape(b))[0])
    at = float(t[k]) if getattr(system, "time_varying_barrier", False) else 0.0
    return lambda x: system.barrier_value(x, p, at)


def _fmt(v, spec=".3g"):
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return "inf" if math.isinf(v) else format(v, spec)
    return str(v)


TABLE_COLUMNS = (
    ("case", "case", "s"), ("mode", "mode", "s"), ("bound", "bound", "s"), ("DNN", "secondary_model", "s"),
    ("beta", "beta", ".3g"), ("max B", "max_barrier", "+.3e"), ("at t", "t_max_barrier", ".2f"), ("safe", "safe", "s"),
    ("|dt(0)|", "dtilde0", ".3g"), ("floor", "dtilde_floor", ".2e"), ("env.ratio", "worst_envelope_ratio", ".3g"),
    ("settle", "settle_time", ".3g"), ("ident.", "identified", "s"), ("c1", "c1", ".3g"), ("c2", "c2", ".3g"),
    ("beta req", "beta_required", ".3g"), ("(7) met", "gain_condition_met", "s"), ("QP fails", "qp_failures", "s"),
    ("max resid", "qp_max_residual", ".1e"), ("wall s", "wall_s", ".1f"),
)


#: Figures of the observer: no value for a case without one (mode robust or model).
OBSERVER_KEYS = ("beta",)


def _cell(s: dict, key: str, spec: str) -> str:
    if key in OBSERVER_KEYS and s.get("mode") is not None and s.get("mode") != "rise":
        return "n/a"  # no observer runs: its gain means nothing
    if key == "max_barrier":
        return fmt_barrier(s.get(key)) if s.get(key) is not None else "n/a"
    return _fmt(s.get(key), spec) if spec != "s" else _fmt(s.get(key))


def verdict_table(summaries: Sequence[dict]) -> str:
    """A plain-text table of the verdicts, one row per case: max B with 4 significant
    digits (``+5.888e-04``), no beta for a case without an observer."""
    header = [c[0] for c in TABLE_COLUMNS]
    rows = []
    for s in summaries:
        rows.append([_cell(s, key, spec) for _, key, spec in TABLE_COLUMNS])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    line = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, widths))
    out = [line(header), line(["-" * w for w in widths])] + [line(r) for r in rows]
    for s in summaries:
        if s.get("error"):
            out.append(f"{s['case']}: stopped early: {s['error']}")
    return "\n".join(out)


