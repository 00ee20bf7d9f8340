"""Linear plants from a python-control state-space model.

A user passes any continuous-time ``control.StateSpace`` (A, B; the state is measured,
so C and D are not used) and an unknown model error d(t, x, params):

* :func:`make_linear_plant` gives the TRUE plant, xdot = A x + B u + d(t, x), as a
  :class:`~rise_cbf.plants.plant_model.PlantModel` (ground truth d);
* :func:`rise_cbf.scenarios.linear_description.make_linear_description` gives what the CONTROLLER
  knows, f = A x, g = B, an affine barrier B(x) = C_b x - c_b, and a built-in LQR nominal law
  u_nom = -K (x - x_ref) with K from ``control.lqr(sys, Q, R)``.

Relative degree: the filter needs every barrier row to be relative degree one,
grad B_i^T g = (C_b B)_i != 0. A position limit x1 <= c on a double integrator or a
mass-spring-damper (x = (position, velocity), B = (0, 1/m)^T) is relative degree TWO
(C_b B = 0); :func:`rise_cbf.scenarios.linear_description.ecbf_position_rows` builds the exponential-CBF style surrogate
B = x1 + k x2 - c instead (C_b B = k / m != 0): keeping x1 + k x2 <= c means
x1_dot <= (c - x1) / k, so x1 - c <= (x1(0) - c) exp(-t / k) <= 0 whenever x1(0) <= c, i.e.
the position limit itself holds for all time, and S intersected with {x1 <= c} is forward
invariant.

The default scenario (``LINEAR_PLANT``, ``scenarios/descriptions/linear.py``) is a mass-spring-
damper (m = 1 kg, k = 1 N/m, c = 0.5 N s/m) with an unmodelled softening of the spring,
d(x) = (0, eps x1^3 / m), eps = 0.4 N/m^3, and the limit |x1| <= 1 m.

A plant FMU of ``LINEAR_PLANT`` runs with numpy alone (python-control is needed only by
the description).
"""
from __future__ import annotations

from types import SimpleNamespace
from typing import Callable, Optional, Sequence

import numpy as np

from rise_cbf.plants.plant_model import PlantModel

#: Default plant: a mass-spring-damper, x = (position, velocity), u = force.
MSD_MASS, MSD_STIFFNESS, MSD_DAMPING = 1.0, 1.0, 0.5
DEFAULT_A = np.array([[0.0, 1.0], [-MSD_STIFFNESS / MSD_MASS, -MSD_DAMPING / MSD_MASS]])
DEFAULT_B = np.array([[0.0], [1.0 / MSD_MASS]])
DEFAULT_A.setflags(write=False)
DEFAULT_B.setflags(write=False)
#: Default model-error parameter (softening spring coefficient, N/m^3).
DEFAULT_ERROR_PARAMS = {"eps": 0.4}
#: Units of the default plant: x1 position (m), x2 velocity (m/s), force (N), eps (N/m^3).
DEFAULT_UNITS = {"x1": "m", "x2": "m/s", "force": "N", "eps": "N/m3"}


def state_space_matrices(sys) -> tuple[np.ndarray, np.ndarray]:
    """(A (n, n), B (n, m)) of a continuous-time state-space model, checked.

    Parameters
    ----------
    sys : control.StateSpace
        Or any object with ``A`` and ``B`` arrays (and optionally ``dt``, 0 or None for
        continuous time).

    Raises
    ------
    ValueError
        For a discrete-time model, inconsistent shapes or non-finite entries.
    """
    dt = getattr(sys, "dt", 0)
    if dt not in (0, None):
        raise ValueError(f"sys.dt: got {dt!r}, expected a continuous-time model (dt = 0)")
    a, b = np.array(sys.A, dtype=float), np.array(sys.B, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 1:
        raise ValueError(f"sys.A: got shape {a.shape}, expected (n, n) with n >= 1")
    if b.ndim != 2 or b.shape[0] != a.shape[0] or b.shape[1] < 1:
        raise ValueError(f"sys.B: got shape {b.shape}, expected ({a.shape[0]}, m) with m >= 1")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("sys.A, sys.B: got non-finite entries, expected finite matrices")
    return a, b


def make_linear_plant(sys, model_error: Callable, name: str = "LinearPlant", x0: Optional[Sequence[float]] = None,
                      params: Optional[dict] = None, state_names: Optional[Sequence[str]] = None,
                      input_names: Optional[Sequence[str]] = None, description: str = "",
                      units: Optional[dict] = None, ranges: Optional[dict] = None) -> PlantModel:
    """The true plant xdot = A x + B u + d(t, x, params).

    Parameters
    ----------
    sys : control.StateSpace
        Continuous-time model; only A (n, n) and B (n, m) are used (the state is
        measured). Any object with ``A`` and ``B`` arrays works.
    model_error : callable
        ``model_error(t, x, params) -> (n,)``, the unknown model error d (it must not
        depend on u: the filter's observer identifies a d(x), Sec. II).
    name : str
        PlantModel (and FMU) name.
    x0 : sequence of float, optional
        Default initial state (zeros when None).
    params : dict, optional
        Float parameters of ``model_error``, exposed as FMU parameters.
    state_names, input_names : sequence of str, optional
    description : str
    units, ranges : dict, optional
        Units of the states, inputs and parameters, and allowed ranges of the
        parameters, as in :class:`~rise_cbf.plants.plant_model.PlantModel`.

    Returns
    -------
    PlantModel

    Raises
    ------
    ValueError
        If ``model_error`` is not callable or does not return shape (n,) finite values
        at x0.
    """
    a, b = state_space_matrices(sys)
    n, m = a.shape[0], b.shape[1]
    if not callable(model_error):
        raise ValueError(f"model_error: got {type(model_error).__name__}, expected a callable (t, x, params) -> (n,)")
    params = {key: float(value) for key, value in (params or {}).items()}
    x0 = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float)
    d0 = np.asarray(model_error(0.0, x0, params), dtype=float)
    if d0.shape != (n,) or not np.all(np.isfinite(d0)):
        raise ValueError(f"model_error at x0 = {x0.tolist()}: got {d0.tolist()} (shape {d0.shape}), "
                         f"expected {n} finite values")
    a.setflags(write=False)
    b.setflags(write=False)

    def disturbance(t, x, u, p):
        return np.asarray(model_error(t, x, p), dtype=float)

    def dynamics(t, x, u, p):
        return a @ x + b @ np.asarray(u, dtype=float) + np.asarray(model_error(t, x, p), dtype=float)

    return PlantModel(name=name, n=n, m=m, dynamics=dynamics, disturbance=disturbance, x0=x0, params=params,
                      state_names=state_names, input_names=input_names, units=units or {}, ranges=ranges or {},
                      description=description or f"Linear plant xdot = A x + B u + d(x), n = {n}, m = {m}")


def softening_spring(t, x, params: dict) -> np.ndarray:
    """The default model error d(x) = (0, eps x1^3 / m): the true spring force is
    -k x1 + eps x1^3 (a softening Duffing spring), the model's -k x1."""
    return np.array([0.0, params["eps"] * x[0] ** 3 / MSD_MASS])


LINEAR_PLANT = make_linear_plant(
    SimpleNamespace(A=DEFAULT_A, B=DEFAULT_B, dt=0), softening_spring, name="LinearPlant", x0=(0.0, 0.0),
    params=DEFAULT_ERROR_PARAMS, state_names=("x1", "x2"), input_names=("force",), units=DEFAULT_UNITS,
    description="Mass-spring-damper xdot = A x + B u + d(x) with a softening spring d = (0, eps x1^3 / m)",
)
