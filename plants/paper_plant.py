"""Plant FMU of the paper's example (FMI 2 co-simulation, pythonfmu).

xdot = f_k(x) + u. Input u; outputs x and the true f_k(x), the ground truth for the
identification check (a controller must never read it). Integration over each
communication step with u held: explicit Euler in one step, as the paper does
(``integrator = "euler"``), or ``substeps`` classical RK4 steps (``"rk4"``).
Outputs after ``doStep(t, h)`` are the values at t + h.
"""
from __future__ import annotations

import math
import sys

import numpy as np
from fmi_guard import Fmi2HostSafety, FmuRefusal
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Integer, String

from plants.fmu_variables import hold_module_refs, register_vector, vector_get_real, vector_set_real
from plants.paper_system import N_INPUTS, N_STATES, f_k, f_k_values, rk4_step

INTEGRATORS = ("euler", "rk4")


class PaperPlant(Fmi2HostSafety, Fmi2Slave):
    """xdot = f_k(x) + u, f_k = (cos x1 sin x2 tanh x2 + sech^2 x1, sech^2 x1)."""

    author = "rise-cbf-fmu"
    fmi_status = {"error": Fmi2Status.error, "warning": Fmi2Status.warning, "info": Fmi2Status.ok}
    description = "Sec. V plant of Isaly et al.: xdot = f_k(x) + u, outputs x and the true f_k(x)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        hold_module_refs(vars(sys.modules[type(self).__module__]))
        self._x0 = np.zeros(N_STATES)
        self._x = np.zeros(N_STATES)
        self._u = np.zeros(N_INPUTS)
        self._f = f_k(self._x)
        self._f_of = None  # the x for which _f = f_k(x) is known (None: recompute)
        self.integrator = "euler"
        self.substeps = 10
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        register_vector(self, "x0", self, "_x0", Fmi2Causality.parameter, "initial state", N_STATES,
                        variability=Fmi2Variability.fixed)
        self.register_variable(String("integrator", description="'euler' (one explicit Euler step per communication step) or 'rk4'", **par))
        self.register_variable(Integer("substeps", description="RK4 steps per communication step (>= 1; used with 'rk4')", **par))
        register_vector(self, "u", self, "_u", Fmi2Causality.input, "input u", N_INPUTS)
        register_vector(self, "x", self, "_x", Fmi2Causality.output, "state x", N_STATES)
        register_vector(self, "f_true", self, "_f", Fmi2Causality.output, "true drift f_k(x) (ground truth)", N_STATES)

    def exit_initialization_mode(self):
        if self.integrator not in INTEGRATORS:
            self._fmi_log("error", f"invalid parameter 'integrator': got {self.integrator!r}, expected one of {INTEGRATORS}")
            raise FmuRefusal(f"integrator: got {self.integrator!r}")
        if int(self.substeps) < 1:
            self._fmi_log("error", f"invalid parameter 'substeps': got {self.substeps!r}, expected an integer >= 1")
            raise FmuRefusal(f"substeps: got {self.substeps!r}")
        if not np.all(np.isfinite(self._x0)):
            self._fmi_log("error", f"invalid parameter 'x0': got {self._x0.tolist()}, expected finite values")
            raise FmuRefusal("x0 not finite")
        self._x[:] = self._x0
        self._f = f_k(self._x)
        self._f_of = self._x

    # one Python call per fmi2GetReal / fmi2SetReal, not one getter per variable
    get_real = vector_get_real
    set_real = vector_set_real

    def do_step(self, current_time: float, step_size: float) -> bool:
        if not all(map(math.isfinite, self._u.tolist())):
            i = int(np.argmin(np.isfinite(self._u)))
            self._fmi_log("error", f"input 'u[{i + 1}]' is {float(self._u[i])!r} at t = {current_time:.6g}: expected a finite number")
            return False
        if self.integrator == "euler":
            # euler_step(x, u, h) = x + h (f_k(x) + u), element by element; f_k(x) is the
            # f_true output computed at the end of the previous step (or at initialization)
            # for this same x
            f = self._f if self._f_of is self._x else f_k(self._x)
            (x1, x2), (f1, f2), (u1, u2) = self._x.tolist(), f.tolist(), self._u.tolist()
            x1, x2 = x1 + step_size * (f1 + u1), x2 + step_size * (f2 + u2)
            self._x = np.array([x1, x2])
            self._f = np.array(f_k_values(x1, x2))
        else:
            n = int(self.substeps)
            h = step_size / n
            for _ in range(n):
                self._x = rk4_step(self._x, self._u, h)
            self._f = f_k(self._x)
        self._f_of = self._x
        return True


hold_module_refs(globals())  # before the first instantiation (pythonfmu 0.7 refcount bug)
