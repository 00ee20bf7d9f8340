"""Turn one recorded paper case into its summary: every verdict and the figures behind it."""
from __future__ import annotations

import numpy as np

from rise_cbf_filter.rates import convergence_rate

from .master import Record
from .paper_cases import PaperCase, controller_parameter_values
from .verdicts import as_dict, gain_verdict, identification_verdict, qp_health, safety_verdict

#: The paper's reported figures (Sec. V), beside which ours are shown.
PAPER_FIGURES = {
    "dnn-rise": {"max_barrier": -0.001, "c1": 0.54, "c2": 4.02, "beta_required": 1.19},
    "rise": {"max_barrier": None, "c1": 2.2, "c2": 15.0, "beta_required": 4.7},
    "dnn-only": {"max_barrier": 0.26},
    "robust": {"max_barrier": -0.2},
}


def disturbance_signals(record: Record) -> dict:
    """d = f_true - f_hat, d_tilde = d - d_hat and ||x_tilde||, all at the samples t_k."""
    f_true = record.columns_like("plant.f_true", 2)
    f_hat = record.columns_like("controller.f_hat", 2)
    d_hat = record.columns_like("controller.d_hat", 2)
    d = f_true - f_hat
    return {"d": d, "d_tilde": d - d_hat, "x_tilde_norm": record.column("controller.x_tilde_norm")}


def evaluate_case(case: PaperCase, record: Record, step: float, stop_time: float,
                  tolerance: float = 0.01, derivative_spacing: float = 0.01) -> dict:
    """All verdicts of one run as a flat, JSON-ready dict (the ``summary.json`` entry)."""
    p = controller_parameter_values(case)
    rate = convergence_rate(p["alpha"], p["k_d"])
    summary = {"case": case.name, "description": case.description, "mode": case.mode,
               "secondary_model": bool(case.secondary_model), "beta": float(p["beta"]),
               "alpha": p["alpha"], "k_d": p["k_d"], "d_bar": p["d_bar"], "k_b": p["k_b"],
               "d_ub_floor": p["d_ub_floor"], "step": float(step), "stop_time": float(stop_time),
               "steps": int(len(record.t)), "completed": record.completed, "error": record.error,
               "wall_s": round(float(record.wall_s), 3),
               "us_per_step": round(1e6 * record.wall_s / max(1, len(record.t)), 2)}
    if len(record.t) < 3:
        return summary
    b = record.columns_like("controller.B", 4)
    sig = disturbance_signals(record)
    verdicts = as_dict(
        safety_verdict(record.t, b),
        identification_verdict(record.t, sig["d_tilde"], sig["x_tilde_norm"], rate, tolerance),
        gain_verdict(record.t, sig["d"], p["alpha"], p["k_d"], p["beta"], observer_runs=case.mode == "rise",
                     spacing=derivative_spacing),
        qp_health(record.column("controller.qp_status"), record.column("controller.qp_residual"),
                  record.column("controller.slack")),
    )
    summary.update(verdicts)
    summary["mean_du_norm"] = float(np.mean(record.column("controller.du_norm")))
    summary["controller_warnings"] = int(record.warnings.get("controller", 0))
    summary["paper"] = PAPER_FIGURES.get(case.name, {})
    return summary
