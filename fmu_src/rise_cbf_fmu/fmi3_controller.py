"""Controller FMU (FMI 3 co-simulation, pythonfmu3) for any system description.

The pythonfmu3 adapter of :class:`rise_cbf.rise_cbf_fmu.controller_facade.ControllerFacade`, as
:mod:`rise_cbf.rise_cbf_fmu.fmi2_controller` is pythonfmu's: the same
:class:`~rise_cbf.rise_cbf_fmu.controller_core.ControllerCore`, the same variable names (and the
independent variable ``time`` first),
start values, variabilities (beta, d_bar, d_ub_floor, k_b tunable), timing semantics,
failure behaviour and FMU state. Differences: pythonfmu3 reports a failed ``doStep``
as fmi3Discard (the cause logged at error status) and lets a step report
fmi3Warning, which this facade returns for a step whose QP was not optimal
(``qp_status`` 2 or 3, slack-relaxed u). Generated FMUs are
``class <name>Controller(SystemControllerSlave3, Fmi3SlaveBase)``: pythonfmu3 finds the
slave class by a regular expression that needs ``Fmi3SlaveBase`` literally among the
bases. pythonfmu3 0.3.4 writes ``canHandleVariableCommunicationStepSize`` from a
leftover loop variable; :meth:`to_xml` sets every capability explicitly. Host safety
as in the FMI 2 facade (:mod:`fmi_guard`): no exception reaches pythonfmu3's C++ layer
unguarded.
"""
from __future__ import annotations

import pythonfmu3
from pythonfmu3 import CoSimulation, Fmi3Causality, Fmi3Initial, Fmi3SlaveBase, Fmi3Status, Fmi3StepResult, \
    Fmi3Variability

from rise_cbf.fmi_guard import Fmi3HostSafety
from rise_cbf.rise_cbf_fmu.controller_facade import ControllerFacade, library_types, status_levels


class SystemControllerSlave3(ControllerFacade, Fmi3HostSafety, Fmi3SlaveBase, CoSimulation):
    """Adaptive CBF safety filter with a RISE disturbance observer (FMI 3 co-simulation)."""

    variable_types = library_types(pythonfmu3, 3)
    causality_enum, variability_enum, initial_exact = Fmi3Causality, Fmi3Variability, Fmi3Initial.exact
    fmi_status = status_levels(Fmi3Status)
    #: CoSimulation capabilities this facade implements (written into the model description).
    capabilities = {"canHandleVariableCommunicationStepSize": "true", "canGetAndSetFMUState": "true",
                    "canSerializeFMUState": "true"}
    set_state_call = "fmi3SetFMUState"
    library_get_real, library_set_real, library_get_integer = Fmi3SlaveBase.get_float64, \
        Fmi3SlaveBase.set_float64, Fmi3SlaveBase.get_int32
    get_float64, set_float64, get_int32 = ControllerFacade._get_reals, ControllerFacade._set_reals, \
        ControllerFacade._get_integers

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._start_controller()

    def _step_result(self, ok: bool):
        # a step whose QP was not optimal succeeded with the slack-relaxed u: fmi3Warning
        if ok and self._core.integers["qp_status"] != 1:
            return Fmi3StepResult(status=Fmi3Status.warning)
        return ok
