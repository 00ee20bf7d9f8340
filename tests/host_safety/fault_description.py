"""A system description whose nominal law raises on demand (host-safety suite only).

The tank of ``examples/tank_level.py``; parameter ``raise_kind`` makes the nominal law
raise from ``t >= raise_at`` on: 1 KeyboardInterrupt, 2 SystemExit, 3 ValueError, 0 never.
It checks that what a description raises, whatever it is, is contained by the FMU.
"""
import numpy as np

from rise_cbf.rise_cbf_filter.config import FilterConfig
from rise_cbf.rise_cbf_filter.system import SystemDescription

RAISED = {1: KeyboardInterrupt, 2: SystemExit, 3: ValueError}


def describe(resources):
    h_max, h_min = 2.0, 0.5

    def barrier(t, x, p):
        return np.array([x[0] - p["h_max"], p["h_min"] - x[0]])

    def nominal(t, x, p):
        kind = int(p["raise_kind"])
        if kind in RAISED and t >= p["raise_at"]:
            raise RAISED[kind](f"raised by the description at t = {t}")
        return np.array([np.clip(2.0 * (1.0 - x[0]), -0.5, 0.5)])

    return SystemDescription(
        name="Fault", n=1, m=1, barrier=barrier,
        config=FilterConfig(alpha=8.0, k_d=2.0, beta=0.5, d_bar=0.2 * np.sqrt(h_max), k_b=5.0),
        input_lower=[-0.5], input_upper=[0.5], nominal=nominal,
        params={"h_max": h_max, "h_min": h_min, "raise_kind": 0.0, "raise_at": 0.0},
        sample_lower=[h_min], sample_upper=[h_max],
        state_names=["level"], input_names=["pump"],
        description="host-safety suite: a description that raises on demand",
    )
