"""Controller FMU (FMI 3 co-simulation, pythonfmu3) for any system description.

The FMI 3 twin of :mod:`rise_cbf_filter.system_controller_fmu`: the same
:class:`~rise_cbf_filter.controller_core.ControllerCore`, the same variable names,
start values, timing semantics and failure behaviour (pythonfmu3 reports a failed
``doStep`` as fmi3Discard, with the cause logged at error status). Generated FMUs are
``class <name>Controller(SystemControllerSlave3, Fmi3SlaveBase)``: pythonfmu3 finds the
slave class by a regular expression that needs ``Fmi3SlaveBase`` literally among the
bases.
"""
from __future__ import annotations

from pathlib import Path

from pythonfmu3 import Boolean, CoSimulation, Fmi3Causality, Fmi3Initial, Fmi3SlaveBase, Fmi3Status, \
    Fmi3Variability, Float64, Int32, String

from rise_cbf_filter.controller_core import ConfigError, ControllerCore, DescriptionError
from rise_cbf_filter.pythonfmu_guard import hold_refs_of_class_module



_KINDS = {"real": Float64, "integer": Int32, "boolean": Boolean, "string": String}
_CAUSALITY = {"parameter": Fmi3Causality.parameter, "input": Fmi3Causality.input, "output": Fmi3Causality.output}
_LEVEL = {"error": Fmi3Status.error, "warning": Fmi3Status.warning}


class SystemControllerSlave3(Fmi3SlaveBase, CoSimulation):
    """Adaptive CBF safety filter with a RISE disturbance observer (FMI 3 co-simulation)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        hold_refs_of_class_module(type(self))
        resources = Path(self.resources) if self.resources else Path(__file__).parent
        self._core = ControllerCore(resources)
        system = self._core.system
        self.author = "rise-cbf-fmu"
        self.description = system.description or f"RISE + CBF-QP safety filter for {system.name}"
        self._time = 0.0
        # FMI 3 needs exactly one independent variable
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous, description="simulation time",
                                       getter=lambda: self._time))
        for spec in self._core.variables():
            extra = {}
            if spec.causality == "parameter":
                extra.update(variability=Fmi3Variability.fixed, start=spec.getter())
            elif spec.causality == "output":
                extra.update(initial=Fmi3Initial.exact, start=spec.getter(),
                             variability=Fmi3Variability.discrete if spec.kind == "integer"
                             else Fmi3Variability.continuous)
            else:
                extra.update(variability=Fmi3Variability.continuous, start=0.0)
            self.register_variable(_KINDS[spec.kind](spec.name, causality=_CAUSALITY[spec.causality],
                                                     description=spec.description, getter=spec.getter,
                                                     setter=spec.setter, **extra))

    def _log_all(self, messages):
        for level, text in messages:
            self.log(text, _LEVEL[level])

    def exit_initialization_mode(self):
        try:
            self._core.initialize()
        except (ConfigError, DescriptionError) as err:
            self.log(f"invalid {err}", Fmi3Status.error)
            raise

    def do_step(self, current_time: float, step_size: float) -> bool:
        self._time = current_time
        ok, messages = self._core.step(current_time, step_size)
        self._log_all(messages)
        return ok

    def terminate(self):
        self._log_all(self._core.terminate_messages())
