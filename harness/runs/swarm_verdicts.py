"""Verdicts of a swarm run (``scenarios/descriptions/swarm.py``): collisions, Remark 7 along the run, and the
negative control of the nominal law alone.

Pure numpy (and the feasibility LP of :mod:`rise_cbf.rise_cbf_filter.feasibility`) on arrays: no FMI.

* :func:`pairwise_distances`: min over pairs of |p_i - p_j| at every sample, and which pair;
* :func:`collision_verdict`: no collision iff the smallest distance over the run is >= r0;
* :func:`remark7_along`: the uniform margin of K_UB (Remark 7) at evenly spread states of the
  run (>= 0: K_UB nonempty there);
* :func:`nominal_alone`: the plant driven by the description's nominal law with no filter
  (RK4 at the scenario's step): the negative control, which must collide.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from rise_cbf.rise_cbf_filter.feasibility import uniform_margin


@dataclass(frozen=True)
class CollisionVerdict:
    """The closest approach of any two agents.

    Attributes
    ----------
    min_distance : float
        min over t and pairs of |p_i(t) - p_j(t)| (m).
    t_min_distance : float
    pair : tuple of int
        The two agents (1-based) at that moment.
    r0 : float
        The collision distance.
    collision_free : bool
        min_distance >= r0.
    """

    min_distance: float
    t_min_distance: float
    pair: tuple
    r0: float
    collision_free: bool


def pairwise_distances(x: np.ndarray, agents: int) -> tuple:
    """(d_min (N,), i (N,), j (N,)): the smallest pairwise distance at each sample of the
    stacked positions x (N, 2 agents) and its pair (0-based, i < j)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != 2 * agents:
        raise ValueError(f"x: got shape {x.shape}, expected (N, {2 * agents}) for {agents} agents")
    iu, ju = np.triu_indices(agents, 1)
    pos = x.reshape(len(x), agents, 2)
    dist = np.linalg.norm(pos[:, iu] - pos[:, ju], axis=2)
    k = np.argmin(dist, axis=1)
    return dist[np.arange(len(x)), k], iu[k], ju[k]


def collision_verdict(t: np.ndarray, x: np.ndarray, agents: int, r0: float) -> CollisionVerdict:
    """No collision iff every pair stays at least r0 apart at every sample."""
    d, i, j = pairwise_distances(x, agents)
    if not np.all(np.isfinite(d)):
        k = int(np.argmax(~np.isfinite(d)))
        return CollisionVerdict(float("nan"), float(t[k]), (0, 0), float(r0), False)
    k = int(np.argmin(d))
    return CollisionVerdict(float(d[k]), float(t[k]), (int(i[k]) + 1, int(j[k]) + 1), float(r0), bool(d[k] >= r0))


def remark7_along(system, x: np.ndarray, params: dict, points: int = 40) -> dict:
    """Remark 7 on the run: the uniform margin of K_UB(x) (the LP of
    :func:`rise_cbf.rise_cbf_filter.feasibility.uniform_margin`, with the description's d_bar and k_b)
    at ``points`` states spread evenly over the run. Returns ``remark7_min_margin``, its
    time index ``remark7_worst_sample`` and ``remark7_holds`` (min margin >= 0)."""
    p = system.bound_params(params)
    cfg = system.config
    rows = np.unique(np.linspace(0, len(x) - 1, min(points, len(x))).astype(int))
    worst, at = np.inf, 0
    for k in rows:
        xk = x[k]
        margin = uniform_margin(system.jacobian(xk, p), system.barrier_value(xk, p), system.known_drift(0.0, xk, p),
                                system.gain(0.0, xk, p), cfg.k_b, cfg.d_bar, np.asarray(system.input_lower),
                                np.asarray(system.input_upper))
        if margin < worst:
            worst, at = float(margin), int(k)
    return {"remark7_min_margin": worst, "remark7_worst_sample": at, "remark7_holds": bool(worst >= 0.0),
            "remark7_points": int(len(rows))}


def nominal_alone(plant, system, x0, stop_time: float, step: float, params: dict, plant_params: dict) -> tuple:
    """(t, x): the plant (a :class:`~rise_cbf.plants.plant_model.PlantModel` with ``plant_params``)
    under the description's nominal law with no safety filter, RK4 at ``step`` (the
    negative control of the collision verdict)."""
    p = system.bound_params(params)
    pp = {**plant.params, **plant_params}
    steps = int(round(stop_time / step))
    x = np.empty((steps + 1, plant.n))
    x[0] = np.asarray(x0, dtype=float)
    t = step * np.arange(steps + 1)
    for k in range(steps):
        u = np.asarray(system.nominal(t[k], x[k], p), dtype=float)
        x[k + 1] = plant.rk4_step(t[k], x[k], u, step, pp)
    return t, x


def swarm_summary(system, plant, t, x, params: dict, stop_time: float, step: float, r0: float,
                  plant_params: dict) -> dict:
    """The swarm's verdicts as a flat dict: the run's :class:`CollisionVerdict` (keys
    ``min_distance`` ..), Remark 7 along it, and the nominal law alone
    (``unfiltered_min_distance``, ``unfiltered_collides``: must be True)."""
    agents = system.n // 2
    out = asdict(collision_verdict(t, x, agents, r0))
    out["pair"] = list(out["pair"])
    out["agents"] = agents
    out.update(remark7_along(system, x, params))
    t0, x0 = nominal_alone(plant, system, x[0], stop_time, step, params, plant_params)
    alone = collision_verdict(t0, x0, agents, r0)
    out.update(unfiltered_min_distance=alone.min_distance, unfiltered_t_min_distance=alone.t_min_distance,
               unfiltered_pair=list(alone.pair), unfiltered_collides=not alone.collision_free)
    return out
