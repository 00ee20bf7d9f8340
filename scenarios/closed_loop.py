"""An in-process closed loop (pure numpy, no FMI): plant model + described safety filter.

The loop mirrors the FMU co-simulation (Gauss-Seidel, filter before plant): at each
sample t_k = t_0 + k h the filter reads x_k, computes u_k from the description's
built-in nominal law and holds it over [t_k, t_k + h), over which the plant is
integrated by one :meth:`~rise_cbf.plants.plant_model.PlantModel.rk4_step`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Optional

import numpy as np

from rise_cbf.plants.plant_model import PlantModel
from rise_cbf.plants.plant_model import resolve_model as resolve_plant  # noqa: F401  (the name its callers use)
from rise_cbf.scenarios.scenario import Scenario
from rise_cbf.rise_cbf_filter.config import FilterConfig
from rise_cbf.rise_cbf_filter.system import SystemDescription, load_description

#: Names of the controller parameters that are gains of :class:`FilterConfig`
#: (the controller FMU's parameters ``alpha`` .. ``bound_form``); every other override
#: is a parameter of the description.
CONFIG_FIELDS = frozenset(f.name for f in dataclasses.fields(FilterConfig))


@dataclass
class ClosedLoopRecord:
    """Samples of one closed-loop run, one row per sample time t_k.

    Attributes
    ----------
    t : ndarray (N,)
    x : ndarray (N, n)
        Plant state x(t_k).
    u, u_nom : ndarray (N, m)
        Safe input applied over [t_k, t_k + h) and the nominal input.
    b : ndarray (N, r)
        B(x(t_k)).
    d, d_hat : ndarray (N, n)
        The plant's ground truth d(t_k, x_k, u_k) and the observer's estimate (zero in
        the modes without observer).
    x_tilde_norm : ndarray (N,)
    status : ndarray (N,) of int
        :class:`~rise_cbf.rise_cbf_filter.qp.QPStatus` values.
    residual, slack : ndarray (N,)
    config : FilterConfig
        The configuration the filter ran with.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    u_nom: np.ndarray
    b: np.ndarray
    d: np.ndarray
    d_hat: np.ndarray
    x_tilde_norm: np.ndarray
    status: np.ndarray
    residual: np.ndarray
    slack: np.ndarray
    config: FilterConfig

    @property
    def d_tilde(self) -> np.ndarray:
        """d - d_hat, shape (N, n)."""
        return self.d - self.d_hat


def split_overrides(system: SystemDescription, overrides: Optional[dict]) -> tuple[FilterConfig, dict]:
    """Split controller-parameter overrides into (config, description params).

    Parameters
    ----------
    system : SystemDescription
    overrides : dict, optional
        {name: value}; names of :class:`FilterConfig` fields change the gains, every
        other name must be a parameter of the description.

    Returns
    -------
    config : FilterConfig
        ``system.config`` with the gain overrides applied (validated again).
    params : dict
        The description's parameter overrides (checked by ``build_filter``).
    """
    overrides = dict(overrides or {})
    gains = {k: v for k, v in overrides.items() if k in CONFIG_FIELDS}
    params = {k: v for k, v in overrides.items() if k not in CONFIG_FIELDS}
    return dataclasses.replace(system.config, **gains), params


def simulate(plant: PlantModel, system: SystemDescription, x0, stop_time: float, step: float,
             overrides: Optional[dict] = None, plant_params: Optional[dict] = None) -> ClosedLoopRecord:
    """Run the filter of ``system`` (nominal: its built-in law) on ``plant``.

    Parameters
    ----------
    plant : PlantModel
    system : SystemDescription
        Must have a built-in ``nominal``; its state and input dimensions must match.
    x0 : array_like (n,)
    stop_time, step : float
        Horizon and sample length, s; round(stop_time / step) samples are taken.
    overrides : dict, optional
        Controller-parameter overrides (see :func:`split_overrides`).
    plant_params : dict, optional
        Overrides of ``plant.params``.

    Returns
    -------
    ClosedLoopRecord
    """
    if system.nominal is None:
        raise ValueError(f"system {system.name!r}: got no built-in nominal law, expected one for an in-process loop")
    if (system.n, system.m) != (plant.n, plant.m):
        raise ValueError(f"dimensions: got description (n, m) = {(system.n, system.m)}, plant {(plant.n, plant.m)}, "
                         "expected equal")
    if not (step > 0.0 and stop_time > 0.0):
        raise ValueError(f"stop_time, step: got {stop_time}, {step}, expected both > 0")
    cfg, params = split_overrides(system, overrides)
    p_sys = system.bound_params(params)
    unknown = sorted(set(plant_params or {}) - set(plant.params))
    if unknown:
        raise ValueError(f"plant_params: got unknown names {unknown}, expected some of {sorted(plant.params)}")
    p_plant = {**plant.params, **(plant_params or {})}
    filt = system.build_filter(params, cfg)
    steps = int(round(stop_time / step))
    x = np.array(x0, dtype=float)
    if x.shape != (plant.n,):
        raise ValueError(f"x0: got shape {x.shape}, expected ({plant.n},)")
    r = len(system.barrier_value(x, p_sys))
    n, m = plant.n, plant.m
    rec = {k: np.empty((steps, w)) for k, w in (("x", n), ("u", m), ("u_nom", m), ("b", r), ("d", n),
                                                 ("d_hat", n))}
    t_arr, xt, residual, slack = (np.empty(steps) for _ in range(4))
    status = np.empty(steps, dtype=int)
    for k in range(steps):
        t = k * step
        u_nom = np.asarray(system.nominal(t, x, p_sys), dtype=float)
        s = filt.step(t, x, u_nom, step)
        t_arr[k] = t
        rec["x"][k], rec["u"][k], rec["u_nom"][k], rec["b"][k] = x, s.u, u_nom, s.b
        rec["d"][k] = plant.disturbance(t, x, s.u, p_plant)
        rec["d_hat"][k] = s.d_hat
        xt[k], status[k], residual[k], slack[k] = s.x_tilde_norm, int(s.status), s.residual, s.slack
        x = plant.rk4_step(t, x, s.u, step, p_plant)
        if not np.all(np.isfinite(x)):
            raise FloatingPointError(f"plant state at t = {t + step:.6g}: got {x.tolist()}, expected finite values")
    return ClosedLoopRecord(t=t_arr, x_tilde_norm=xt, status=status, residual=residual, slack=slack, config=cfg,
                            **rec)


def simulate_scenario(scenario: Scenario, overrides: Optional[dict] = None,
                      stop_time: Optional[float] = None) -> ClosedLoopRecord:
    """:func:`simulate` of a :class:`~rise_cbf.scenarios.scenario.Scenario` (its plant, description,
    x0, step and parameter overrides; ``overrides`` on top of its controller parameters).

    Parameters
    ----------
    scenario : Scenario
    overrides : dict, optional
        E.g. one of ``scenario.negative_controls``.
    stop_time : float, optional
        Shorter horizon (the scenario's when None).
    """
    plant = resolve_plant(scenario.plant_ref)
    system = load_description(scenario.description)
    x0 = plant.x0 if scenario.x0 is None else scenario.x0
    return simulate(plant, system, x0, stop_time or scenario.stop_time, scenario.step,
                    {**scenario.controller_parameters, **(overrides or {})}, scenario.plant_parameters)
