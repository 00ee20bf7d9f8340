"""A generic FMI 3 plant FMU (pythonfmu3), model exchange AND co-simulation, driven by a PlantModel.

A concrete FMU is a two-line subclass that names its model::

    class PaperPlantFmi3(PlantSlave3, Fmi3SlaveBase):
        model_ref = "rise_cbf.plants.models.paper:PAPER_PLANT"

``Fmi3SlaveBase`` is repeated in the bases on purpose: pythonfmu3 finds the slave
class with a regular expression over the script's source that requires
``Fmi3Slave`` or ``Fmi3SlaveBase`` to appear literally in the class's base list
(both in its builder and in the FMU's C++ loader), so ``class X(PlantSlave3):``
alone builds nothing.

It imports pythonfmu3 and the FMI-free :mod:`rise_cbf.plants.fmu.core` and
:mod:`rise_cbf.plants.fmu.plant_slave`, never pythonfmu: the host needs what the model imports
(numpy) and nothing else. Host safety as in :mod:`rise_cbf.plants.fmu.fmi2_plant` (:mod:`fmi_guard`).

The variables are those of :class:`rise_cbf.plants.fmu.fmi2_plant.PlantSlave2` (the same
:func:`rise_cbf.plants.fmu.plant_slave.register_plant_variables`: same names, parameters, start
values and validation), plus what FMI 3 model exchange needs: the independent variable
``time``, a setter on each state and one derivative ``der(<state>)`` per state
(``derivative`` = the state's value reference).

* **Model exchange**: the importer integrates; ``fmi3GetContinuousStateDerivatives``
  returns F(t, x, u, params) at the time, states and inputs last set. A non-finite
  input gives an error-status log message naming it and non-finite derivatives
  (nothing is raised: a Python exception leaves a pythonfmu3 instance unusable).
* **Co-simulation**: ``fmi3DoStep(t, h)`` integrates with u held, with one explicit
  Euler step or ``substeps`` RK4 steps (parameter ``integrator``), as the FMI 2 FMU
  does; outputs after the step are at t + h; a non-finite input fails the step
  (pythonfmu3 reports fmi3Discard) with an error-status log message.

pythonfmu3 0.3.4 does not pass ``startTime`` of ``fmi3EnterInitializationMode`` to
Python: the time starts at 0 until ``fmi3SetTime`` (model exchange) or the first
``fmi3DoStep`` (co-simulation) sets it, which matters only for ``d_true`` of a
time-varying model before the first step.
"""
from __future__ import annotations

import math
from typing import ClassVar, List

from rise_cbf.fmi_guard import Fmi3HostSafety
from pythonfmu3 import (CoSimulation, Fmi3Causality, Fmi3Initial, Fmi3SlaveBase, Fmi3Status, Fmi3Variability,
                        Float64, Int32, ModelExchange, String)

from rise_cbf.plants.fmu.core import PlantCore
from rise_cbf.plants.fmu.plant_slave import PlantSteps, SlaveVocabulary, register_plant_variables
from rise_cbf.plants.plant_model import resolve_model

#: Log levels -> pythonfmu3's statuses.
_STATUS = {"error": Fmi3Status.error, "warning": Fmi3Status.warning, "info": Fmi3Status.ok}
#: pythonfmu3's names for the plant's variables (with what model exchange needs).
_VOCABULARY = SlaveVocabulary(real=Float64, integer=Int32, string=String, causality=Fmi3Causality,
                              variability=Fmi3Variability, initial=Fmi3Initial, model_exchange=True)


class PlantSlave3(Fmi3HostSafety, PlantSteps, Fmi3SlaveBase, ModelExchange, CoSimulation):
    """FMI 3 model-exchange and co-simulation slave of the PlantModel named by ``model_ref``.

    Subclasses set ``model_ref = "module.path:ATTRIBUTE"`` (and must list
    ``Fmi3SlaveBase`` among their bases, see the module docstring).
    """

    #: ``"module.path:ATTRIBUTE"`` of the PlantModel; set by each concrete FMU class.
    model_ref: ClassVar[str] = ""
    fmi_status = _STATUS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        model = resolve_model(self.model_ref)
        self.model = model
        self.core = PlantCore(model)
        self.time = 0.0  # ModelExchange requires it (a property over core.t here)
        self.author = "rise-cbf-fmu"
        self.description = model.description or f"plant {model.name}"
        register_plant_variables(self, self.core, _VOCABULARY)

    def setup_experiment(self, start_time: float) -> None:
        # pythonfmu3 passes fmi3EnterInitializationMode's startTime: the outputs after
        # initialization (d_true of a time-varying model) are those at the start time
        self.core.set_time(start_time)

    @property
    def time(self) -> float:
        """The model's current time (the PlantCore's ``t``)."""
        return self.core.t

    @time.setter
    def time(self, value: float) -> None:
        self.core.set_time(value)

    # --- model exchange ---

    def get_continuous_state_derivatives(self) -> List[float]:
        """F(t, x, u, params) as a list (the C++ wrapper reads it with PyList_GetItem)."""
        core = self.core
        error = core.input_error(core.t)
        if error is not None:
            self._fmi_log("error", error)
            return [math.nan] * core.model.n
        return [float(v) for v in core.derivatives()]

    # co-simulation: PlantSteps.do_step, as the FMI 2 slave
