"""Adaptive cruise control (Ames et al., 2014) as a :class:`~rise_cbf.plants.plant_model.PlantModel`.

State x = (v, z): follower speed v (m/s) and gap z (m) to a lead car driving at the
constant speed ``v_lead``. Input u = F_w / m (m/s^2), the wheel force per unit mass
(normalised so that the QP is well scaled; the bounds |u| <= 0.3 g0 of the paper are
|F_w| <= 0.3 m g0). True dynamics::

    v_dot = u - F_r(v) / m,    F_r(v) = f0 + f1 v + f2 v^2    (rolling resistance)
    z_dot = v_lead - v

The controller's description (``scenarios/descriptions/acc.py``) knows
f = (0, v_lead - v) and g = (1, 0)^T but not the rolling resistance, so the unknown part
is d(x) = (-F_r(v) / m, 0). The description's ``v_lead`` must equal the plant's (the lead
speed is measured by the radar in practice); ``disturbance`` is defined relative to it.

Parameters of Ames et al. (2014): m = 1650 kg, f0 = 0.1 N, f1 = 5 N s/m,
f2 = 0.25 N s^2/m^2, v_lead = 14 m/s (desired speed 24 m/s, headway 1.8 s and the input
bounds live in the description).
"""
from __future__ import annotations

import numpy as np

from rise_cbf.plants.plant_model import PlantModel

#: Default plant parameters (Ames et al., 2014).
ACC_PARAMS = {"mass": 1650.0, "f0": 0.1, "f1": 5.0, "f2": 0.25, "v_lead": 14.0}
#: Units of the states, the input and the parameters.
ACC_UNITS = {"v": "m/s", "z": "m", "accel": "m/s2", "mass": "kg", "f0": "N", "f1": "N.s/m", "f2": "N.s2/m2",
             "v_lead": "m/s"}


def rolling_resistance(v, params: dict):
    """F_r(v) = f0 + f1 v + f2 v^2 in N (v in m/s; scalar or array)."""
    return params["f0"] + params["f1"] * v + params["f2"] * v * v


def _dynamics(t, x, u, params):
    v = x[0]
    return np.array([u[0] - rolling_resistance(v, params) / params["mass"], params["v_lead"] - v])


def _disturbance(t, x, u, params):
    return np.array([-rolling_resistance(x[0], params) / params["mass"], 0.0])


ACC_PLANT = PlantModel(
    name="AccPlant", n=2, m=1, dynamics=_dynamics, disturbance=_disturbance, x0=(10.0, 80.0),
    params=dict(ACC_PARAMS), state_names=("v", "z"), input_names=("accel",), units=dict(ACC_UNITS),
    ranges={"mass": "> 0"},
    description="Adaptive cruise control (Ames et al. 2014): v_dot = u - F_r(v)/m, z_dot = v_lead - v; "
                "ground truth d = (-F_r(v)/m, 0)",
)
