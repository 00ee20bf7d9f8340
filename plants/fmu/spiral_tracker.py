"""Nominal tracker FMU (FMI 2 co-simulation, pythonfmu) of the paper's example.

kappa_nom(t, x) = xd_dot(t) - f_k(x) - K (x - xd(t)),  xd(t) = min(0.1 t, 5) (sin t, -cos t),
K = gain * I (default 5 / s; the paper does not give K). It uses the true f_k, as the
paper's nominal law does. Like the controller it is a sampled component: at
``doStep(t, h)`` it reads x(t) and outputs u_nom(t), held over [t, t + h). At the end of
initialization its outputs are u_nom(t0) and xd(t0) from the x set then (what the first
``doStep`` outputs from the same x), and in initialization mode they follow every set of x
(a host that propagates initial values through its connections, as libcosim does, reads
them there).
"""
from __future__ import annotations

import math
import sys

import numpy as np
from rise_cbf.fmi_guard import Fmi2HostSafety, FmuRefusal
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Real

from rise_cbf.plants.fmu.variables import hold_module_refs, register_vector, vector_get_real, vector_set_real
from rise_cbf.plants.models.paper_example import N_INPUTS, N_STATES, TRACKER_GAIN, nominal_and_desired


class SpiralTracker(Fmi2HostSafety, Fmi2Slave):
    """Tracks the desired spiral of Sec. V with the true dynamics f_k."""

    author = "rise-cbf-fmu"
    fmi_status = {"error": Fmi2Status.error, "warning": Fmi2Status.warning, "info": Fmi2Status.ok}
    description = "Nominal spiral tracker of Sec. V: u_nom = xd_dot - f_k(x) - K (x - xd)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        hold_module_refs(vars(sys.modules[type(self).__module__]))
        self.gain = TRACKER_GAIN
        self._start_time = 0.0
        self._initializing = False
        self._x = np.zeros(N_STATES)
        self._u_nom = np.zeros(N_INPUTS)
        self._xd = np.zeros(N_STATES)
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    description="tracking gain K = gain * I, 1/s, > 0"))
        register_vector(self, "x", self, "_x", Fmi2Causality.input, "measured state", N_STATES)
        register_vector(self, "u_nom", self, "_u_nom", Fmi2Causality.output, "nominal input", N_INPUTS)
        register_vector(self, "xd", self, "_xd", Fmi2Causality.output, "desired state xd(t)", N_STATES)

    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        self._start_time = float(start_time)

    def enter_initialization_mode(self):
        self._initializing = True

    def exit_initialization_mode(self):
        self._initializing = False
        if not (np.isfinite(self.gain) and self.gain > 0.0):
            self._fmi_log("error", f"invalid parameter 'gain': got {self.gain!r}, expected gain > 0")
            raise FmuRefusal(f"gain: got {self.gain!r}")
        self._sample_start()

    def _sample_start(self) -> None:
        """The outputs at the start time: u_nom(t0) and xd(t0) from the x set now (what
        doStep(t0, h) outputs); a non-finite x or gain leaves them as they are."""
        if all(map(math.isfinite, self._x.tolist())) and math.isfinite(self.gain) and self.gain > 0.0:
            self._u_nom, self._xd = nominal_and_desired(self._start_time, self._x, self.gain)

    def set_real(self, vrs, values):
        vector_set_real(self, vrs, values)
        if self._initializing:  # in initialization mode the outputs follow the inputs (initial unknowns)
            self._sample_start()

    # one Python call per fmi2GetReal / fmi2SetReal, not one getter per variable
    get_real = vector_get_real

    def do_step(self, current_time: float, step_size: float) -> bool:
        if not all(map(math.isfinite, self._x.tolist())):
            i = int(np.argmin(np.isfinite(self._x)))
            self._fmi_log("error", f"input 'x[{i + 1}]' is {float(self._x[i])!r} at t = {current_time:.6g}: expected a finite number")
            return False
        self._u_nom, self._xd = nominal_and_desired(current_time, self._x, self.gain)
        return True


hold_module_refs(globals())  # before the first instantiation (pythonfmu 0.7 refcount bug)
