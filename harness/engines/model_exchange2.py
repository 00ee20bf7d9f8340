"""The FMI 2 adapter of the harness's model-exchange engine (:mod:`rise_cbf.harness.engines.model_exchange`).

:class:`ModelExchangePlant2` integrates an FMI 2 model-exchange FMU between communication
points, with time, state and step events, as :class:`rise_cbf.harness.engines.model_exchange3.ModelExchangePlant`
does for FMI 3 (same constructor, same component interface). Loading, the routed logger,
start values, ports and freeing are those of every FMI 2 instance
(:class:`rise_cbf.harness.fmi.fmi2_instance.Fmu2Access`); the number of states is the model
description's (FMI 2 has no call that returns it).
"""
from __future__ import annotations

from fmpy.fmi2 import fmi2Boolean

from rise_cbf.harness.engines.model_exchange import ModelExchangeCalls, ModelExchangeEngine
from rise_cbf.harness.fmi.fmi2_instance import Fmu2Access

#: FMI 2's model-exchange calls (the derivatives are fmi2GetDerivatives, the event iteration
#: fmi2NewDiscreteStates).
FMI2_CALLS = ModelExchangeCalls.of_version("fmi2", "GetDerivatives", "NewDiscreteStates", "newDiscreteStates",
                                           fmi2Boolean)


class ModelExchangePlant2(ModelExchangeEngine, Fmu2Access):
    """Integrate an FMI 2 model-exchange FMU between communication points (parameters:
    :class:`rise_cbf.harness.engines.model_exchange.ModelExchangeEngine`)."""

    CALLS = FMI2_CALLS

    def _count_states(self) -> int:
        return int(self.description.numberOfContinuousStates)
