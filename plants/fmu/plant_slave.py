"""What the FMI 2 and FMI 3 plant slaves share: their variables and their initialization and
step methods, written once against a small vocabulary of the FMI library's names.

The FMI 2 slave (:class:`rise_cbf.plants.fmu.fmi2_plant.PlantSlave2`, pythonfmu) and the FMI 3 slave
(:class:`rise_cbf.plants.fmu.fmi3_plant.PlantSlave3`, pythonfmu3) hand :func:`register_plant_variables`
their library's variable classes and enumerations (:class:`SlaveVocabulary`); this module
imports neither library, so each slave needs only its own (an FMI 3 plant runs in a host
without pythonfmu). :class:`PlantSteps` holds the methods both call the same way.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rise_cbf.fmi_guard import FmuRefusal

from rise_cbf.plants.fmu.core import GROUND_TRUTH_DESCRIPTION, PlantCore


@dataclass(frozen=True)
class SlaveVocabulary:
    """An FMI library's names for what a plant slave registers.

    Attributes
    ----------
    real, integer, string : type
        The variable classes (pythonfmu: ``Real``, ``Integer``, ``String``; pythonfmu3:
        ``Float64``, ``Int32``, ``String``).
    causality, variability, initial : enum
        The library's enumerations (``Fmi2Causality`` ... / ``Fmi3Causality`` ...).
    model_exchange : bool
        Register what model exchange needs too: the independent variable ``time``, a setter
        on every state and one derivative ``der(<state>)`` per state (FMI 3).
    """

    real: type
    integer: type
    string: type
    causality: Any
    variability: Any
    initial: Any
    model_exchange: bool = False


def register_plant_variables(slave, core: PlantCore, words: SlaveVocabulary) -> None:
    """Register the plant's variables on ``slave``, in value-reference order.

    Inputs ``model.input_names`` (start 0), outputs the states and ``d_true[1..n]`` (every
    output ``initial = exact``, so that ``fmpy validate`` is satisfied), parameters
    ``x0[1..n]``, one per entry of ``model.params``, ``integrator`` and ``substeps``; for a
    model-exchange vocabulary, ``time`` first and ``der(<state>)`` after the states.
    """
    model = core.model
    real = words.real
    causality, variability = words.causality, words.variability
    inp = dict(causality=causality.input, variability=variability.continuous)
    out = dict(causality=causality.output, variability=variability.continuous, initial=words.initial.exact)
    par = dict(causality=causality.parameter, variability=variability.fixed)
    me = words.model_exchange
    if me:
        slave.register_variable(real("time", causality=causality.independent, variability=variability.continuous,
                                     description="simulation time", getter=lambda: core.t))
    for i, name in enumerate(model.input_names):
        slave.register_variable(real(name, description=f"input {i + 1} (held over each step)", start=0.0,
                                     getter=lambda i=i: float(core.u[i]),
                                     setter=lambda v, i=i: core.set_input(i, v), **inp))
    state_refs = []
    for i, name in enumerate(model.state_names):
        setter = {"setter": lambda v, i=i: core.set_state(i, v)} if me else {}
        var = real(name, description=f"state {i + 1}", getter=lambda i=i: float(core.x[i]), **setter, **out)
        slave.register_variable(var)
        state_refs.append(var.value_reference)
    if me:
        for i, name in enumerate(model.state_names):
            slave.register_variable(real(f"der({name})", causality=causality.local,
                                         variability=variability.continuous, derivative=state_refs[i],
                                         description=f"time derivative of {name}",
                                         getter=lambda i=i: float(core.derivatives()[i])))
    for i in range(model.n):
        slave.register_variable(real(f"d_true[{i + 1}]", description=GROUND_TRUTH_DESCRIPTION,
                                     getter=lambda i=i: float(core.d_true()[i]), **out))
    for i in range(model.n):
        slave.register_variable(real(f"x0[{i + 1}]", description=f"initial state, component {i + 1}",
                                     start=float(core.x0[i]), getter=lambda i=i: float(core.x0[i]),
                                     setter=lambda v, i=i: core.set_x0(i, v), **par))
    for name in model.params:
        slave.register_variable(real(name, description=f"model parameter {name}", start=core.params[name],
                                     getter=lambda name=name: core.params[name],
                                     setter=lambda v, name=name: core.set_param(name, v), **par))
    # with model exchange the importer integrates: these two concern co-simulation only
    scope = "co-simulation: " if me else ""
    slave.register_variable(words.string("integrator", start=core.integrator,
                                         description=f"{scope}'euler' (one explicit Euler step per "
                                                     "communication step) or 'rk4'",
                                         getter=lambda: core.integrator,
                                         setter=lambda v: setattr(core, "integrator", str(v)), **par))
    slave.register_variable(words.integer("substeps", start=core.substeps,
                                          description=f"{scope}RK4 steps per communication step "
                                                      "(integer >= 1; used with 'rk4')",
                                          getter=lambda: core.substeps,
                                          setter=lambda v: setattr(core, "substeps", int(v)), **par))


class PlantSteps:
    """The plant slaves' initialization and co-simulation step, the same in both versions.

    Mixed in after the host-safety guard (``fmi_guard``), which wraps these methods; the
    slave sets ``self.core`` (:class:`rise_cbf.plants.fmu.core.PlantCore`) and logs with ``_fmi_log``.
    """

    core: PlantCore

    def exit_initialization_mode(self) -> None:
        error = self.core.parameter_error()
        if error is not None:
            self._fmi_log("error", error)
            raise FmuRefusal(error)
        self.core.initialize()

    def do_step(self, current_time: float, step_size: float) -> bool:
        core = self.core
        error = core.input_error(current_time)
        if error is None:
            error = core.advance(current_time, step_size)
        if error is not None:
            self._fmi_log("error", error)
            return False
        return True
