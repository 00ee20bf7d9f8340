"""An FMI 3 model-exchange plant that the harness integrates itself, usable as a co-simulation component.

:class:`ModelExchangePlant` loads a model-exchange FMU (``fmpy.fmi3.FMU3Model``) and
exposes the interface of :class:`harness.fmu_instance.FmuInstance`, so
:class:`harness.master.CoSimulation` can step it as an ``integrating=True``
component: ``do_step(t, h)`` integrates the FMU's states from t to t + h with the
inputs held (zero-order hold, as a co-simulation plant FMU does), and the outputs
read afterwards are those of the state at t + h.

Solvers:

* ``"rk4"``: ``substeps`` classical RK4 steps of h / substeps per communication step,
  the same arithmetic as the plant FMUs' own ``integrator = "rk4"``.
* ``"cvode"``: SUNDIALS CVODE (BDF, dense Newton, tolerances ``rtol`` and
  ``rtol * nominal``) through fmpy's wrapper :class:`fmpy.sundials.CVodeSolver`. The
  inputs jump at every communication point, so the solver is re-initialised at t
  (``CVodeReInit``) and stopped exactly at t + h (``CVodeSetStopTime``, which fmpy's
  wrapper does not expose: bound here from its library) in every step; it never
  integrates across an input discontinuity.

Calling sequence (FMI 3 model exchange): instantiate, enter initialization mode, set
parameters, exit initialization mode, ``fmi3UpdateDiscreteStates`` until converged,
``fmi3EnterContinuousTimeMode``; per right-hand-side evaluation ``fmi3SetTime``,
``fmi3SetContinuousStates``, ``fmi3GetContinuousStateDerivatives``; at the end of each
communication step (and of every RK4 substep when the FMU declares
``needsCompletedIntegratorStep``) ``fmi3SetTime``, ``fmi3SetContinuousStates``,
``fmi3CompletedIntegratorStep`` (an event it requests is handled by an event
iteration). The inputs are written by the master (``real_port(...).set``) before
``do_step``, as for any co-simulation component.

Non-finite derivatives (from a non-finite input or diverging dynamics) stop the step
with :class:`harness.fmu_instance.FmuCallError`; the FMU's log lines in it name the
input when the FMU checked it.
"""
from __future__ import annotations

import ctypes
import math
from pathlib import Path
from typing import Mapping, Optional

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Model, fmi3Boolean, fmi3Float64

from .fmu3_instance import ORPHANED_INSTANCES, Fmu3Access, remove_extraction
from .fmu_instance import FmuCallError

#: Values of the ``solver`` argument.
SOLVERS = ("rk4", "cvode")

#: Event iterations (fmi3UpdateDiscreteStates calls) allowed before giving up.
MAX_EVENT_ITERATIONS = 100


class _HeldInputs:
    """The ``input`` fmpy's CVodeSolver expects: the inputs are held in the FMU, nothing to apply."""

    def apply(self, *args, **kwargs) -> None:
        return None


def _cvode_solver_class():
    """fmpy's CVodeSolver with a right-hand side that reports FMU failures (imported on first use)."""
    from fmpy.sundials import CVodeSolver, NV_DATA_S

    class HeldInputCVode(CVodeSolver):
        """CVodeSolver whose right-hand side returns -1 (unrecoverable) when the FMU call fails."""

        callback_error = None

        def f(self, t, y, ydot, user_data):
            try:
                self.set_time(t)
                self.set_x(NV_DATA_S(y), self.nx)
                self.get_dx(NV_DATA_S(ydot), self.nx)
            except FmuCallError as err:
                self.callback_error = err
                return -1
            return 0

    return HeldInputCVode


def _cvode_set_stop_time():
    from fmpy.sundials.libraries import sundials_cvode
    from fmpy.sundials.sundials_types import sunrealtype

    fn = sundials_cvode.CVodeSetStopTime
    fn.argtypes = [ctypes.c_void_p, sunrealtype]
    fn.restype = ctypes.c_int
    return fn


class ModelExchangePlant(Fmu3Access):
    """Integrate an FMI 3 model-exchange FMU between communication points.

    Parameters
    ----------
    path : Path
        The .fmu file (FMI 3.0 with a ModelExchange interface).
    name : str
        Instance name.
    parameters : mapping, optional
        Start values to set in initialization mode, by variable name.
    start_time, stop_time : float
    solver : {"rk4", "cvode"}
    substeps : int
        RK4 steps per communication step (``"rk4"``).
    rtol : float
        Relative tolerance of CVODE (absolute tolerance rtol * nominal of each state).
    max_steps : int
        CVODE's maximum number of internal steps per communication step.
    """

    def __init__(self, path: Path, name: str, parameters: Optional[Mapping] = None,
                 start_time: float = 0.0, stop_time: Optional[float] = None, solver: str = "rk4",
                 substeps: int = 10, rtol: float = 1e-8, max_steps: int = 10000):
        if solver not in SOLVERS:
            raise ValueError(f"solver: got {solver!r}, expected one of {', '.join(SOLVERS)}")
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps: got {substeps!r}, expected an integer >= 1")
        if not (math.isfinite(rtol) and 0.0 < rtol < 1.0):
            raise ValueError(f"rtol: got {rtol!r}, expected 0 < rtol < 1")
        if isinstance(max_steps, bool) or int(max_steps) != max_steps or max_steps < 1:
            raise ValueError(f"max_steps: got {max_steps!r}, expected an integer >= 1")
        self.solver, self.substeps, self.rtol, self.max_steps = solver, int(substeps), float(rtol), int(max_steps)
        self._cvode = None
        self._load(path, name, "modelExchange", FMU3Model, "fmi3InstantiateModelExchange")
        self._initialize_or_release(lambda: self._initialize(parameters, start_time, stop_time))

    def _initialize(self, parameters: Optional[Mapping], start_time: float, stop_time: Optional[float]) -> None:
        """Initialise, enter continuous-time mode, bind the raw functions and read the initial state."""
        self._call("fmi3EnterInitializationMode",
                   lambda: self.fmu.enterInitializationMode(startTime=start_time, stopTime=stop_time))
        for key, value in (parameters or {}).items():
            self.set_start(key, value)
        # our FMUs refuse an invalid parameter by logging it and then refusing every step (a
        # fatal status here would make libcosim abort): the logged error fails the call here
        self._call_checked("fmi3ExitInitializationMode", self.fmu.exitInitializationMode)
        self._event_iteration(start_time)
        self._call("fmi3EnterContinuousTimeMode", self.fmu.enterContinuousTimeMode)
        self.nx = int(self._call("fmi3GetNumberOfContinuousStates", self.fmu.getNumberOfContinuousStates))
        if self.nx != self.description.numberOfContinuousStates:
            raise FmuCallError(self.name, "fmi3GetNumberOfContinuousStates", "ok", None, self.log.lines,
                               detail=f" with {self.nx} states, expected {self.description.numberOfContinuousStates} "
                                      f"(the model description's derivatives)")
        c = self.fmu.component
        dll = self.fmu.dll
        self._c = c
        self._set_time_fn = dll.fmi3SetTime
        self._set_x_fn = dll.fmi3SetContinuousStates
        self._get_x_fn = dll.fmi3GetContinuousStates
        self._get_dx_fn = dll.fmi3GetContinuousStateDerivatives
        self._get_nominals_fn = dll.fmi3GetNominalsOfContinuousStates
        self._completed_fn = dll.fmi3CompletedIntegratorStep
        self._enter_event_mode = fmi3Boolean()
        self._terminate = fmi3Boolean()
        self._completed_refs = (ctypes.byref(self._enter_event_mode), ctypes.byref(self._terminate))
        n = self.nx
        self._x = np.zeros(n)     # the state at the current time (what the FMU holds between steps)
        self._xs = np.zeros(n)    # a stage state handed to the FMU
        self._dx = np.zeros(n)    # derivatives returned by the FMU
        self._x_c = (fmi3Float64 * n).from_buffer(self._x) if n else (fmi3Float64 * 0)()
        self._xs_c = (fmi3Float64 * n).from_buffer(self._xs) if n else (fmi3Float64 * 0)()
        self._dx_c = (fmi3Float64 * n).from_buffer(self._dx) if n else (fmi3Float64 * 0)()
        self._needs_completed_step = bool(self.description.modelExchange.needsCompletedIntegratorStep)
        self._t = float(start_time)
        self._check("fmi3GetContinuousStates", self._get_x_fn(c, self._x_c, n), self._t)
        self._check("fmi3SetTime", self._set_time_fn(c, self._t), self._t)
        if self.solver == "cvode":
            self._setup_cvode()

    # --- FMI plumbing ---

    def _orphan(self) -> None:
        ORPHANED_INSTANCES.append(self)
        self._instantiated = False

    def _event_iteration(self, t: float) -> None:
        """fmi3UpdateDiscreteStates until the FMU needs no further update."""
        for _ in range(MAX_EVENT_ITERATIONS):
            needs_update, terminate, _, _, _, _ = self._call("fmi3UpdateDiscreteStates",
                                                             self.fmu.updateDiscreteStates, t)
            if terminate:
                raise FmuCallError(self.name, "fmi3UpdateDiscreteStates", "ok", t, self.log.lines,
                                   detail=" and asked to terminate the simulation")
            if not needs_update:
                return
        raise FmuCallError(self.name, "fmi3UpdateDiscreteStates", "ok", t, self.log.lines,
                           detail=f" but the event iteration did not converge in {MAX_EVENT_ITERATIONS} updates")

    def _derivatives(self, t: float, x_c) -> None:
        """Set (t, x) and read the derivatives into ``self._dx``; raise if they are not finite."""
        c, n = self._c, self.nx
        status = self._set_time_fn(c, t)
        if status > 1:
            self._check("fmi3SetTime", status, t)
        status = self._set_x_fn(c, x_c, n)
        if status > 1:
            self._check("fmi3SetContinuousStates", status, t)
        status = self._get_dx_fn(c, self._dx_c, n)
        if status > 1:
            self._check("fmi3GetContinuousStateDerivatives", status, t)
        if not np.all(np.isfinite(self._dx)):
            raise FmuCallError(self.name, "fmi3GetContinuousStateDerivatives", "non-finite derivatives", t,
                               self.log.lines, detail=f" {self._dx.tolist()}, expected finite values")

    def _complete_step(self, t: float) -> None:
        """Hand the accepted state ``self._x`` at t to the FMU and report the completed step."""
        c, n = self._c, self.nx
        self._check("fmi3SetTime", self._set_time_fn(c, t), t)
        self._check("fmi3SetContinuousStates", self._set_x_fn(c, self._x_c, n), t)
        self._check("fmi3CompletedIntegratorStep", self._completed_fn(c, True, *self._completed_refs), t)
        if self._terminate.value:
            raise FmuCallError(self.name, "fmi3CompletedIntegratorStep", "ok", t, self.log.lines,
                               detail=" and asked to terminate the simulation")
        if self._enter_event_mode.value:
            self._call("fmi3EnterEventMode", self.fmu.enterEventMode, t)
            self._event_iteration(t)
            self._call("fmi3EnterContinuousTimeMode", self.fmu.enterContinuousTimeMode, t)
            self._check("fmi3GetContinuousStates", self._get_x_fn(c, self._x_c, n), t)
            if self._cvode is not None:
                self._cvode.reset(t)

    # --- solvers ---

    def _rk4(self, t: float, h: float) -> None:
        n_sub = self.substeps
        dt = h / n_sub
        xs, dx, xs_c = self._xs, self._dx, self._xs_c
        x = self._x.copy()
        for k in range(n_sub):
            tk = t + k * dt
            xs[:] = x
            self._derivatives(tk, xs_c)
            k1 = dx.copy()
            xs[:] = x + dt / 2 * k1
            self._derivatives(tk + dt / 2, xs_c)
            k2 = dx.copy()
            xs[:] = x + dt / 2 * k2
            self._derivatives(tk + dt / 2, xs_c)
            k3 = dx.copy()
            xs[:] = x + dt * k3
            self._derivatives(tk + dt, xs_c)
            k4 = dx.copy()
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            self._x[:] = x
            if self._needs_completed_step and k < n_sub - 1:
                self._complete_step(tk + dt)

    def _setup_cvode(self) -> None:
        solver_class = _cvode_solver_class()
        self._set_stop_time = _cvode_set_stop_time()
        c, n = self._c, self.nx

        def get_x(px, nx):
            np.ctypeslib.as_array(px, (nx,))[:] = self._x

        def set_x(px, nx):
            status = self._set_x_fn(c, px, nx)
            if status > 1:
                self._check("fmi3SetContinuousStates", status, self._t)

        def get_dx(pdx, nx):
            status = self._get_dx_fn(c, pdx, nx)
            if status > 1:
                self._check("fmi3GetContinuousStateDerivatives", status, self._t)
            dx = np.ctypeslib.as_array(pdx, (nx,))
            if not np.all(np.isfinite(dx)):
                raise FmuCallError(self.name, "fmi3GetContinuousStateDerivatives", "non-finite derivatives",
                                   self._t, self.log.lines, detail=f" {dx.tolist()}, expected finite values")

        def get_nominals(p, nx):
            self._check("fmi3GetNominalsOfContinuousStates", self._get_nominals_fn(c, p, nx), self._t)

        def set_time(t):
            status = self._set_time_fn(c, t)
            if status > 1:
                self._check("fmi3SetTime", status, t)

        self._cvode = solver_class(nx=n, nz=0, get_x=get_x, set_x=set_x, get_dx=get_dx, get_z=lambda *a: None,
                                   get_nominals=get_nominals, set_time=set_time, input=_HeldInputs(),
                                   startTime=self._t, relativeTolerance=self.rtol, maxNumSteps=self.max_steps)

    def _cvode_step(self, t: float, h: float) -> None:
        solver = self._cvode
        solver.reset(t)  # the inputs jumped at t: restart the multistep method there
        solver.callback_error = None
        if self._set_stop_time(solver.cvode_mem, t + h) != 0:
            raise FmuCallError(self.name, "CVodeSetStopTime", "failed", t, self.log.lines,
                               detail=f" (t + h = {t + h!r})")
        try:
            _, _, t_end = solver.step(t, t + h)
        except (RuntimeError, TypeError) as err:  # TypeError: fmpy formats a missing error_info
            if solver.callback_error is not None:
                raise solver.callback_error from None
            raise FmuCallError(self.name, "CVode", "failed", t, self.log.lines, detail=f" ({err})") from None
        if solver.callback_error is not None:
            raise solver.callback_error
        if not math.isclose(t_end, t + h, rel_tol=1e-12, abs_tol=1e-15):
            raise FmuCallError(self.name, "CVode", "stopped early", t, self.log.lines,
                               detail=f" at t = {t_end!r}, expected t + h = {t + h!r}")
        self._x[:] = np.ctypeslib.as_array(solver.px, (self.nx,))

    # --- the component interface ---

    def reset(self, *args, **kwargs) -> None:
        """Not offered: the integrator state lives in the harness; make a new instance."""
        raise NotImplementedError(f"FMU '{self.name}': a model-exchange plant is not reset, make a new instance")

    def do_step(self, t: float, h: float) -> int:
        """Integrate from t to t + h with the inputs held; the outputs are then at t + h.

        Raises
        ------
        FmuCallError
            On a failed FMI call, non-finite derivatives or a CVODE failure.
        """
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError(f"h: got {h!r}, expected a finite step > 0")
        if self.nx:
            if self.solver == "rk4":
                self._rk4(t, h)
            else:
                self._cvode_step(t, h)
        self._t = t + h
        self._complete_step(self._t)
        return 0

    @property
    def time(self) -> float:
        """Time of the current state."""
        return self._t

    @property
    def state(self) -> np.ndarray:
        """A copy of the current continuous state."""
        return self._x.copy()

    def close(self) -> None:
        """Terminate and free the instance and remove its extracted files (see :func:`remove_extraction`)."""
        self._cvode = None  # frees CVODE's memory (CVodeSolver.__del__)
        if self._instantiated and self._poisoned:
            self._orphan()
        if self._instantiated:
            try:
                self.fmu.terminate()
            except FMICallException:
                pass
            self.fmu.freeInstance()
            self._instantiated = False
        remove_extraction(self._unzipdir)
