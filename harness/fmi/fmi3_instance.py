"""FMI 3 instances (fmpy) with their log captured and fast ports: the FMI 3 adapter of
:class:`rise_cbf.harness.fmi.access.FmuAccess` and the co-simulation instance.

:class:`Fmu3Instance` has the interface of :class:`rise_cbf.harness.fmi.fmi2_instance.FmuInstance`, so
:class:`rise_cbf.harness.engines.master.CoSimulation` can step it: ``name``, ``variable``,
``set_start``, ``get_value``, ``do_step``, ``real_port``, ``integer_port``, ``log`` (a
:class:`rise_cbf.harness.fmi.errors.FmuLog`), ``close``.

Ports bind the raw C functions ``fmi3GetFloat64`` / ``fmi3SetFloat64`` (Real) and
``fmi3GetInt32`` / ``fmi3SetInt32`` (Integer) to preallocated buffers, as the FMI 2
ports do. A status worse than fmi3Warning raises
:class:`rise_cbf.harness.fmi.errors.FmuCallError` with the instance, the function, the time
and the FMU's last log lines.

pythonfmu3 trap: when the Python code of a pythonfmu3 FMU raises, its C++ wrapper
drops its references to the slave object but keeps the dangling pointers, so any
later call on that instance (``fmi3Terminate``, ``fmi3FreeInstance``) can crash the
interpreter. An instance that ever returned fmi3Error or fmi3Fatal is therefore never
freed: it is kept alive in :data:`ORPHANED_INSTANCES` (a small leak, on error paths
only).
"""
from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Mapping, Optional

import numpy as np
from fmpy.fmi3 import FMU3Model, FMU3Slave, fmi3Boolean, fmi3Float64, fmi3Int32, fmi3ValueReference

from rise_cbf.harness.fmi.access import FmuAccess
from rise_cbf.harness.fmi.errors import STATUS_NAMES, FmuCallError
from rise_cbf.harness.fmi.ports import RawPort

#: FMI 3 instances that failed with error or fatal (or failed to initialise), kept alive
#: for the process's lifetime together with their log callbacks (see the module docstring).
ORPHANED_INSTANCES = []

#: FMI 3 numeric variable types, each with a setter/getter of the same name in fmpy (``setFloat64`` ...).
_FLOAT_TYPES = ("Float32", "Float64")
_INTEGER_TYPES = ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")


class _Fmi3Port(RawPort):
    """An FMI 3 port (see :mod:`rise_cbf.harness.fmi.ports`): the calls take the values' count too."""

    PREFIX = "fmi3"
    VR_TYPE = fmi3ValueReference
    COUNTED = True


class Float64Port(_Fmi3Port):
    """Float64 variables as a float64 array (pass ``buffer`` to place it inside a larger array)."""

    kind = (("Float64",), np.float64, fmi3Float64, "Float64")


class Int32Port(_Fmi3Port):
    """Int32 variables as an int32 array."""

    kind = (("Int32",), np.int32, fmi3Int32, "Int32")


class Fmu3Access(FmuAccess):
    """The FMI 3 adapter of :class:`rise_cbf.harness.fmi.access.FmuAccess`: instantiation with a log
    callback, an instance whose Python code failed kept (never freed), the FMI 3 types and
    ports.

    Used by :class:`Fmu3Instance` (co-simulation) and
    :class:`rise_cbf.harness.engines.model_exchange3.ModelExchangePlant` (model exchange).
    """

    FMI = "fmi3"
    STATE_METHODS = {"get": "getFMUState", "set": "setFMUState", "free": "freeFMUState",
                     "serialize": "serializeFMUState", "deserialize": "deserializeFMUState"}
    FMU_CLASSES = {"coSimulation": FMU3Slave, "modelExchange": FMU3Model}
    INSTANTIATE = {"coSimulation": "fmi3InstantiateCoSimulation", "modelExchange": "fmi3InstantiateModelExchange"}
    VALUE_TYPES = {**{kind: (kind, float) for kind in _FLOAT_TYPES}, **{kind: (kind, int) for kind in _INTEGER_TYPES},
                   "Enumeration": ("Int64", int), "Boolean": ("Boolean", bool), "String": ("String", str)}
    REAL_PORT, INTEGER_PORT = Float64Port, Int32Port

    def _log_message(self, environment, status, category, message) -> None:
        """fmi3LogMessageCallback: collect the FMU's messages in ``self.log``."""
        self.log(None, self.name, status, category, message)

    def _instantiate(self) -> None:
        self.fmu.instantiate(loggingOn=True, logMessage=self._log_message)

    def _keep_failed_instantiation(self) -> None:
        ORPHANED_INSTANCES.append(self.fmu)  # its logger thunk must outlive any late call

    def _enter_initialization(self, start_time: float, stop_time: Optional[float]) -> None:
        self._call("fmi3EnterInitializationMode",
                   lambda: self.fmu.enterInitializationMode(startTime=start_time, stopTime=stop_time))

    def _orphan(self) -> None:
        ORPHANED_INSTANCES.append(self)
        self._instantiated = False

    def _release_failed(self) -> None:
        """After a failed initialization: orphan the instance if its Python code raised
        (never touch it again), else close it."""
        if self._poisoned:
            self._orphan()
        else:
            self.close()

    def _free(self) -> None:
        self.fmu.freeInstance()

    def close(self) -> None:
        """Terminate and free the instance (co-simulation or model exchange) and remove its
        extracted files; a poisoned instance is orphaned instead of freed."""
        if self._instantiated and self._poisoned:
            self._orphan()
        super().close()


class Fmu3Instance(Fmu3Access):
    """Load, instantiate and initialise one FMI 3 co-simulation instance.

    Parameters
    ----------
    path : Path
        The .fmu file (FMI 3.0 with a CoSimulation interface).
    name : str
        Instance name.
    parameters : mapping, optional
        Start values to set in initialization mode, by variable name; the type of
        each is taken from the model description.
    start_time, stop_time : float
    """

    def __init__(self, path: Path, name: str, parameters: Optional[Mapping] = None,
                 start_time: float = 0.0, stop_time: Optional[float] = None):
        self._open(path, name, "coSimulation", parameters, start_time, stop_time)
        self._instance = self.fmu.component
        self._do_step = self.fmu.dll.fmi3DoStep
        self._event_handling_needed = fmi3Boolean()
        self._terminate_simulation = fmi3Boolean()
        self._early_return = fmi3Boolean()
        self._last_successful_time = fmi3Float64()
        self._step_refs = (ctypes.byref(self._event_handling_needed), ctypes.byref(self._terminate_simulation),
                           ctypes.byref(self._early_return), ctypes.byref(self._last_successful_time))

    def do_step(self, t: float, h: float) -> int:
        """fmi3DoStep(t, h); raises FmuCallError on discard, error or fatal."""
        status = self._do_step(self._instance, t, h, True, *self._step_refs)
        if status > 1:
            self.check_status("fmi3DoStep", status, t)
        if self._terminate_simulation.value:
            raise FmuCallError(self.name, "fmi3DoStep", STATUS_NAMES[status], t, self.log.lines,
                               detail=" and asked to terminate the simulation")
        return status
