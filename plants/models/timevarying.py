"""A scalar plant under a time-varying disturbance, time being a state (Sec. II of the paper).

State x = (p, tau): position p and time tau (tau_dot = 1, so tau = t + tau(0)); input
u (velocity command). True dynamics::

    p_dot   = u + a sin(omega tau)
    tau_dot = 1

The controller (``scenarios/descriptions/timevarying.py``) knows f = (0, 1) and
g = (1, 0)^T (the time row of g is zero); the unknown part is the time-varying
disturbance written as a function of the state, d(x) = (a sin(omega tau), 0), which is
how the paper's d(x) covers time-varying disturbances.
"""
from __future__ import annotations

import numpy as np

from rise_cbf.plants.plant_model import PlantModel

#: Default amplitude (m/s) and angular frequency (rad/s) of the disturbance.
TIMEVARYING_PARAMS = {"amplitude": 0.5, "omega": 1.0}
#: Units: p in m (the amplitude is a speed, m/s), tau in s, u in m/s.
TIMEVARYING_UNITS = {"p": "m", "tau": "s", "u": "m/s", "amplitude": "m/s", "omega": "rad/s"}


def _disturbance(t, x, u, params):
    return np.array([params["amplitude"] * np.sin(params["omega"] * x[1]), 0.0])


def _dynamics(t, x, u, params):
    return np.array([u[0] + params["amplitude"] * np.sin(params["omega"] * x[1]), 1.0])


TIMEVARYING_PLANT = PlantModel(
    name="TimeVaryingPlant", n=2, m=1, dynamics=_dynamics, disturbance=_disturbance, x0=(0.0, 0.0),
    params=dict(TIMEVARYING_PARAMS), state_names=("p", "tau"), input_names=("u",), units=dict(TIMEVARYING_UNITS),
    description="p_dot = u + a sin(omega tau), tau_dot = 1 (time as a state); ground truth d = (a sin(omega tau), 0)",
)
