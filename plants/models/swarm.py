"""A swarm of N planar single-integrator agents in an unknown wind, as a :class:`~rise_cbf.plants.plant_model.PlantModel`.

State x = (x1, y1, x2, y2, ..., xN, yN) (m), input u = the agents' commanded velocities
(vx1, vy1, ...) (m/s). True dynamics, agent by agent::

    p_i_dot = u_i + w(p_i),   w(p) = (wind_1 sin(y / wind_length), wind_2 cos(x / wind_length))

The controller (``scenarios/descriptions/swarm.py``) knows f = 0 and g = I; the wind is the
unknown part, d(x) = (w(p_1), ..., w(p_N)), with ||w(p_i)|| <= sqrt(wind_1^2 + wind_2^2)
per agent and ||d|| <= sqrt(N (wind_1^2 + wind_2^2)) for the whole swarm.

``SWARM_PLANT`` is the 20-agent plant of the library's ``swarm`` scenario; ``SWARM_PLANT_<N>``
(e.g. ``rise_cbf.plants.models.swarm:SWARM_PLANT_5``) is the N-agent one, made on first use by
:func:`swarm_plant` (the plant FMUs are built from such references).
"""
from __future__ import annotations

import functools
import re

import numpy as np

from rise_cbf.plants.plant_model import PlantModel

#: Agents of the library's scenario.
DEFAULT_AGENTS = 20
#: Largest swarm a reference may name (n = 2 N states).
MAX_AGENTS = 200
#: Default wind amplitudes (m/s) and length scale (m).
SWARM_PARAMS = {"wind_1": 0.04, "wind_2": 0.03, "wind_length": 2.0}


def agent_names(agents: int) -> tuple:
    """(state names, input names): ``x1, y1, ...`` and ``vx1, vy1, ...``."""
    states = tuple(f"{c}{i + 1}" for i in range(agents) for c in ("x", "y"))
    inputs = tuple(f"v{c}{i + 1}" for i in range(agents) for c in ("x", "y"))
    return states, inputs


def start_positions(agents: int, circle: float) -> np.ndarray:
    """The agents evenly on the circle of radius ``circle`` about the origin, shape (N, 2)."""
    angle = 2.0 * np.pi * np.arange(agents) / agents
    return circle * np.stack([np.cos(angle), np.sin(angle)], axis=1)


def wind(x, params: dict) -> np.ndarray:
    """d(x) = (w(p_1), ..., w(p_N)) for the stacked positions x (2N,), shape (2N,)."""
    p = np.asarray(x, dtype=float).reshape(-1, 2)
    s = params["wind_length"]
    out = np.empty_like(p)
    out[:, 0] = params["wind_1"] * np.sin(p[:, 1] / s)
    out[:, 1] = params["wind_2"] * np.cos(p[:, 0] / s)
    return out.ravel()


def _dynamics(t, x, u, params):
    return np.asarray(u, dtype=float) + wind(x, params)


def _disturbance(t, x, u, params):
    return wind(x, params)


@functools.lru_cache(maxsize=None)
def swarm_plant(agents: int) -> PlantModel:
    """The N-agent swarm plant, starting on the circle of radius 4 m (the scenario's start).

    Raises
    ------
    ValueError
        ``agents`` not an integer in 2 .. :data:`MAX_AGENTS`.
    """
    if isinstance(agents, bool) or not isinstance(agents, (int, np.integer)) or not 2 <= agents <= MAX_AGENTS:
        raise ValueError(f"agents: got {agents!r}, expected an integer in 2 .. {MAX_AGENTS}")
    agents = int(agents)
    states, inputs = agent_names(agents)
    units = {name: "m" for name in states}
    units.update({name: "m/s" for name in inputs})
    units.update(wind_1="m/s", wind_2="m/s", wind_length="m")
    return PlantModel(
        name=f"Swarm{agents}Plant", n=2 * agents, m=2 * agents, dynamics=_dynamics, disturbance=_disturbance,
        x0=tuple(float(v) for v in start_positions(agents, 4.0).ravel()), params=dict(SWARM_PARAMS),
        state_names=states, input_names=inputs, units=units, ranges={"wind_length": "> 0"},
        description=f"{agents} planar single integrators p_i_dot = u_i + w(p_i) in the wind "
                    "w = (a1 sin(y/l), a2 cos(x/l)); ground truth d = (w(p_1), ..., w(p_N))",
    )


SWARM_PLANT = swarm_plant(DEFAULT_AGENTS)

_REF = re.compile(r"SWARM_PLANT_([0-9]+)")


def __getattr__(name: str):
    """``SWARM_PLANT_<N>``: the N-agent plant (a plant reference names an attribute)."""
    match = _REF.fullmatch(name)
    if match is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return swarm_plant(int(match.group(1)))
