"""The paper's plant (Sec. V) as a :class:`~rise_cbf.plants.plant_model.PlantModel`.

The controller's description knows f = 0 (or the DNN) and g = I; the ground truth
reported is f_k(x) itself (the harness subtracts the controller's f_hat).
"""
from __future__ import annotations

from rise_cbf.plants.models.paper_example import f_k
from rise_cbf.plants.plant_model import PlantModel


def _dynamics(t, x, u, params):
    return f_k(x) + u


def _disturbance(t, x, u, params):
    return f_k(x)


PAPER_PLANT = PlantModel(
    name="PaperPlant", n=2, m=2, dynamics=_dynamics, disturbance=_disturbance, x0=(0.0, 0.0),
    description="Sec. V plant of Isaly et al.: xdot = f_k(x) + u; ground truth f_k(x)",
)
