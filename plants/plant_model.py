"""The interface every plant model of the library implements (pure numpy, no FMI).

A plant is ``xdot = F(t, x, u, params)``; of that, the controller knows only
``f(t, x) + g(t, x) u`` (its system description) and the rest,
``d(t, x) = F - f - g u``, is what the observer must identify. The plant reports the
ground truth ``d_true(t, x)`` as an output so the harness can check identification;
a controller must never read it.

Every callback follows one signature, python-control's ``(t, x, u, params)``.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np

from rise_cbf.fmi_units import check_annotations
from rise_cbf.plants.numeric_perturbation import perturbed


@dataclass
class PlantModel:
    """A plant: its true dynamics, the unknown part's ground truth, and its names.

    Attributes
    ----------
    name : str
        Identifier (also the FMU model name): letters, digits, underscores.
    n, m : int
        State and input dimensions.
    dynamics : callable
        ``dynamics(t, x, u, params) -> (n,)``, the true xdot.
    disturbance : callable
        ``disturbance(t, x, u, params) -> (n,)``, the true d = xdot - f - g u seen by
        the controller's description (ground truth for the identification check).
    x0 : sequence of float
        Default initial state.
    params : dict
        Default parameter values (floats), exposed as FMU parameters.
    state_names, input_names : sequence of str, optional
        Default ``x[1]``.., ``u[1]``..
    description : str
    units : dict, optional
        ``{state, input or parameter name: unit}`` in FMI's syntax (``"m/s2"``, ``"N.m"``;
        see :mod:`fmi_units`); names left out have no unit (dimensionless or
        unknown). The FMUs carry them, and the derived units of ``x0[i]`` (the state's)
        and ``d_true[i]`` (the state's per second), in their model descriptions.
    ranges : dict, optional
        ``{parameter name: range}``, a :class:`~rise_cbf.fmi_units.Interval` or its
        text (``"> 0"``, ``">= 0 and <= 1"``): the FMUs refuse a value outside it when
        initialization ends and state it in their model descriptions.
    """

    name: str
    n: int
    m: int
    dynamics: Callable
    disturbance: Callable
    x0: Sequence[float]
    params: dict = field(default_factory=dict)
    state_names: Optional[Sequence[str]] = None
    input_names: Optional[Sequence[str]] = None
    description: str = ""
    units: dict = field(default_factory=dict)
    ranges: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.name.isidentifier():
            raise ValueError(f"name: got {self.name!r}, expected a Python identifier")
        if self.n < 1 or self.m < 1:
            raise ValueError(f"n, m: got {self.n}, {self.m}, expected >= 1")
        self.x0 = np.asarray(self.x0, dtype=float)
        if self.x0.shape != (self.n,) or not np.all(np.isfinite(self.x0)):
            raise ValueError(f"x0: got {self.x0!r}, expected {self.n} finite values")
        self.state_names = list(self.state_names or [f"x[{i + 1}]" for i in range(self.n)])
        self.input_names = list(self.input_names or [f"u[{i + 1}]" for i in range(self.m)])
        if len(self.state_names) != self.n or len(self.input_names) != self.m:
            raise ValueError(f"state_names, input_names: got {len(self.state_names)}, {len(self.input_names)} names, "
                             f"expected {self.n}, {self.m}")
        names = set(self.state_names) | set(self.input_names) | set(self.params)
        self.units, self.ranges = check_annotations(self.units, self.ranges, names, dict(self.params),
                                                    f"PlantModel {self.name!r}")

    def derivative(self, t: float, x: np.ndarray, u: np.ndarray, params: dict) -> np.ndarray:
        """The xdot that the plant integrates: ``dynamics(t, x, u, params)``, moved by the
        test-only hook of :mod:`rise_cbf.plants.numeric_perturbation` when it is set."""
        return perturbed(self.dynamics(t, x, u, params))

    def rk4_step(self, t: float, x: np.ndarray, u: np.ndarray, h: float, params: dict) -> np.ndarray:
        """One classical RK4 step with u held."""
        f = self.derivative
        k1 = f(t, x, u, params)
        k2 = f(t + h / 2, x + h / 2 * k1, u, params)
        k3 = f(t + h / 2, x + h / 2 * k2, u, params)
        k4 = f(t + h, x + h * k3, u, params)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def euler_step(self, t: float, x: np.ndarray, u: np.ndarray, h: float, params: dict) -> np.ndarray:
        """One explicit Euler step with u held."""
        return x + h * self.derivative(t, x, u, params)


def resolve_model(model_ref: str) -> PlantModel:
    """Import the :class:`PlantModel` named by ``"module.path:ATTRIBUTE"``.

    Parameters
    ----------
    model_ref : str

    Returns
    -------
    PlantModel

    Raises
    ------
    ValueError
        If the reference is malformed or names no attribute.
    TypeError
        If the attribute is not a PlantModel.
    """
    module_name, sep, attribute = str(model_ref).partition(":")
    if not sep or not module_name or not attribute.isidentifier():
        raise ValueError(f"model_ref: got {model_ref!r}, expected 'module.path:ATTRIBUTE'")
    module = importlib.import_module(module_name)
    try:
        model = getattr(module, attribute)
    except AttributeError:
        raise ValueError(f"model_ref: got {model_ref!r}, expected an attribute {attribute!r} "
                         f"in module {module_name!r}") from None
    if not isinstance(model, PlantModel):
        raise TypeError(f"model_ref {model_ref!r}: got a {type(model).__name__}, expected a PlantModel")
    return model
