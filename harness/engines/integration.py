"""What the harness's model-exchange integration needs beyond FMI: the solver settings,
the RK4 substeps and the CVODE plumbing (used by :class:`rise_cbf.harness.engines.model_exchange.ModelExchangeEngine`).

A class using :class:`HarnessIntegrator` provides ``_derivatives(t, x_c)`` (set t and the
stage state, read the derivatives into ``_dx``), ``_complete_step(t)`` (hand the accepted
state ``_x`` to the FMU, handle an event it asks for, which may change ``_x``), the arrays
``_x``, ``_xs`` (stage state, viewed by ``_xs_c``), ``_dx``, and
``_needs_completed_step``.
"""
from __future__ import annotations

import ctypes
import math

import numpy as np

from rise_cbf.harness.fmi.errors import FmuCallError

#: Values of the ``solver`` argument.
SOLVERS = ("rk4", "cvode")

#: Event iterations (fmi2NewDiscreteStates / fmi3UpdateDiscreteStates calls) allowed before giving up.
MAX_EVENT_ITERATIONS = 100


class HeldInputs:
    """The ``input`` fmpy's CVodeSolver expects: the inputs are held in the FMU, nothing to apply."""

    def apply(self, *args, **kwargs) -> None:
        return None


def _sundials():
    """fmpy's SUNDIALS wrapper (:mod:`fmpy.sundials`), loaded on first use: fmpy ships the
    SUNDIALS binaries for x86_64 Linux and Windows and for macOS only, and loading them
    elsewhere (aarch64 Linux) fails, which must not take RK4 integration with it."""
    import fmpy.sundials  # platform-dependent binaries, see above

    return fmpy.sundials


def cvode_solver_class():
    """fmpy's CVodeSolver with a right-hand side that reports FMU failures (loaded on first use)."""
    cvode = _sundials()

    class HeldInputCVode(cvode.CVodeSolver):
        """CVodeSolver whose right-hand side returns -1 (unrecoverable) when the FMU call fails."""

        callback_error = None

        def f(self, t, y, ydot, user_data):
            try:
                self.set_time(t)
                self.set_x(cvode.NV_DATA_S(y), self.nx)
                self.get_dx(cvode.NV_DATA_S(ydot), self.nx)
            except FmuCallError as err:
                self.callback_error = err
                return -1
            return 0

    return HeldInputCVode


def cvode_set_stop_time():
    """CVODE's CVodeSetStopTime (fmpy's wrapper does not expose it), bound from its library."""
    cvode = _sundials()
    fn = cvode.libraries.sundials_cvode.CVodeSetStopTime
    fn.argtypes = [ctypes.c_void_p, cvode.sunrealtype]
    fn.restype = ctypes.c_int
    return fn


class HarnessIntegrator:
    """Solver settings, RK4, CVODE steps and the read-only part of the component interface
    of a model-exchange plant the harness integrates."""

    def _configure_solver(self, solver: str, substeps: int, rtol: float, max_steps: int) -> None:
        """Check and keep the settings (ValueError naming a bad one)."""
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

    def _rk4(self, t: float, h: float) -> None:
        """``substeps`` classical RK4 steps from t to t + h, the inputs held (the plant FMUs'
        own ``integrator = "rk4"`` arithmetic)."""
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
                x = self._x.copy()  # an event may have changed the states

    def _cvode_step(self, t: float, h: float) -> None:
        solver = self._cvode
        solver.reset(t)  # the inputs jumped at t (or an event happened): restart the multistep method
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

    def _integrate(self, t: float, h: float) -> None:
        """From t to t + h with the chosen solver (nothing to do without states)."""
        if self.nx:
            if self.solver == "rk4":
                self._rk4(t, h)
            else:
                self._cvode_step(t, h)

    # --- the component interface ---

    def reset(self, *args, **kwargs) -> None:
        """Not offered: the integrator state lives in the harness; make a new instance."""
        raise NotImplementedError(f"FMU '{self.name}': a model-exchange plant is not reset, make a new instance")

    @property
    def time(self) -> float:
        """Time of the current state."""
        return self._t

    @property
    def state(self) -> np.ndarray:
        """A copy of the current continuous state."""
        return self._x.copy()
