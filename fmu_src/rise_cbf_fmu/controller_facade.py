"""The controller FMU's facade, written once for FMI 2 (pythonfmu) and FMI 3 (pythonfmu3).

:class:`ControllerFacade` is a mixin over :class:`rise_cbf.rise_cbf_fmu.controller_core.ControllerCore`:
it registers the core's variables (the table :data:`rise_cbf.rise_cbf_filter.variables.CONTROLLER_VARIABLES`)
as its library's variable classes, hands every FMI call to the core and turns the core's
messages into log calls. It imports no FMI library: each version's adapter
(:mod:`rise_cbf.rise_cbf_fmu.fmi2_controller`, :mod:`rise_cbf.rise_cbf_fmu.fmi3_controller`) names its
library's classes and enums in a few class attributes (the pattern of fmpy's ``_FMU`` and
``_FMU2`` / ``_FMU3``), so the two FMUs give the same variables and outputs by construction.

An adapter is ``class Slave(ControllerFacade, FmiNHostSafety, <library base>)`` (the facade
first, so that its ``_fmi_step_refused`` overrides the hook of :class:`rise_cbf.fmi_guard.HostSafety`,
which guards every entry point wherever the class has it) with its own ``__init__``
(:mod:`fmi_guard` guards the ``__init__`` a class defines) that calls
``super().__init__(**kwargs)`` and then :meth:`_start_controller`, and these attributes:

* ``variable_types``: ``{kind: variable class}`` (:func:`library_types`);
* ``causality_enum``, ``variability_enum``, ``initial_exact``: the library's enums;
* ``fmi_status``: :func:`status_levels` of the library's status enum;
* ``capabilities``: the ``CoSimulation`` attributes :meth:`to_xml` writes;
* ``set_state_call``: the FMI function named in a refused state's message;
* ``library_get_real``, ``library_set_real``, ``library_get_integer``: the library's
  per-variable get/set (what the one-slice fast path falls back to), with the library's
  names of the FMI calls bound to :meth:`_get_reals`, :meth:`_set_reals`, :meth:`_get_integers`.

Vectorised get/set: the library calls one getter per variable; the Real inputs and
outputs of the controller live in one array (``ControllerCore.io``), so a call for a fixed
list of them is one slice (or one fancy index). A plan is made per list of value
references, the first time it is seen; anything not in that array (parameters, other
types) goes to the library's per-variable path, unchanged.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rise_cbf.fmi_guard import FmuRefusal
from rise_cbf.rise_cbf_filter.safety_filter import Fault
from rise_cbf.rise_cbf_filter.variables import FMI_TYPES
from rise_cbf.rise_cbf_fmu.controller_core import ConfigError, ControllerCore, DescriptionError
from rise_cbf.rise_cbf_fmu.pythonfmu_guard import hold_refs_of_class_module

#: Key of the controller's state in the FMU state (the libraries serialize it as JSON).
STATE_KEY = "rise_cbf_controller"
AUTHOR = "rise-cbf-fmu"


def library_types(module, fmi_version: int) -> dict:
    """``{kind: variable class}`` of an FMI library's module (``pythonfmu.variables``, ``pythonfmu3``)."""
    return {kind: getattr(module, names[fmi_version]) for kind, names in FMI_TYPES.items()}


def status_levels(status) -> dict:
    """``fmi_status`` (:class:`rise_cbf.fmi_guard.HostSafety`) from a library's status enum."""
    return {"error": status.error, "warning": status.warning, "info": status.ok}


class ControllerFacade:
    """Adaptive CBF safety filter with a RISE disturbance observer, for a described system
    (the version-independent part of the controller FMUs; see the module docstring)."""

    #: The step the outputs at the start time are computed with (the build sets its
    #: DefaultExperiment's stepSize; None: :data:`rise_cbf.rise_cbf_fmu.controller_core.DEFAULT_SAMPLE_STEP`).
    sample_step = None
    _start_time = 0.0

    def _start_controller(self) -> None:
        """Load the core and register its variables (called by the adapter's ``__init__``)."""
        hold_refs_of_class_module(type(self))
        resources = Path(self.resources) if self.resources else Path(__file__).parent
        self._core = ControllerCore(resources, log=self._fmi_log)
        system = self._core.system
        self.author = AUTHOR
        self.description = system.description or f"RISE + CBF-QP safety filter for {system.name}"
        specs = {}
        for spec in self._core.variables(self.fmi_version):
            variable = self._variable(spec)
            self.register_variable(variable)
            specs[variable.value_reference] = spec
        self._index_variables(specs)

    def _variable(self, spec):
        """The library's variable for one :class:`~rise_cbf.rise_cbf_fmu.controller_core.VariableSpec`."""
        options = {"variability": self.variability_enum[spec.variability]}
        if spec.causality == "output":
            options.update(initial=self.initial_exact, start=spec.getter())
        elif spec.causality == "input":
            options.update(start=0.0)
        elif spec.causality == "parameter":
            options.update(start=spec.getter())
        return self.variable_types[spec.kind](spec.name, causality=self.causality_enum[spec.causality],
                                              description=spec.description, getter=spec.getter,
                                              setter=spec.setter, **options)

    # --- vectorised get/set (module docstring) -----------------------------------------
    def _index_variables(self, specs: dict) -> None:
        """Map value references to ControllerCore.io (after every variable is registered)."""
        io_index, integers = self._core.io_index, self._core.integers
        self._io_slots, self._input_slots, self._integer_names = {}, {}, {}
        for vr, spec in specs.items():
            if spec.kind == "real" and spec.name in io_index:
                self._io_slots[vr] = io_index[spec.name]
                if spec.causality == "input":
                    self._input_slots[vr] = io_index[spec.name]
            elif spec.kind == "integer" and spec.name in integers:
                self._integer_names[vr] = spec.name
        self._last_get_real = self._last_set_real = self._last_get_integer = None

    def _get_reals(self, vrs):
        last = self._last_get_real
        if last is not None and vrs == last[0]:
            return last[1]()
        plan = self._io_plan(vrs, for_set=False)
        if plan is None:
            return self.library_get_real(vrs)
        self._last_get_real = (list(vrs), plan)
        return plan()

    def _set_reals(self, vrs, values):
        last = self._last_set_real
        if last is not None and vrs == last[0]:
            last[1](values)
            return
        plan = self._io_plan(vrs, for_set=True)
        if plan is None:
            self.library_set_real(vrs, values)
            return
        self._last_set_real = (list(vrs), plan)
        plan(values)

    def _get_integers(self, vrs):
        last = self._last_get_integer
        if last is not None and vrs == last[0]:
            return list(map(last[1], last[2]))
        names = self._integer_names
        keys = [names.get(vr) for vr in vrs]
        if None in keys:
            return self.library_get_integer(vrs)
        ints = self._core.integers
        self._last_get_integer = (list(vrs), ints.__getitem__, keys)
        return list(map(ints.__getitem__, keys))

    def _io_plan(self, vrs, for_set: bool):
        """A callable reading (``for_set`` False) or writing the variables ``vrs`` of
        ``ControllerCore.io``, or None if one of them is not there (or not writable)."""
        slots = self._input_slots if for_set else self._io_slots
        try:
            index = [slots[vr] for vr in vrs]
        except (KeyError, TypeError):
            return None
        io = self._core.io
        if index and index == list(range(index[0], index[0] + len(index))):
            view = io[index[0]:index[0] + len(index)]
            if for_set:
                return lambda values: view.__setitem__(slice(None), values)
            return view.tolist
        index = np.array(index, dtype=np.intp)
        if for_set:
            return lambda values: io.__setitem__(index, values)
        return lambda: io[index].tolist()

    # --- the FMI calls -------------------------------------------------------------------
    def to_xml(self, model_options=None):
        root = super().to_xml(dict(model_options or {}))
        cs = root.find("CoSimulation")
        for name, value in self.capabilities.items():
            cs.set(name, value)
        return root

    def _log_all(self, messages) -> None:
        for level, text in messages:
            self._fmi_log(level, text)

    def _fmi_step_refused(self, err):
        # an exception the core let through (KeyboardInterrupt, SystemExit raised in the
        # description, or a Ctrl-C): the step is not taken, as for any other exception
        self._core.integers["fault"] = int(Fault.EXCEPTION)

    def setup_experiment(self, start_time, *_):
        # FMI 2: fmi2SetupExperiment(start, stop, tolerance); FMI 3: the start of
        # fmi3EnterInitializationMode (pythonfmu3 passes it alone)
        self._start_time = float(start_time)

    def exit_initialization_mode(self):
        try:
            messages = self._core.initialize(self._start_time, self.sample_step)
        except (ConfigError, DescriptionError) as err:
            self._fmi_log("error", f"invalid {err}")
            raise FmuRefusal(str(err)) from None
        self._log_all(messages)

    def do_step(self, current_time: float, step_size: float):
        ok, messages = self._core.step(current_time, step_size)
        self._log_all(messages)
        return self._step_result(ok)

    def _step_result(self, ok: bool):
        """What ``do_step`` returns for the core's verdict (an adapter may add a warning)."""
        return ok

    def terminate(self):
        self._log_all(self._core.terminate_messages())

    def _get_fmu_state(self):
        return {STATE_KEY: self._core.get_state()}

    def _set_fmu_state(self, state):
        try:
            self._core.set_state(state[STATE_KEY] if isinstance(state, dict) and STATE_KEY in state else state)
        except (ValueError, KeyError, TypeError, AttributeError) as err:
            self._fmi_log("error", f"{self.set_state_call}: {err}")
            raise FmuRefusal(str(err)) from None


__all__ = ["ControllerFacade", "STATE_KEY", "library_types", "status_levels"]
