"""The FMI 3 adapter of the harness's model-exchange engine (:mod:`rise_cbf.harness.engines.model_exchange`).

:class:`ModelExchangePlant` integrates an FMI 3 model-exchange FMU between communication
points, with time, state and step events, as
:class:`rise_cbf.harness.engines.model_exchange2.ModelExchangePlant2` does for FMI 2 (same constructor,
same component interface). Loading, the log callback, start values, ports and freeing
(an instance whose Python code failed is never freed) are those of every FMI 3 instance
(:class:`rise_cbf.harness.fmi.fmi3_instance.Fmu3Access`); the number of states is asked from the
FMU and checked against the model description (array derivatives counted at the sizes
the structural parameters give them).
"""
from __future__ import annotations

from fmpy.fmi3 import fmi3Boolean

from rise_cbf.harness.engines.model_exchange import ModelExchangeCalls, ModelExchangeEngine
from rise_cbf.harness.fmi.arrays import count_elements
from rise_cbf.harness.fmi.errors import FmuCallError
from rise_cbf.harness.fmi.fmi3_instance import Fmu3Access

#: FMI 3's model-exchange calls (the derivatives are fmi3GetContinuousStateDerivatives, the
#: event iteration fmi3UpdateDiscreteStates).
FMI3_CALLS = ModelExchangeCalls.of_version("fmi3", "GetContinuousStateDerivatives", "UpdateDiscreteStates",
                                           "updateDiscreteStates", fmi3Boolean)


class ModelExchangePlant(ModelExchangeEngine, Fmu3Access):
    """Integrate an FMI 3 model-exchange FMU between communication points (parameters:
    :class:`rise_cbf.harness.engines.model_exchange.ModelExchangeEngine`)."""

    CALLS = FMI3_CALLS

    def _count_states(self) -> int:
        """fmi3GetNumberOfContinuousStates, which must equal the model description's derivatives."""
        nx = int(self._call("fmi3GetNumberOfContinuousStates", self.fmu.getNumberOfContinuousStates))
        expected = count_elements(self.description, self.description.derivatives, self.structural)
        if nx != expected:
            raise FmuCallError(self.name, "fmi3GetNumberOfContinuousStates", "ok", None, self.log.lines,
                               detail=f" with {nx} states, expected {expected} "
                                      f"(the model description's derivatives, arrays at their sizes)")
        return nx
