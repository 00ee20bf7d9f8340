"""A generic FMI 2 co-simulation plant FMU (pythonfmu) driven by a :class:`~rise_cbf.plants.plant_model.PlantModel`.

A concrete FMU is a two-line subclass that names its model::

    class PaperPlant(PlantSlave2):
        model_ref = "rise_cbf.plants.models.paper:PAPER_PLANT"

(``rise_cbf.harness.build.plants`` writes such scripts and builds them). The model is
resolved with importlib when the slave is instantiated, so the FMU carries the
model's package as project files.

Variables (``n`` states, ``m`` inputs, names from the model):

* inputs ``model.input_names`` (Real, start 0);
* outputs the states ``model.state_names`` and the ground truth ``d_true[1..n]``
  (every output ``initial = exact``, so that ``fmpy validate`` is satisfied);
* parameters ``x0[1..n]`` (start ``model.x0``), one Real per entry of
  ``model.params`` (start = its default), String ``integrator`` (``'euler'``: one
  explicit Euler step per communication step; ``'rk4'``: ``substeps`` classical RK4
  steps) and Integer ``substeps`` (default 10).

Outputs after ``doStep(t, h)`` are the values at t + h; the inputs are held over the
step (zero-order hold). A bad parameter (not finite, or outside its range in
``model.ranges``) fails ``fmi2ExitInitializationMode`` with an
error-status log message ``invalid parameter 'X': got ..., expected ...``; a
non-finite input fails ``fmi2DoStep`` (pythonfmu reports fmi2Discard) with an
error-status log message naming the input, and the outputs keep their last values.

The FMI-independent parts (:mod:`rise_cbf.plants.fmu.core`, :mod:`rise_cbf.plants.fmu.plant_slave`: the
variables and the step, written once for both versions; :func:`rise_cbf.plants.plant_model.resolve_model`)
are shared with the FMI 3 slave of :mod:`rise_cbf.plants.fmu.fmi3_plant`. Host safety: :mod:`fmi_guard`
(the first base class) keeps every exception away from pythonfmu's C++ layer and makes
the log messages safe for the host's printf-style logger.
"""
from __future__ import annotations

import sys
from typing import ClassVar, Optional

from rise_cbf.fmi_guard import Fmi2HostSafety
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Integer, Real, String

from rise_cbf.plants.fmu.core import PlantCore
from rise_cbf.plants.fmu.plant_slave import PlantSteps, SlaveVocabulary, register_plant_variables
from rise_cbf.plants.fmu.variables import hold_module_refs
from rise_cbf.plants.plant_model import resolve_model


#: Log levels -> pythonfmu's statuses.
_STATUS = {"error": Fmi2Status.error, "warning": Fmi2Status.warning, "info": Fmi2Status.ok}
#: pythonfmu's names for the plant's variables.
_VOCABULARY = SlaveVocabulary(real=Real, integer=Integer, string=String, causality=Fmi2Causality,
                              variability=Fmi2Variability, initial=Fmi2Initial)


class PlantSlave2(Fmi2HostSafety, PlantSteps, Fmi2Slave):
    """FMI 2 co-simulation slave of the :class:`PlantModel` named by ``model_ref``.

    Subclasses set ``model_ref = "module.path:ATTRIBUTE"``; everything else comes from
    the model (see the module docstring for the variables). The subclass's module must
    call :func:`rise_cbf.plants.fmu.variables.hold_module_refs` on its ``globals()`` at import
    (pythonfmu 0.7's loader drops references to the slave module's globals on every
    instantiation; each instance holds them again for the next one).
    """

    #: ``"module.path:ATTRIBUTE"`` of the PlantModel; set by each concrete FMU class.
    model_ref: ClassVar[str] = ""
    author = "rise-cbf-fmu"
    fmi_status = _STATUS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        module = sys.modules.get(type(self).__module__)
        if module is not None:
            hold_module_refs(vars(module))
        model = resolve_model(self.model_ref)
        self.model = model
        self.core = PlantCore(model)
        self.description = model.description or f"plant {model.name}"
        register_plant_variables(self, self.core, _VOCABULARY)

    def setup_experiment(self, start_time: float, stop_time: Optional[float] = None,
                         tolerance: Optional[float] = None) -> None:
        self.core.set_time(start_time)
