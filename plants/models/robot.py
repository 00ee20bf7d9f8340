"""A planar single-integrator robot in an unknown wind field, as a :class:`~rise_cbf.plants.plant_model.PlantModel`.

State x = p = (p1, p2) (m), input u = commanded velocity (m/s). True dynamics::

    p_dot = u + w(p),   w(p) = (a1 sin(p2), a2 cos(p1))

The controller (``scenarios/descriptions/robot.py``) knows f = 0 and g = I; the wind is the
unknown part, d(x) = w(p), smooth and state dependent, with ||w|| <= sqrt(a1^2 + a2^2)
everywhere (0.36 m/s for the defaults a1 = 0.3, a2 = 0.2).
"""
from __future__ import annotations

import numpy as np

from rise_cbf.plants.plant_model import PlantModel

#: Default wind amplitudes, m/s.
ROBOT_PARAMS = {"wind_1": 0.3, "wind_2": 0.2}
#: Units of the states, the inputs and the parameters.
ROBOT_UNITS = {"p1": "m", "p2": "m", "v1": "m/s", "v2": "m/s", "wind_1": "m/s", "wind_2": "m/s"}


def wind(p, params: dict) -> np.ndarray:
    """w(p) = (wind_1 sin(p2), wind_2 cos(p1)), shape (2,)."""
    return np.array([params["wind_1"] * np.sin(p[1]), params["wind_2"] * np.cos(p[0])])


def _dynamics(t, x, u, params):
    return np.asarray(u, dtype=float) + wind(x, params)


def _disturbance(t, x, u, params):
    return wind(x, params)


ROBOT_PLANT = PlantModel(
    name="RobotPlant", n=2, m=2, dynamics=_dynamics, disturbance=_disturbance, x0=(-3.0, 1.5),
    params=dict(ROBOT_PARAMS), state_names=("p1", "p2"), input_names=("v1", "v2"), units=dict(ROBOT_UNITS),
    description="Planar single integrator p_dot = u + w(p) in the wind w = (a1 sin p2, a2 cos p1); "
                "ground truth d = w(p)",
)
