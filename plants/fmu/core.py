"""The FMI-independent core of the plant FMUs: parameters, validation, integration.

:class:`PlantCore` holds one instance's parameters, inputs, state and time and steps a
:class:`~rise_cbf.plants.plant_model.PlantModel`; :func:`variable_annotations` gives the units and
ranges the builders write into the model description. It imports neither pythonfmu nor
pythonfmu3, so each FMI version's slave (:mod:`rise_cbf.plants.fmu.fmi2_plant`, pythonfmu;
:mod:`rise_cbf.plants.fmu.fmi3_plant`, pythonfmu3) needs only its own library, which its builder
bundles: an FMI 3 plant runs in a host without pythonfmu.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np
from rise_cbf.fmi_units import Interval, per_second

from rise_cbf.plants.plant_model import PlantModel

#: Values of the ``integrator`` parameter.
INTEGRATORS = ("euler", "rk4")

#: Start values of the integration parameters (``euler``, as the paper integrates).
DEFAULT_INTEGRATOR = "euler"
DEFAULT_SUBSTEPS = 10

#: Description of every ``d_true[i]`` output.
GROUND_TRUTH_DESCRIPTION = "ground truth of the unknown dynamics d; a controller must not read it"

#: Variable names the slaves define themselves (a model parameter must not reuse them).
RESERVED_NAMES = ("x0", "integrator", "substeps", "d_true", "time")


#: Allowed range of the ``substeps`` parameter (both FMI versions).
SUBSTEPS_RANGE = ">= 1"


def variable_annotations(model: PlantModel, fmi_version: int) -> tuple:
    """Units and allowed ranges of the variables of a plant FMU, by variable name.

    The model's own ``units`` (states, inputs, parameters) plus the derived ones:
    ``x0[i]`` has the unit of state i, ``d_true[i]`` (and, in FMI 3, ``der(<state>)``)
    the unit of state i per second, and the FMI 3 independent variable ``time`` is in
    s. Ranges: the model's ``ranges`` and ``substeps >= 1``.

    Parameters
    ----------
    model : PlantModel
    fmi_version : int
        2 or 3 (3 adds ``time`` and ``der(...)``).

    Returns
    -------
    (dict, dict)
        ``{variable name: unit}`` and ``{variable name: rise_cbf.fmi_units.Interval}``.
    """
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version: got {fmi_version!r}, expected 2 or 3")
    units = dict(model.units)
    for i, state in enumerate(model.state_names):
        unit = model.units.get(state)
        if unit is not None:
            units[f"x0[{i + 1}]"] = unit
            units[f"d_true[{i + 1}]"] = per_second(unit)
            if fmi_version == 3:
                units[f"der({state})"] = per_second(unit)
    if fmi_version == 3:
        units["time"] = "s"
    ranges = dict(model.ranges)
    ranges["substeps"] = Interval.parse(SUBSTEPS_RANGE)
    return units, ranges


class PlantCore:
    """The FMI-independent state of one plant instance.

    Holds parameters, inputs, state and time as numpy arrays the FMU variables read
    and write, validates the parameters and integrates over a communication step.

    Parameters
    ----------
    model : PlantModel

    Attributes
    ----------
    model : PlantModel
    t : float
        Time of ``x``.
    x, u, x0 : ndarray
        State, held input, initial state.
    params : dict
        The model's parameters (passed to its callbacks).
    integrator : str
    substeps : int
    initialized : bool
        Initialization ended (:meth:`initialize`).
    """

    def __init__(self, model: PlantModel):
        self.model = model
        clashes = sorted(set(model.params) & (set(RESERVED_NAMES) | set(model.state_names) | set(model.input_names)))
        if clashes:
            raise ValueError(f"model {model.name!r} params: got names {clashes}, expected none of "
                             f"{list(RESERVED_NAMES)} or the state and input names")
        self.t = 0.0
        self.x0 = np.array(model.x0, dtype=float)
        self.x = self.x0.copy()
        self.u = np.zeros(model.m)
        self.params = {name: float(value) for name, value in model.params.items()}
        self.integrator = DEFAULT_INTEGRATOR
        self.substeps = DEFAULT_SUBSTEPS
        self.initialized = False
        self._d = None  # cached d_true(t, x, u), None when stale

    # --- variable access (every write invalidates the cached ground truth) ---

    def set_input(self, i: int, value: float) -> None:
        self.u[i] = value
        self._d = None

    def set_state(self, i: int, value: float) -> None:
        self.x[i] = value
        self._d = None

    def set_time(self, t: float) -> None:
        self.t = float(t)
        self._d = None

    def set_x0(self, i: int, value: float) -> None:
        """x0[i]; before initialization the state shows it at once (the outputs read in
        initialization mode are those after it)."""
        self.x0[i] = value
        if not self.initialized:
            self.x[i] = value
        self._d = None

    def set_param(self, name: str, value: float) -> None:
        self.params[name] = float(value)
        self._d = None

    def d_true(self) -> np.ndarray:
        """d(t, x, u, params) at the current values (cached until one of them changes)."""
        if self._d is None:
            self._d = np.asarray(self.model.disturbance(self.t, self.x, self.u, self.params), dtype=float)
        return self._d

    def derivatives(self) -> np.ndarray:
        """xdot = F(t, x, u, params) at the current values."""
        return np.asarray(self.model.derivative(self.t, self.x, self.u, self.params), dtype=float)

    # --- checks ---

    def parameter_error(self) -> Optional[str]:
        """The first invalid parameter as ``invalid parameter 'X': got ..., expected ...``, or None."""
        if self.integrator not in INTEGRATORS:
            return f"invalid parameter 'integrator': got {self.integrator!r}, expected one of {', '.join(INTEGRATORS)}"
        if isinstance(self.substeps, bool) or int(self.substeps) != self.substeps or self.substeps < 1:
            return f"invalid parameter 'substeps': got {self.substeps!r}, expected an integer >= 1"
        for i, value in enumerate(self.x0):
            if not math.isfinite(value):
                return f"invalid parameter 'x0[{i + 1}]': got {float(value)!r}, expected a finite number"
        for name, value in self.params.items():
            if not math.isfinite(value):
                return f"invalid parameter '{name}': got {value!r}, expected a finite number"
            interval = self.model.ranges.get(name)
            if interval is not None and not interval.contains(value):
                return f"invalid parameter '{name}': got {value!r}, expected {name} {interval.text()}"
        return None

    def input_error(self, t: float) -> Optional[str]:
        """A message naming the first non-finite input, or None."""
        finite = np.isfinite(self.u)
        if finite.all():
            return None
        i = int(np.argmin(finite))
        return (f"input '{self.model.input_names[i]}' is {float(self.u[i])!r} at t = {t:.6g}: "
                f"expected a finite number")

    # --- time stepping ---

    def initialize(self) -> None:
        """Start from x0 (called when leaving initialization mode, after validation)."""
        self.x[:] = self.x0
        self.initialized = True
        self._d = None

    def advance(self, t: float, h: float) -> Optional[str]:
        """Integrate from t to t + h with u held; returns an error message (state unchanged) or None."""
        if not (math.isfinite(h) and h > 0.0):
            return f"invalid step at t = {t:.6g}: got h = {h!r}, expected a finite step > 0"
        model, x, u, p = self.model, self.x.copy(), self.u.copy(), self.params
        if self.integrator == "euler":
            x = model.euler_step(t, x, u, h, p)
        else:
            n = int(self.substeps)
            dt = h / n
            for k in range(n):
                x = model.rk4_step(t + k * dt, x, u, dt, p)
        if not np.all(np.isfinite(x)):
            return (f"state is not finite after the step from t = {t:.6g} with h = {h!r}: got {np.asarray(x).tolist()}, "
                    f"expected finite values (the dynamics diverged or returned nan)")
        self.x[:] = x
        self.set_time(t + h)
        return None
