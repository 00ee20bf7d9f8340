"""Step cost of the bound forms and observer integrators, as ratios in one process.

The paper's dnn-rise filter (``SafetyFilter.step_values``, in process) is replayed on
the inputs of one recorded closed loop (the paper's Euler loop, K = 5, h = 1e-4, the
first 6 s reach the boundary of the square so the QP is active) for each variant; the
baseline is the paper's ``floored`` form with the Euler observer, measured in the same
process. Each variant is timed ``--rounds`` times, interleaved, and the best round is
kept (the machine is shared: the minimum is the least disturbed).

Usage::

    python bench/bench_sampled.py [--steps N] [--rounds R] [--out FILE.json]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_ROOT))  # the checkout, for bench.checkout
from bench.checkout import use_checkout  # noqa: E402

use_checkout(_ROOT)  # this checkout, installed or not

from rise_cbf.plants.models.paper_example import f_k, nominal_tracker  # noqa: E402
from rise_cbf.rise_cbf_filter.system import load_description  # noqa: E402

PAPER = _ROOT / "scenarios" / "descriptions" / "paper.py"
STEP = 1e-4

#: name -> FilterConfig changes (the first is the baseline)
VARIANTS = {
    "floored (paper, baseline)": {},
    "theorem": {"bound_form": "theorem"},
    "sampled": {"bound_form": "sampled"},
    "sampled, noise bound": {"bound_form": "sampled", "noise_bound": 5.66e-5},
    "sampled, input_delay 1 (Jacobi prediction)": {"bound_form": "sampled", "input_delay": 1},
    "floored, matched observer": {"observer_integrator": "matched"},
    "floored, monitor fallback": {"monitor_hold": 0.1},
}


def record_inputs(steps: int) -> list:
    """(t, x, u_nom) of the paper's Euler loop under the baseline filter."""
    system = load_description(PAPER)
    filt = system.build_filter({"secondary_model": True}, system.config)
    x, rows = np.zeros(2), []
    for k in range(steps):
        t = k * STEP
        u_nom = nominal_tracker(t, x, 5.0)
        rows.append((t, x.copy(), u_nom))
        x = x + STEP * (f_k(x) + filt.step(t, x, u_nom, STEP).u)
    return rows


def time_variant(changes: dict, rows: list) -> float:
    """us per step_values call of one variant over the recorded inputs."""
    system = load_description(PAPER)
    filt = system.build_filter({"secondary_model": True}, dataclasses.replace(system.config, **changes))
    step = filt.step_values
    t0 = time.perf_counter()
    for t, x, u_nom in rows:
        step(t, x, u_nom, STEP)
    return 1e6 * (time.perf_counter() - t0) / len(rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=60000, help="recorded steps replayed per round (default 60000)")
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds per variant (default 5)")
    p.add_argument("--out", default=None, help="write the figures as JSON")
    args = p.parse_args(argv)
    rows = record_inputs(args.steps)
    best = {name: float("inf") for name in VARIANTS}
    for _ in range(args.rounds):
        for name, changes in VARIANTS.items():
            best[name] = min(best[name], time_variant(changes, rows))
    base = best[next(iter(VARIANTS))]
    print(f"{'variant':45s} {'us/step':>8s} {'ratio':>6s}")
    for name, us in best.items():
        print(f"{name:45s} {us:8.1f} {us / base:6.2f}")
    if args.out:
        Path(args.out).write_text(json.dumps({"steps": args.steps, "rounds": args.rounds, "us_per_step": best,
                                              "ratio": {k: v / base for k, v in best.items()}}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
