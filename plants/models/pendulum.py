"""A pendulum with unknown viscous damping and smooth Coulomb friction, as a :class:`~rise_cbf.plants.plant_model.PlantModel`.

State x = (theta, omega) (rad, rad/s), theta = 0 hanging down; input u = torque (N m).
True dynamics::

    theta_dot = omega
    omega_dot = (u - m g l sin(theta) - b omega - tau_c tanh(omega / w_s)) / (m l^2)

The controller (``scenarios/descriptions/pendulum.py``) knows the rigid-body part,
f = (omega, -(g / l) sin(theta)) and g = (0, 1 / (m l^2))^T; the friction is the unknown
part, d(x) = (0, -(b omega + tau_c tanh(omega / w_s)) / (m l^2)). The tanh is a smooth
Coulomb friction (tau_c sign(omega) as w_s -> 0), so d is C^2 as Theorem 1 needs.
The description's m, l, g must equal the plant's; ``disturbance`` is relative to them.
"""
from __future__ import annotations

import numpy as np

from rise_cbf.plants.plant_model import PlantModel

#: Default parameters: mass (kg), length (m), gravity (m/s^2), viscous damping b (N m s),
#: Coulomb torque tau_c (N m), smoothing speed w_s (rad/s).
PENDULUM_PARAMS = {"mass": 1.0, "length": 1.0, "gravity": 9.81, "damping": 0.2, "coulomb": 0.3,
                   "smoothing": 0.5}
#: Units of the states, the input and the parameters (b omega is a torque: b in N m s / rad).
PENDULUM_UNITS = {"theta": "rad", "omega": "rad/s", "torque": "N.m", "mass": "kg", "length": "m",
                  "gravity": "m/s2", "damping": "N.m.s/rad", "coulomb": "N.m", "smoothing": "rad/s"}
#: Hard ranges: the dynamics divide by m l^2 and by w_s.
PENDULUM_RANGES = {"mass": "> 0", "length": "> 0", "smoothing": "> 0"}


def friction_torque(omega, params: dict):
    """b omega + tau_c tanh(omega / w_s), N m."""
    return params["damping"] * omega + params["coulomb"] * np.tanh(omega / params["smoothing"])


def _disturbance(t, x, u, params):
    inertia = params["mass"] * params["length"] ** 2
    return np.array([0.0, -friction_torque(x[1], params) / inertia])


def _dynamics(t, x, u, params):
    m, l, g = params["mass"], params["length"], params["gravity"]
    inertia = m * l * l
    return np.array([x[1], (u[0] - m * g * l * np.sin(x[0]) - friction_torque(x[1], params)) / inertia])


PENDULUM_PLANT = PlantModel(
    name="PendulumPlant", n=2, m=1, dynamics=_dynamics, disturbance=_disturbance, x0=(0.0, 0.0),
    params=dict(PENDULUM_PARAMS), state_names=("theta", "omega"), input_names=("torque",),
    units=dict(PENDULUM_UNITS), ranges=dict(PENDULUM_RANGES),
    description="Pendulum with unknown damping and tanh Coulomb friction; ground truth "
                "d = (0, -(b omega + tau_c tanh(omega / w_s)) / (m l^2))",
)
