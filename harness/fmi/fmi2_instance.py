"""FMI 2 instances (fmpy) with their log captured and fast ports: the FMI 2 adapter of
:class:`rise_cbf.harness.fmi.access.FmuAccess` and the co-simulation instance.

fmpy's ``FMU2Slave.getReal``/``setReal`` build ctypes arrays on every call; the master
loop calls them 10^6 times per run, so :class:`RealPort` and :class:`IntegerPort` bind
the raw C functions (``fmu.dll``) to preallocated buffers instead. Every call's status
is checked; a status worse than fmi2Warning raises :class:`FmuCallError` with the
instance, the function, the time and the FMU's last log lines.

:class:`Fmu2Access` is what differs in FMI 2 (instantiation with the routed logger,
``fmi2SetupExperiment``, freeing, the types and ports); :class:`FmuInstance` adds
co-simulation stepping, :class:`rise_cbf.harness.engines.model_exchange2.ModelExchangePlant2` model
exchange integrated by the harness.
"""
from __future__ import annotations

import atexit
import ctypes
import itertools
from pathlib import Path
from typing import Mapping, Optional

import numpy as np
from fmpy import calloc, free
from fmpy.fmi2 import FMU2Model, FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
    fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2Integer, fmi2Real, fmi2ValueReference

from rise_cbf.harness.fmi.access import FmuAccess
from rise_cbf.harness.fmi.errors import STATUS_NAMES, FmuCallError
from rise_cbf.harness.fmi.ports import RawPort

#: Logger callbacks of instantiations that failed, kept alive for the process's lifetime.
_ORPHANED_CALLBACKS = []

#: The FmuLog of every FMI 2 instance, by the componentEnvironment it was instantiated with.
#: fmpy's logger proxy (``fmpy.logging.addLoggerProxy``, which formats the variadic C
#: messages) keeps one static logger for the whole process: with several instances, every
#: instance's messages went to the logger of the last one instantiated. All instances
#: therefore share one logger, :data:`_LOG_ROUTER`, which hands each message to the log
#: of the instance whose componentEnvironment it carries.
_LOGS_BY_ENVIRONMENT = {}
_ENVIRONMENT_IDS = itertools.count(1)


def _route_log(environment, instance_name, status, category, message) -> None:
    log = _LOGS_BY_ENVIRONMENT.get(environment or 0)
    if log is not None:
        log(environment, instance_name, status, category, message)


_LOG_ROUTER = fmi2CallbackLoggerTYPE(_route_log)


def _release_python_state(fmu) -> None:
    """Call pythonfmu's exported ``finalizePythonInterpreter`` (other FMUs lack it).

    pythonfmu 0.7 keeps a static Python-state object in each library; when a library
    is still loaded at process exit (an instance kept after a failed initialization,
    or any library after ``fmi2GetString``, which stops ``dlclose`` from unloading it)
    the C++ static destructor frees it before the library's destructor function resets
    it: a use-after-free that corrupted the heap at exit in about one run in six.
    Releasing it first is clean, and later calls are no-ops. (Found and measured with
    valgrind while building the FMI 3 plants.)
    """
    release = getattr(fmu.dll, "finalizePythonInterpreter", None) if fmu is not None else None
    if release is not None:
        release()


@atexit.register
def release_orphans() -> None:
    """Release the Python state of every orphaned FMI 2 library (idempotent): at exit, or
    before a test process unloads them."""
    for entry in _ORPHANED_CALLBACKS:
        if isinstance(entry, tuple):
            _release_python_state(entry[1])


class _Fmi2Port(RawPort):
    """An FMI 2 port (see :mod:`rise_cbf.harness.fmi.ports`)."""

    PREFIX = "fmi2"
    VR_TYPE = fmi2ValueReference


class RealPort(_Fmi2Port):
    """Real variables as a float64 array (pass ``buffer`` to place it inside a larger array)."""

    kind = (("Real",), np.float64, fmi2Real, "Real")


class IntegerPort(_Fmi2Port):
    """Integer (or Enumeration) variables as an int32 array."""

    kind = (("Integer", "Enumeration"), np.int32, fmi2Integer, "Integer")


class Fmu2Access(FmuAccess):
    """The FMI 2 adapter of :class:`rise_cbf.harness.fmi.access.FmuAccess`: instantiation with the
    routed logger, setupExperiment, freeing with pythonfmu's interpreter state released,
    the FMI 2 types and ports.

    Used by :class:`FmuInstance` (co-simulation) and
    :class:`rise_cbf.harness.engines.model_exchange2.ModelExchangePlant2` (model exchange).
    """

    FMU_CLASSES = {"coSimulation": FMU2Slave, "modelExchange": FMU2Model}
    INSTANTIATE = {"coSimulation": "fmi2Instantiate", "modelExchange": "fmi2Instantiate"}
    VALUE_TYPES = {"Real": ("Real", float), "Integer": ("Integer", int), "Enumeration": ("Integer", int),
                   "Boolean": ("Boolean", bool), "String": ("String", str)}
    REAL_PORT, INTEGER_PORT = RealPort, IntegerPort

    def _instantiate(self) -> None:
        """fmi2Instantiate with the routed logger (see :data:`_LOGS_BY_ENVIRONMENT`)."""
        self._environment = next(_ENVIRONMENT_IDS)
        _LOGS_BY_ENVIRONMENT[self._environment] = self.log
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _LOG_ROUTER
        self._callbacks.componentEnvironment = self._environment
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:  # formats the variadic C log messages; a platform binary of fmpy's, not on every platform
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(ctypes.byref(self._callbacks))
        except (ImportError, OSError, AttributeError):
            pass
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)

    def _keep_failed_instantiation(self) -> None:
        # pythonfmu may still call the logger of a failed instantiation later: its
        # ctypes thunk must outlive this object, or the interpreter crashes in a GC
        _ORPHANED_CALLBACKS.append((self._callbacks, self.fmu))

    def _enter_initialization(self, start_time: float, stop_time: Optional[float]) -> None:
        self._call("fmi2SetupExperiment", lambda: self.fmu.setupExperiment(startTime=start_time, stopTime=stop_time))
        self._call("fmi2EnterInitializationMode", self.fmu.enterInitializationMode)

    def _orphan(self) -> None:
        """Keep the instance and its logger alive for good, never calling it again."""
        _ORPHANED_CALLBACKS.append((self._callbacks, self.fmu))
        self._instantiated = False

    def _release_failed(self) -> None:
        # a pythonfmu FMU whose initialization raised is left in a state where freeing
        # it (or unloading its library) crashes the interpreter at a later garbage
        # collection: keep the instance and its logger alive (a small leak, on this error path only)
        self._orphan()

    def _free(self) -> None:
        self.fmu.fmi2FreeInstance(self.fmu.component)
        _release_python_state(self.fmu)
        self.fmu.freeLibrary()
        _LOGS_BY_ENVIRONMENT.pop(self._environment, None)


class FmuInstance(Fmu2Access):
    """Load, instantiate and initialise one FMU 2 co-simulation instance.

    Parameters
    ----------
    path : Path
        The .fmu file.
    name : str
        Instance name.
    parameters : mapping, optional
        Start values to set before initialisation, by variable name; the type of each
        is taken from the model description.
    start_time, stop_time : float
    """

    def __init__(self, path: Path, name: str, parameters: Optional[Mapping] = None,
                 start_time: float = 0.0, stop_time: Optional[float] = None):
        self._open(path, name, "coSimulation", parameters, start_time, stop_time)
        self._do_step = self.fmu.dll.fmi2DoStep
        self._component = self.fmu.component

    def do_step(self, t: float, h: float) -> int:
        """fmi2DoStep(t, h); raises FmuCallError on discard, error or fatal."""
        status = self._do_step(self._component, t, h, 1)
        if status > 1:
            raise FmuCallError(self.name, "fmi2DoStep", STATUS_NAMES[status], t, self.log.lines)
        return status
