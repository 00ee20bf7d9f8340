"""A generic FMI 2 co-simulation plant FMU (pythonfmu) driven by a :class:`~plants.plant_model.PlantModel`.

A concrete FMU is a two-line subclass that names its model::

    class PaperPlant(PlantSlave2):
        model_ref = "plants.paper_model:PAPER_PLANT"

(``harness.build_plants`` writes such scripts and builds them). The model is
resolved with importlib when the slave is instantiated, so the FMU carries the
model's package as project files.

Variables (``n`` states, ``m`` inputs, names from the model):

* inputs ``model.input_names`` (Real, start 0);
* outputs the states ``model.state_names`` and the ground truth ``d_true[1..n]``
  (every output ``initial = exact``, so that ``fmpy validate`` is satisfied);
* parameters ``x0[1..n]`` (start ``model.x0``), one Real per entry of
  ``model.params`` (start = its default), String ``integrator`` (``'euler'``: one
  explicit Euler step per communication step; ``'rk4'``: ``substeps`` classical RK4
  steps) and Integer ``substeps`` (default 10).

Outputs after ``doStep(t, h)`` are the values at t + h; the inputs are held over the
step (zero-order hold). A bad parameter (not finite, or outside its range in
``model.ranges``) fails ``fmi2ExitInitializationMode`` with an
error-status log message ``invalid parameter 'X': got ..., expected ...``; a
non-finite input fails ``fmi2DoStep`` (pythonfmu reports fmi2Discard) with an
error-status log message naming the input, and the outputs keep their last values.

The FMI-independent part (:class:`PlantCore`; :func:`plants.plant_model.resolve_model`) is shared with
the FMI 3 slave of :mod:`plants.plant_fmu3`.
"""
from __future__ import annotations

import math
import sys
from typing import ClassVar, Optional

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Integer, Real, String

from plants.fmu_variables import hold_module_refs
from plants.plant_model import PlantModel, resolve_model  # noqa: F401  (re-exported)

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
        ``{variable name: unit}`` and ``{variable name: fmi_units.Interval}``.
    """
    from fmi_units import Interval, per_second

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
        return np.asarray(self.model.dynamics(self.t, self.x, self.u, self.params), dtype=float)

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


class PlantSlave2(Fmi2Slave):
    """FMI 2 co-simulation slave of the :class:`PlantModel` named by ``model_ref``.

    Subclasses set ``model_ref = "module.path:ATTRIBUTE"``; everything else comes from
    the model (see the module docstring for the variables). The subclass's module must
    call :func:`plants.fmu_variables.hold_module_refs` on its ``globals()`` at import
    (pythonfmu 0.7's loader drops references to the slave module's globals on every
    instantiation; each instance holds them again for the next one).
    """

    #: ``"module.path:ATTRIBUTE"`` of the PlantModel; set by each concrete FMU class.
    model_ref: ClassVar[str] = ""
    author = "rise-cbf-fmu"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        module = sys.modules.get(type(self).__module__)
        if module is not None:
            hold_module_refs(vars(module))
        model = resolve_model(self.model_ref)
        self.model = model
        self.core = core = PlantCore(model)
        self.description = model.description or f"plant {model.name}"
        inp = dict(causality=Fmi2Causality.input, variability=Fmi2Variability.continuous)
        out = dict(causality=Fmi2Causality.output, variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact)
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        for i, name in enumerate(model.input_names):
            self.register_variable(Real(name, description=f"input {i + 1} (held over each step)", start=0.0,
                                        getter=lambda i=i: float(core.u[i]),
                                        setter=lambda v, i=i: core.set_input(i, v), **inp))
        for i, name in enumerate(model.state_names):
            self.register_variable(Real(name, description=f"state {i + 1}",
                                        getter=lambda i=i: float(core.x[i]), **out))
        for i in range(model.n):
            self.register_variable(Real(f"d_true[{i + 1}]", description=GROUND_TRUTH_DESCRIPTION,
                                        getter=lambda i=i: float(core.d_true()[i]), **out))
        for i in range(model.n):
            self.register_variable(Real(f"x0[{i + 1}]", description=f"initial state, component {i + 1}",
                                        start=float(core.x0[i]), getter=lambda i=i: float(core.x0[i]),
                                        setter=lambda v, i=i: core.x0.__setitem__(i, v), **par))
        for name in model.params:
            self.register_variable(Real(name, description=f"model parameter {name}", start=core.params[name],
                                        getter=lambda name=name: core.params[name],
                                        setter=lambda v, name=name: core.set_param(name, v), **par))
        self.register_variable(String("integrator", start=core.integrator,
                                      description="'euler' (one explicit Euler step per communication step) or 'rk4'",
                                      getter=lambda: core.integrator,
                                      setter=lambda v: setattr(core, "integrator", str(v)), **par))
        self.register_variable(Integer("substeps", start=core.substeps,
                                       description="RK4 steps per communication step (integer >= 1; used with 'rk4')",
                                       getter=lambda: core.substeps,
                                       setter=lambda v: setattr(core, "substeps", int(v)), **par))

    def setup_experiment(self, start_time: float, stop_time: Optional[float] = None,
                         tolerance: Optional[float] = None) -> None:
        self.core.set_time(start_time)

    def exit_initialization_mode(self) -> None:
        error = self.core.parameter_error()
        if error is not None:
            self.log(error, Fmi2Status.error)
            raise ValueError(error)
        self.core.initialize()

    def do_step(self, current_time: float, step_size: float) -> bool:
        core = self.core
        error = core.input_error(current_time)
        if error is None:
            error = core.advance(current_time, step_size)
        if error is not None:
            self.log(error, Fmi2Status.error)
            return False
        return True
