"""The reproducibility contract (docs/developers.md#reproducibility-contract) as the tests
apply it.

* Within one machine and one environment results are bit-identical: a test compares two
  results computed in the same run exactly.
* Across machines, numpy or BLAS builds and backends the verdicts are identical and every
  figure stays within a tolerance measured by ``bench/study_reproducibility.py``
  (``tests/data/reproducibility_tolerances.json``): :data:`TOLERANCE_FACTOR` times the
  largest deviation measured there, and at least :data:`FLOOR_RELATIVE` of the figure.
* Figures that follow the sign term's chatter (:data:`CHATTER_KEYS`) are never compared as
  values: through their verdict, or not at all.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

TOLERANCES_FILE = Path(__file__).parent / "data" / "reproducibility_tolerances.json"

#: The tolerance is this many times the largest deviation the study measured ...
TOLERANCE_FACTOR = 10.0
#: ... and never below this fraction of the figure's magnitude (about 4500 ulps): a figure
#: that no variant of the study moved may still move by rounding on another machine. It is
#: nine orders of magnitude below what the negative controls change (1 % of beta moves
#: max B and the records by 1e-3 and more).
FLOOR_RELATIVE = 1e-12

#: Verdicts and counts: identical across machines and backends.
VERDICT_KEYS = ("completed", "safe", "envelope_holds", "xtilde_bound_met", "identified", "gain_condition_met",
                "qp_failures", "monitor_trips", "barrier_index", "steps", "controller_warnings")
#: Figures: within the measured tolerance.
FIGURE_KEYS = ("max_barrier", "max_barrier_measured", "closest_approach", "dtilde0", "dtilde_floor", "c1", "c2",
               "beta_required", "mean_d_ub", "max_d_ub", "mean_d_residual", "max_d_residual", "mean_du_norm",
               "max_slack", "worst_envelope_ratio", "worst_envelope_ratio_to_floor", "xtilde_worst_ratio",
               "guarantee_lost_fraction")
#: Figures that follow the chatter of the sign term or of a flat maximum: the last ||d_tilde||
#: sample, the time of max B (any of several near-equal maxima), the settle and worst-ratio
#: times. Compared through their verdicts (``identified``, ``settle_time is None``), not as values.
CHATTER_KEYS = ("final_dtilde", "t_max_barrier", "settle_time", "t_worst_ratio")
#: The QP's constraint residual: not a figure of the method but of the solver; on every
#: machine it must stay below this bound (far below the barrier margins).
QP_RESIDUAL_BOUND = 1e-8


def load_tolerances() -> dict:
    """The measured worst deviations, by record (the study's ``measured_worst``)."""
    return json.loads(TOLERANCES_FILE.read_text())["measured_worst"]


def worst_of(*parts: str, label: str | None = None) -> dict:
    """Per figure (or CSV column), the largest deviation over several parts of the study (for
    example a cross-backend comparison: another machine's and the other backend's
    deviations); ``label`` picks one run's entry of CSV parts (``paper2fine_csv``: ``rise``)."""
    tolerances = load_tolerances()
    worst = {}
    for part in parts:
        entry = tolerances[part] if label is None else tolerances[part][label]
        for key, value in entry.items():
            worst[key] = max(worst.get(key, 0.0), value)
    return worst


def tolerance(measured_worst: float, magnitude: float) -> float:
    """The contract's tolerance for a figure of this magnitude whose study deviation was
    ``measured_worst``."""
    floor = max(FLOOR_RELATIVE * abs(float(magnitude)), math.ulp(0.0))
    return max(TOLERANCE_FACTOR * float(measured_worst), floor)


def column_tolerances(measured_worst, reference: np.ndarray) -> np.ndarray:
    """Per-column tolerances of a record of shape (rows, columns)."""
    scale = np.max(np.abs(reference), axis=0) if reference.size else np.zeros(reference.shape[1])
    return np.array([tolerance(w, s) for w, s in zip(measured_worst, scale)])


def record_problems(got: np.ndarray, reference: np.ndarray, measured_worst, names=None) -> list:
    """What differs beyond the contract between two records of one shape (empty: within it).

    Parameters
    ----------
    got, reference : ndarray, shape (rows, columns)
    measured_worst : sequence of float, length columns
        The study's largest deviation per column.
    names : sequence of str, optional
        Column names for the messages.
    """
    if got.shape != reference.shape:
        return [f"shape: got {got.shape}, expected {reference.shape}"]
    tol = column_tolerances(measured_worst, reference)
    problems = []
    for j in range(reference.shape[1]):
        dev = np.abs(got[:, j] - reference[:, j])
        same_nan = np.isnan(got[:, j]) & np.isnan(reference[:, j])
        dev[same_nan] = 0.0
        worst = int(np.argmax(dev))
        if not dev[worst] <= tol[j]:
            name = names[j] if names is not None else f"column {j}"
            problems.append(f"{name}: deviation {dev[worst]:.3g} at row {worst} (got {float(got[worst, j])!r}, "
                            f"expected {float(reference[worst, j])!r}), tolerance {tol[j]:.3g}")
    return problems


def summary_problems(got: dict, reference: dict, measured_worst: dict, keys=None) -> list:
    """What differs beyond the contract between two run summaries (empty: within it).

    Verdicts must be equal; each figure of ``FIGURE_KEYS`` (or ``keys``) that the study
    measured must be within its tolerance; chatter figures only agree on being None or not;
    the QP residual stays below :data:`QP_RESIDUAL_BOUND`.
    """
    problems = [f"{k}: got {got.get(k)!r}, expected {reference.get(k)!r}" for k in VERDICT_KEYS
                if k in reference and got.get(k) != reference.get(k)]
    for k in keys or FIGURE_KEYS:
        if k not in reference:
            continue
        a, b = got.get(k), reference.get(k)
        if a is None or b is None:
            if (a is None) != (b is None):
                problems.append(f"{k}: got {a!r}, expected {b!r}")
            continue
        tol = tolerance(measured_worst.get(k, 0.0), b)
        if not abs(float(a) - float(b)) <= tol:
            problems.append(f"{k}: got {a!r}, expected {b!r} within {tol:.3g}")
    for k in CHATTER_KEYS:
        if k in reference and (got.get(k) is None) != (reference.get(k) is None):
            problems.append(f"{k}: got {got.get(k)!r}, expected {reference.get(k)!r} (None or not)")
    if "qp_max_residual" in got and not got["qp_max_residual"] <= QP_RESIDUAL_BOUND:
        problems.append(f"qp_max_residual: got {got['qp_max_residual']!r}, expected <= {QP_RESIDUAL_BOUND}")
    return problems
