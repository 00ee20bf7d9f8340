"""Example system description: keep a tank's level between two marks.

    h_dot = u + d(h),   u = pump flow (m/s of level), |u| <= 0.5
    d(h) = -0.2 sqrt(h)  (Torricelli outflow through an unknown orifice: unknown here)

Safe set: h_min <= h <= h_max, i.e. B(h) = (h - h_max, h_min - h) <= 0. The controller
knows f = 0 and g = 1; d_bar = 0.2 sqrt(h_max) bounds |d| on S. Nominal law: fill
towards a set point above h_max (so the filter has something to do).

Build its controller FMU:  rise-cbf build --system examples/tank_level.py --out fmus
"""
import numpy as np

from rise_cbf.rise_cbf_filter.config import FilterConfig
from rise_cbf.rise_cbf_filter.system import SystemDescription


def describe(resources):
    h_max, h_min = 2.0, 0.5

    def barrier(t, x, p):
        return np.array([x[0] - p["h_max"], p["h_min"] - x[0]])

    def nominal(t, x, p):
        return np.array([np.clip(2.0 * (p["h_set"] - x[0]), -0.5, 0.5)])

    return SystemDescription(
        name="TankLevel", n=1, m=1,
        barrier=barrier,                       # Jacobian by complex step (automatic)
        config=FilterConfig(alpha=8.0, k_d=2.0, beta=0.5, d_bar=0.2 * np.sqrt(h_max), k_b=5.0),
        input_lower=[-0.5], input_upper=[0.5],
        nominal=nominal,
        params={"h_max": h_max, "h_min": h_min, "h_set": 2.5},
        sample_lower=[h_min], sample_upper=[h_max],
        state_names=["level"], input_names=["pump"],
        barrier_names=["level below h_max", "level above h_min"],
        units={"level": "m", "pump": "m/s", "h_max": "m", "h_min": "m", "h_set": "m", "B[1]": "m", "B[2]": "m"},
        ranges={"h_max": "> 0", "h_min": ">= 0"},   # optional: units and allowed ranges, in the FMU's model description
        description="Tank level kept in [h_min, h_max] by a pump, outflow unknown",
    )
