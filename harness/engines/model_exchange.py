"""A model-exchange plant that the harness integrates itself, usable as a co-simulation
component: one implementation for FMI 2 and FMI 3.

:class:`ModelExchangeEngine` loads a model-exchange FMU and exposes the interface of
:class:`rise_cbf.harness.fmi.fmi2_instance.FmuInstance` (``name``, ``variable``, ``set_start``,
``get_value``, ``do_step``, ``real_port``, ``integer_port``, ``log``, ``close``), so
:class:`rise_cbf.harness.engines.master.CoSimulation` can step it as an ``integrating=True``
component: ``do_step(t, h)`` integrates the FMU's states from t to t + h with the inputs
held (zero-order hold, as a co-simulation plant FMU does), and the outputs read afterwards
are those of the state at t + h. The inputs are written by the master
(``real_port(...).set``) before ``do_step``, as for any co-simulation component.

The FMI version's adapter (:class:`rise_cbf.harness.engines.model_exchange2.ModelExchangePlant2`,
:class:`rise_cbf.harness.engines.model_exchange3.ModelExchangePlant`) adds the instance adapter
(:class:`rise_cbf.harness.fmi.fmi2_instance.Fmu2Access` / :class:`rise_cbf.harness.fmi.fmi3_instance.Fmu3Access`:
loading, logger, start values, ports, freeing), the names of its C functions
(:class:`ModelExchangeCalls`) and how the number of states is known (``_count_states``).

Solvers (:class:`rise_cbf.harness.engines.integration.HarnessIntegrator`):

* ``"rk4"``: ``substeps`` classical RK4 steps of h / substeps per communication step,
  the same arithmetic as the plant FMUs' own ``integrator = "rk4"``.
* ``"cvode"``: SUNDIALS CVODE (BDF, dense Newton, tolerances ``rtol`` and
  ``rtol * nominal``) through fmpy's wrapper :class:`fmpy.sundials.CVodeSolver`. The
  inputs jump at every communication point, so the solver is re-initialised at t
  (``CVodeReInit``) and stopped exactly at t + h (``CVodeSetStopTime``) in every step;
  it never integrates across an input discontinuity.

Calling sequence (FMI 2 / FMI 3 model exchange): instantiate, ``fmi2SetupExperiment`` and
``fmi2EnterInitializationMode`` / ``fmi3EnterInitializationMode``, set parameters and start
values, exit initialization mode, the event iteration (``fmi2NewDiscreteStates`` /
``fmi3UpdateDiscreteStates`` until no further update is needed), enter continuous-time
mode; per right-hand-side evaluation ``SetTime``, ``SetContinuousStates``,
``fmi2GetDerivatives`` / ``fmi3GetContinuousStateDerivatives``; at the end of each
communication step (and of every RK4 substep when the FMU needs it: FMI 2 unless
``completedIntegratorStepNotNeeded="true"``, FMI 3 with ``needsCompletedIntegratorStep``)
``SetTime``, ``SetContinuousStates``, ``CompletedIntegratorStep``.

Events, the same in both versions:

* step events (``CompletedIntegratorStep`` asks for event mode): handled at once, at the
  end of the RK4 substep or communication step that completed;
* time events (``nextEventTime`` from an event iteration): the communication step is
  split there (each part integrated with ``substeps`` RK4 steps, or CVODE stopped
  there) and the event handled at that time;
* state events (the FMU's event indicators, ``GetEventIndicators``): checked at the end of
  every communication step; a sign change is handled as an event at t + h. It is *not*
  located inside the step: the error is at most one step h, fine for the harness's small
  fixed steps.

Every event is an ``EnterEventMode``, event iteration, ``EnterContinuousTimeMode``, after
which the states and the event indicators are read again (``GetContinuousStates``); the
FMU may have changed them. An FMU that asks to terminate stops the step with
:class:`rise_cbf.harness.fmi.errors.FmuCallError`.

Non-finite derivatives (from a non-finite input or diverging dynamics) stop the step
with :class:`rise_cbf.harness.fmi.errors.FmuCallError` naming the derivative call; the FMU's log
lines in it name the input when the FMU checked it.
"""
from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Optional

import numpy as np

from rise_cbf.harness.engines.integration import MAX_EVENT_ITERATIONS, HarnessIntegrator, HeldInputs, cvode_set_stop_time, \
    cvode_solver_class
from rise_cbf.harness.fmi.arrays import count_elements
from rise_cbf.harness.fmi.errors import FmuCallError


@dataclass(frozen=True)
class ModelExchangeCalls:
    """One FMI version's model-exchange C functions, by role, and its C Boolean type.

    The raw functions are bound once (fresh ctypes function objects with these argument
    types; fmpy's own stay untouched) and called per right-hand-side evaluation.
    """

    set_time: str
    set_states: str
    get_states: str
    get_derivatives: str
    get_nominals: str
    get_event_indicators: str
    completed_integrator_step: str
    enter_event_mode: str
    enter_continuous_time_mode: str
    #: The event iteration's C function (named in errors) and fmpy's method for it, which
    #: returns (update needed, terminate, nominals changed, values changed,
    #: next event time defined, next event time) in both versions.
    discrete_states: str
    fmpy_discrete_states: str
    #: ctypes type of the C Boolean (fmi2Boolean is an int, fmi3Boolean a bool).
    boolean: type

    @classmethod
    def of_version(cls, prefix: str, get_derivatives: str, discrete_states: str, fmpy_discrete_states: str,
                   boolean: type) -> "ModelExchangeCalls":
        """The calls of the version whose C functions start with ``prefix`` ('fmi2' / 'fmi3'):
        the names the versions share, and the ones given (without the prefix)."""
        shared = ("SetTime", "SetContinuousStates", "GetContinuousStates", "GetNominalsOfContinuousStates",
                  "GetEventIndicators", "CompletedIntegratorStep", "EnterEventMode", "EnterContinuousTimeMode")
        names = dict(zip(("set_time", "set_states", "get_states", "get_nominals", "get_event_indicators",
                          "completed_integrator_step", "enter_event_mode", "enter_continuous_time_mode"),
                         (prefix + name for name in shared)))
        return cls(**names, get_derivatives=prefix + get_derivatives, discrete_states=prefix + discrete_states,
                   fmpy_discrete_states=fmpy_discrete_states, boolean=boolean)

    def argument_types(self) -> dict:
        """The argument types of each raw function, by its C name."""
        real_array = ctypes.POINTER(ctypes.c_double)
        array = [ctypes.c_void_p, real_array, ctypes.c_size_t]
        flag = ctypes.POINTER(self.boolean)
        return {self.set_time: [ctypes.c_void_p, ctypes.c_double], self.set_states: array,
                self.get_states: array, self.get_derivatives: array, self.get_nominals: array,
                self.get_event_indicators: array,
                self.completed_integrator_step: [ctypes.c_void_p, self.boolean, flag, flag]}


class ModelExchangeEngine(HarnessIntegrator):
    """Integrate a model-exchange FMU between communication points (see the module docstring).

    A version's adapter mixes it with its instance adapter (``Fmu2Access`` / ``Fmu3Access``)
    and sets ``CALLS`` (:class:`ModelExchangeCalls`) and ``_count_states()``.

    Parameters
    ----------
    path : Path
        The .fmu file (with a ModelExchange interface, of the adapter's FMI version).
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

    Attributes
    ----------
    nx, nz : int
        Numbers of continuous states and of event indicators.
    events : int
        Events handled after initialization (step, time and state events).
    """

    CALLS: ModelExchangeCalls

    def __init__(self, path: Path, name: str, parameters: Optional[Mapping] = None,
                 start_time: float = 0.0, stop_time: Optional[float] = None, solver: str = "rk4",
                 substeps: int = 10, rtol: float = 1e-8, max_steps: int = 10000):
        self._configure_solver(solver, substeps, rtol, max_steps)
        self._open(path, name, "modelExchange", parameters, start_time, stop_time)

    def _initialize(self, start_time: float, stop_time: Optional[float], parameters: Optional[Mapping]) -> None:
        """Initialise, run the event iteration, enter continuous-time mode, bind the raw calls, read x(t0)."""
        super()._initialize(start_time, stop_time, parameters)
        calls = self.CALLS
        self._next_event_time = None
        self._event_iteration(start_time)
        self._call(calls.enter_continuous_time_mode, self.fmu.enterContinuousTimeMode, start_time)
        self.nx = self._count_states()
        self.nz = (count_elements(self.description, self.description.eventIndicators, self.structural)
                   if self.description.eventIndicators else int(self.description.numberOfEventIndicators or 0))
        dll = self.fmu.dll
        raw = {}
        for function, argtypes in calls.argument_types().items():
            fn = dll[function]  # a fresh function object: our argument types, fmpy's untouched
            fn.argtypes, fn.restype = argtypes, ctypes.c_int
            raw[function] = fn
        self._c = ctypes.c_void_p(self.fmu.component)
        self._set_time_fn = raw[calls.set_time]
        self._set_x_fn = raw[calls.set_states]
        self._get_x_fn = raw[calls.get_states]
        self._get_dx_fn = raw[calls.get_derivatives]
        self._get_nominals_fn = raw[calls.get_nominals]
        self._get_z_fn = raw[calls.get_event_indicators]
        self._completed_fn = raw[calls.completed_integrator_step]
        self._enter_event_mode = calls.boolean()
        self._terminate = calls.boolean()
        self._completed_refs = (ctypes.byref(self._enter_event_mode), ctypes.byref(self._terminate))
        n = self.nx
        self._x = np.zeros(n)     # the state at the current time (what the FMU holds between steps)
        self._xs = np.zeros(n)    # a stage state handed to the FMU
        self._dx = np.zeros(n)    # derivatives returned by the FMU
        self._x_c = _c_view(self._x)
        self._xs_c = _c_view(self._xs)
        self._dx_c = _c_view(self._dx)
        self._z = np.zeros(self.nz)
        self._z_c = _c_view(self._z)
        # fmpy reads FMI 2's completedIntegratorStepNotNeeded (default false) into FMI 3's name
        self._needs_completed_step = bool(self.description.modelExchange.needsCompletedIntegratorStep)
        self._t = float(start_time)
        if n:
            self.check_status(calls.get_states, self._get_x_fn(self._c, self._x_c, n), self._t)
        self.check_status(calls.set_time, self._set_time_fn(self._c, self._t), self._t)
        self._read_indicators(self._t)
        self.events = 0
        if self.solver == "cvode" and n:
            self._setup_cvode()

    def _release_failed(self) -> None:
        self._cvode = None  # frees CVODE's memory (CVodeSolver.__del__)
        super()._release_failed()

    # --- FMI plumbing ---

    def _event_iteration(self, t: float) -> None:
        """The event iteration until the FMU needs no further update; keeps the next time event."""
        calls = self.CALLS
        iterate = getattr(self.fmu, calls.fmpy_discrete_states)
        for _ in range(MAX_EVENT_ITERATIONS):
            needed, terminate, _, _, time_defined, next_time = self._call(calls.discrete_states, iterate, t)
            if terminate:
                raise FmuCallError(self.name, calls.discrete_states, "ok", t, self.log.lines,
                                   detail=" and asked to terminate the simulation")
            if not needed:
                self._next_event_time = float(next_time) if time_defined else None
                return
        raise FmuCallError(self.name, calls.discrete_states, "ok", t, self.log.lines,
                           detail=f" but the event iteration did not converge in {MAX_EVENT_ITERATIONS} calls")

    def _handle_event(self, t: float) -> None:
        """Event mode at t: the event iteration, back to continuous time, the states read again."""
        calls = self.CALLS
        self._call(calls.enter_event_mode, self.fmu.enterEventMode, t)
        self._event_iteration(t)
        self._call(calls.enter_continuous_time_mode, self.fmu.enterContinuousTimeMode, t)
        if self.nx:
            self.check_status(calls.get_states, self._get_x_fn(self._c, self._x_c, self.nx), t)
        self._read_indicators(t)
        self.events += 1

    def _read_indicators(self, t: float) -> None:
        if self.nz:  # never called without indicators (CasADi's FMI 3 wrapper answers fatal then)
            self.check_status(self.CALLS.get_event_indicators, self._get_z_fn(self._c, self._z_c, self.nz), t)

    def _state_event(self, t: float) -> bool:
        """Whether an event indicator changed sign since the last reading (it is then read anew)."""
        if not self.nz:
            return False
        before = self._z.copy()
        self._read_indicators(t)
        return bool(np.any((before > 0) != (self._z > 0)))

    def _check_derivatives(self, dx: np.ndarray, t: float) -> None:
        if not np.all(np.isfinite(dx)):
            raise FmuCallError(self.name, self.CALLS.get_derivatives, "non-finite derivatives", t,
                               self.log.lines, detail=f" {dx.tolist()}, expected finite values")

    def _derivatives(self, t: float, x_c) -> None:
        """Set (t, x) and read the derivatives into ``self._dx``; raise if they are not finite."""
        c, n, calls = self._c, self.nx, self.CALLS
        status = self._set_time_fn(c, t)
        if status > 1:
            self.check_status(calls.set_time, status, t)
        status = self._set_x_fn(c, x_c, n)
        if status > 1:
            self.check_status(calls.set_states, status, t)
        status = self._get_dx_fn(c, self._dx_c, n)
        if status > 1:
            self.check_status(calls.get_derivatives, status, t)
        self._check_derivatives(self._dx, t)

    def _complete_step(self, t: float) -> None:
        """Hand the accepted state ``self._x`` at t to the FMU, report the completed step and
        handle the step event it asks for."""
        c, n, calls = self._c, self.nx, self.CALLS
        self.check_status(calls.set_time, self._set_time_fn(c, t), t)
        if n:
            self.check_status(calls.set_states, self._set_x_fn(c, self._x_c, n), t)
        self.check_status(calls.completed_integrator_step, self._completed_fn(c, 1, *self._completed_refs), t)
        if self._terminate.value:
            raise FmuCallError(self.name, calls.completed_integrator_step, "ok", t, self.log.lines,
                               detail=" and asked to terminate the simulation")
        if self._enter_event_mode.value:
            self._handle_event(t)

    # --- solvers ---

    def _setup_cvode(self) -> None:
        solver_class = cvode_solver_class()
        self._set_stop_time = cvode_set_stop_time()
        c, calls = self._c, self.CALLS

        def get_x(px, nx):
            np.ctypeslib.as_array(px, (nx,))[:] = self._x

        def set_x(px, nx):
            status = self._set_x_fn(c, px, nx)
            if status > 1:
                self.check_status(calls.set_states, status, self._t)

        def get_dx(pdx, nx):
            status = self._get_dx_fn(c, pdx, nx)
            if status > 1:
                self.check_status(calls.get_derivatives, status, self._t)
            self._check_derivatives(np.ctypeslib.as_array(pdx, (nx,)), self._t)

        def get_nominals(p, nx):
            self.check_status(calls.get_nominals, self._get_nominals_fn(c, p, nx), self._t)

        def set_time(t):
            status = self._set_time_fn(c, t)
            if status > 1:
                self.check_status(calls.set_time, status, t)

        self._cvode = solver_class(nx=self.nx, nz=0, get_x=get_x, set_x=set_x, get_dx=get_dx,
                                   get_z=lambda *a: None, get_nominals=get_nominals, set_time=set_time,
                                   input=HeldInputs(), startTime=self._t, relativeTolerance=self.rtol,
                                   maxNumSteps=self.max_steps)

    # --- the component interface ---

    def do_step(self, t: float, h: float) -> int:
        """Integrate from t to t + h with the inputs held; the outputs are then at t + h.

        A time event inside (t, t + h) splits the step there; a time event at t + h, a
        state event (an event indicator that changed sign over the step) and a step event
        are handled at the end (see the module docstring).

        Raises
        ------
        FmuCallError
            On a failed FMI call, non-finite derivatives, an FMU that asks to terminate or
            a CVODE failure.
        """
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError(f"h: got {h!r}, expected a finite step > 0")
        t_end = t + h
        t0 = t
        # time events strictly inside the step: integrate up to each, handle it, go on
        while self._next_event_time is not None and t0 < self._next_event_time < t_end:
            te = self._next_event_time
            self._integrate(t0, te - t0)
            self._t = te
            self._complete_step(te)
            self._handle_event(te)
            t0 = te
        self._integrate(t0, t_end - t0)
        self._t = t_end
        self._complete_step(t_end)
        time_event = self._next_event_time is not None and self._next_event_time <= t_end
        if self._state_event(t_end) or time_event:
            self._handle_event(t_end)
        return 0

    def close(self) -> None:
        """Terminate and free the instance and remove its extracted files."""
        self._cvode = None  # frees CVODE's memory (CVodeSolver.__del__)
        super().close()


def _c_view(values: np.ndarray):
    """A ctypes double array sharing ``values``' memory (an empty one for no values)."""
    n = len(values)
    return (ctypes.c_double * n).from_buffer(values) if n else (ctypes.c_double * 0)()
