"""What every FMU instance wrapper shares, FMI 2 or FMI 3: loading, variables, start values,
status checks, ports, initialization and freeing.

The two FMI versions differ in a few calls; each version's adapter gives them (as fmpy's
``_FMU2`` / ``_FMU3`` base classes do for its own classes):
:class:`rise_cbf.harness.fmi.fmi2_instance.Fmu2Access` and :class:`rise_cbf.harness.fmi.fmi3_instance.Fmu3Access`.
An adapter sets

* ``FMI`` ('fmi2' / 'fmi3', the prefix of the C functions named in errors) and fmpy's
  method names for the FMU state (``STATE_METHODS``, :mod:`rise_cbf.harness.fmi.lifecycle`);
* ``FMU_CLASSES`` and ``INSTANTIATE``: fmpy's class and the C instantiation function for
  each interface of the model description ('coSimulation', 'modelExchange');
* ``VALUE_TYPES``: how a variable of each FMI type is set and read
  (``{type: (fmpy's set/get suffix, conversion of a Python value)}``);
* ``REAL_PORT`` and ``INTEGER_PORT``: its :class:`rise_cbf.harness.fmi.ports.RawPort` classes;

and defines ``_instantiate()`` (fmpy's ``instantiate`` with the version's logger),
``_keep_failed_instantiation()`` (what must outlive an instantiation that returned NULL),
``_enter_initialization(start, stop)``, ``_free()`` (after ``terminate``) and
``_release_failed()`` (after a failed initialization).

FMI 3 arrays (:mod:`rise_cbf.harness.fmi.arrays`): ``variable('y[2]')`` is an element of the array
``y``; ``set_start``, ``get_value`` and the ports take element names (a single element is
written by reading the array, changing it and writing it whole). Structural parameters
among the parameters are set first, in configuration mode (``fmi3EnterConfigurationMode`` /
``fmi3ExitConfigurationMode``), and the array sizes are taken from them.

The co-simulation instances (:class:`rise_cbf.harness.fmi.fmi2_instance.FmuInstance`,
:class:`rise_cbf.harness.fmi.fmi3_instance.Fmu3Instance`) and the model-exchange plants the harness
integrates (:mod:`rise_cbf.harness.engines.model_exchange`) are built on these adapters.
"""
from __future__ import annotations

from pathlib import Path
from typing import ClassVar, Mapping, Optional, Sequence

import numpy as np
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from rise_cbf.harness.fmi.archive import extract_fmu, remove_extraction
from rise_cbf.harness.fmi.arrays import STRUCTURAL, Element, flat_variables
from rise_cbf.harness.fmi.diagnosis import guid_mismatch
from rise_cbf.harness.fmi.errors import STATUS_NAMES, FmuCallError, FmuLog, instantiation_error
from rise_cbf.harness.fmi.lifecycle import InstanceLifecycle

#: The words for each interface of a model description, in errors.
INTERFACE_WORDS = {"coSimulation": "co-simulation", "modelExchange": "model exchange"}


class FmuAccess(InstanceLifecycle):
    """Loading, variables, start values, status checks, ports, initialization and freeing
    of one FMU instance; the FMI version's adapter fills in the calls that differ (see the
    module docstring)."""

    name: str
    variables: dict
    log: FmuLog

    FMU_CLASSES: ClassVar[Mapping[str, type]]
    INSTANTIATE: ClassVar[Mapping[str, str]]
    VALUE_TYPES: ClassVar[Mapping[str, tuple]]
    REAL_PORT: ClassVar[type]
    INTEGER_PORT: ClassVar[type]

    # --- loading ---

    def _open(self, path: Path, name: str, interface: str, parameters: Optional[Mapping], start_time: float,
              stop_time: Optional[float]) -> None:
        """Load and instantiate (:meth:`_load`), then initialise with ``parameters``
        (:meth:`_initialize`), releasing the instance if that fails; the experiment is kept
        for :meth:`reset`."""
        self._experiment = (start_time, stop_time, dict(parameters or {}))
        self._load(path, name, interface)
        self._initialize_or_release(lambda: self._initialize(start_time, stop_time, parameters))

    def _load(self, path: Path, name: str, interface: str) -> None:
        """Read the model description, check the FMI version and ``interface``
        ('coSimulation' or 'modelExchange'), extract, check the GUID and instantiate."""
        self.path, self.name = Path(path), name
        if not self.path.is_file():
            raise FileNotFoundError(f"FMU '{name}': no such file {self.path}")
        self.description = read_model_description(str(self.path), validate=False)
        part = getattr(self.description, interface)
        major = self.FMI[len("fmi"):]
        if not self.description.fmiVersion.startswith(major + ".") or part is None:
            words = INTERFACE_WORDS[interface]
            raise ValueError(f"FMU '{name}' ({self.path.name}): got FMI {self.description.fmiVersion} "
                             f"{'without' if part is None else 'with'} {words}, "
                             f"expected an FMI {major} {words.replace(' ', '-')} FMU")
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.structural = {}
        self._flat = flat_variables(self.description)
        self.log = FmuLog()
        self._poisoned = False
        self._instantiated = False
        self._unzipdir = extract_fmu(self.path)
        function = self.INSTANTIATE[interface]
        mismatch = guid_mismatch(Path(self._unzipdir), self.description.guid)
        if mismatch is not None:
            raise FmuCallError(name, function, "refused", None, [], detail=f" ({mismatch})")
        self.fmu = self.FMU_CLASSES[interface](guid=self.description.guid, unzipDirectory=self._unzipdir,
                                               modelIdentifier=part.modelIdentifier, instanceName=name)
        try:
            self._instantiate()
        except Exception as err:  # fmpy raises a bare Exception("Failed to instantiate ...")
            self._keep_failed_instantiation()
            raise instantiation_error(name, function, err, self.log.lines, self._unzipdir) from None
        self._instantiated = True

    # --- initialization ---

    def _initialize(self, start_time: float, stop_time: Optional[float], parameters: Optional[Mapping]) -> None:
        """Set the structural parameters among ``parameters`` in configuration mode, enter
        initialization mode, set the other ``parameters``, exit initialization mode."""
        parameters = dict(parameters or {})
        structural = {k: v for k, v in parameters.items()
                      if getattr(self.variables.get(k), "causality", None) == STRUCTURAL}
        self._configure(structural)
        self._enter_initialization(start_time, stop_time)
        for key, value in parameters.items():
            if key not in structural:
                self.set_start(key, value)
        # our FMUs refuse an invalid parameter by logging it and then refusing every step (a
        # fatal status here would make libcosim abort): the logged error fails the call here
        self._call_checked(f"{self.FMI}ExitInitializationMode", self.fmu.exitInitializationMode)

    def _configure(self, structural: Mapping) -> None:
        """Set the structural parameters ``structural`` in configuration mode (FMI 3) and size
        the arrays by them (the sizes at their start values without any)."""
        self.structural = dict(structural)
        self._flat = flat_variables(self.description, structural)
        if not structural:
            return
        self._call(f"{self.FMI}EnterConfigurationMode", self.fmu.enterConfigurationMode)
        for key, value in structural.items():
            self.set_start(key, value)
        self._call_checked(f"{self.FMI}ExitConfigurationMode", self.fmu.exitConfigurationMode)

    def _initialize_or_release(self, initialize) -> None:
        """Run ``initialize()``; on failure release the instance as the version requires
        (``_release_failed``) and re-raise."""
        try:
            initialize()
        except BaseException:
            self._release_failed()
            raise

    # --- status checks ---

    def _mark_failed(self, status: int) -> None:
        if status >= 3:  # error or fatal: a Python-backed instance may hold dangling pointers
            self._poisoned = True

    def _call(self, function: str, thunk, time: Optional[float] = None):
        try:
            return thunk()
        except FMICallException as err:
            self._mark_failed(err.status)
            raise FmuCallError(self.name, function, STATUS_NAMES[err.status], time, self.log.lines) from None

    def check_status(self, function: str, status: int, time: Optional[float] = None) -> int:
        """Raise FmuCallError for a raw C call's status worse than warning (else return it)."""
        if status > 1:
            self._mark_failed(status)
            name = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
            raise FmuCallError(self.name, function, name, time, self.log.lines)
        return status

    # --- variables ---

    def variable(self, name: str):
        """The model variable called ``name``, with a clear error for a wrong name."""
        try:
            return self.variables[name]
        except KeyError:
            pass
        try:
            return self._flat[name]
        except KeyError:
            known = ", ".join(sorted(self._flat))
            raise KeyError(f"FMU '{self.name}' has no variable '{name}'; it has: {known}") from None

    def _value_type(self, var, name: str) -> tuple:
        """(fmpy's set/get suffix, conversion) of a variable's type, or TypeError."""
        try:
            return self.VALUE_TYPES[var.type]
        except KeyError:
            raise TypeError(f"FMU '{self.name}': variable '{name}' is {var.type}, expected one of "
                            f"{', '.join(self.VALUE_TYPES)}") from None

    def set_start(self, name: str, value) -> None:
        """Set one parameter or start value, converted to the variable's type.

        Raises
        ------
        FmuCallError
            The call failed, or the FMU logged an error during it (a refused value).
        """
        var = self.variable(name)
        suffix, convert = self._value_type(var, name)
        values = [convert(value)]
        if isinstance(var, Element):  # the array whole, with this element changed
            getter = getattr(self.fmu, f"get{suffix}")
            values = list(self._call(f"{self.FMI}Get{suffix} '{var.array.name}'",
                                     lambda: getter([var.valueReference], var.size)))
            values[var.index] = convert(value)
        setter = getattr(self.fmu, f"set{suffix}")
        self._call_checked(f"{self.FMI}Set{suffix} '{name}'", lambda: setter([var.valueReference], values))

    def get_value(self, name: str):
        """Read one variable (slow path, for parameters and checks)."""
        var = self.variable(name)
        suffix, _ = self._value_type(var, name)
        getter = getattr(self.fmu, f"get{suffix}")
        if isinstance(var, Element):  # fmpy's getters read one value per reference unless told nValues
            value = self._call(f"{self.FMI}Get{suffix} '{name}'",
                               lambda: getter([var.valueReference], var.size))[var.index]
        else:
            value = self._call(f"{self.FMI}Get{suffix} '{name}'", lambda: getter([var.valueReference]))[0]
        if suffix == "Boolean":
            return bool(value)
        return value.decode("utf-8") if isinstance(value, bytes) else value

    def real_port(self, names: Sequence[str], buffer: Optional[np.ndarray] = None):
        """The Real (FMI 3: Float64) variables ``names`` read or written with one raw call
        (``buffer``: place them in a larger array)."""
        return self.REAL_PORT(self, names, buffer)

    def integer_port(self, names: Sequence[str]):
        """The Integer (FMI 3: Int32) variables ``names`` read or written with one raw call."""
        return self.INTEGER_PORT(self, names)

    # --- freeing ---

    def close(self) -> None:
        """Terminate and free the instance and remove its extracted files (unless a
        package was imported from them: see :func:`rise_cbf.harness.fmi.archive.remove_extraction`)."""
        if self._instantiated:
            try:
                self.fmu.terminate()
            except FMICallException:
                pass
            self._free()
            self._instantiated = False
        remove_extraction(self._unzipdir)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
