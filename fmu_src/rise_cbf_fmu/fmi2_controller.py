"""Controller FMU (FMI 2 co-simulation, pythonfmu) for any system description.

The pythonfmu adapter of :class:`rise_cbf.rise_cbf_fmu.controller_facade.ControllerFacade` (one
implementation for both FMI versions) over :class:`rise_cbf.rise_cbf_fmu.controller_core.ControllerCore`
(which wraps :class:`rise_cbf.rise_cbf_filter.safety_filter.SafetyFilter`). The FMU carries the
``rise_cbf_filter`` package and the user's description as
``resources/system_description.py`` (plus its data files); ``rise-cbf build --system``
generates a one-line subclass ``<name>Controller`` of :class:`SystemControllerSlave`.

Variables are named from the description: inputs are the state names (``x[1]`` ...)
and, unless the description has a built-in nominal law, the nominal inputs
(``u_nom[1]`` ...); outputs are the input names (``u[1]`` ...) and the diagnostics
``x_hat[i]``, ``d_hat[i]``, ``f_hat[i]``, ``B[i]``, ``d_ub``, ``du_norm``,
``x_tilde_norm``, ``qp_residual``, ``slack``, ``qp_status``, ``n_active``. Parameters are
the gains (``alpha``, ``k_d``, ``beta``, ``d_bar``, ``d_ub_floor``, ``k_b``, ``mode``,
``bound_form``, start values from the description) and the description's own
``params``.

Timing semantics: at ``doStep(t, h)`` the filter reads the inputs x(t), u_nom(t) set
before the call, computes the safe input u(t) and holds it over [t, t + h); the
observer then advances to t + h. Call it before the plant within a step (Gauss-Seidel).

Host safety (:mod:`fmi_guard`, the first base class): no Python exception ever reaches
pythonfmu's C++ layer unguarded. A step is refused rather than failed fatally (also for
an exception, KeyboardInterrupt or SystemExit raised in the description: ``fault`` = 7,
and an interrupt is handed back to the host as KeyboardInterrupt); an initialization or
state refusal is fatal, as pythonfmu offers nothing else, but leaves the instance safe
to call again and to free. Messages are %-escaped (pythonfmu hands them to the host's
printf-style logger) and errors reach the host even with loggingOn = False.

Failures (the policy is :mod:`rise_cbf.rise_cbf_fmu.controller_core`'s): a refused step
(NaN, inf or |v| > 1e100 input, bad step size or time, non-finite computed value,
exception in the description, a parameter set refused since the last step) makes
``doStep`` fail with an fmi2Error-status log message naming the cause, the time and
the values, and the ``fault`` output says which (pythonfmu 0.7 returns fmi2Discard
from a failed ``doStep``, its only non-fatal failure status); the state is unchanged.
An infeasible or inaccurate QP is solved again with slack (``qp_status`` 2 or 3,
``slack`` > 0, a warning logged with t, x, u_nom, B, u); if that fails too the
previous u is held, ``qp_status`` and ``fault`` are 4 and ``doStep`` fails. Invalid
parameters fail ``fmi2ExitInitializationMode`` with a message naming the parameter,
the value and the allowed range (pythonfmu reports any Python exception as
fmi2Fatal). After initialization the gains beta, d_bar, d_ub_floor and k_b are
tunable; a bad value, or any set of a fixed parameter, is refused with an fmi2Error
log message (fmi2Set* itself can only return fmi2OK or, by raising, fmi2Fatal in
pythonfmu, so the refusal shows in the log, in ``fault`` = 3 and in the next
``doStep``, which fails once).

FMU state: ``fmi2GetFMUstate`` / ``fmi2SetFMUstate`` and their serialization cover the
whole controller (:meth:`ControllerCore.get_state`: parameters, inputs, outputs,
observer, QP warm start and rho, times), as JSON, and restore it also into a fresh
instance; the model description says so (``canGetAndSetFMUstate``,
``canSerializeFMUstate``). ``fmi2Reset`` re-creates the Python object (pythonfmu), so
a reset instance reruns bit for bit.
"""
from __future__ import annotations

import pythonfmu.variables
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Status

from rise_cbf.fmi_guard import Fmi2HostSafety
from rise_cbf.rise_cbf_fmu.controller_facade import ControllerFacade, library_types, status_levels


class SystemControllerSlave(ControllerFacade, Fmi2HostSafety, Fmi2Slave):
    """Adaptive CBF safety filter with a RISE disturbance observer, for a described system."""

    variable_types = library_types(pythonfmu.variables, 2)
    causality_enum, variability_enum, initial_exact = Fmi2Causality, Fmi2Variability, Fmi2Initial.exact
    fmi_status = status_levels(Fmi2Status)
    #: CoSimulation capabilities this facade implements (written into the model description).
    capabilities = {"canHandleVariableCommunicationStepSize": "true", "canGetAndSetFMUstate": "true",
                    "canSerializeFMUstate": "true"}
    set_state_call = "fmi2SetFMUstate"
    library_get_real, library_set_real, library_get_integer = Fmi2Slave.get_real, Fmi2Slave.set_real, \
        Fmi2Slave.get_integer
    get_real, set_real, get_integer = ControllerFacade._get_reals, ControllerFacade._set_reals, \
        ControllerFacade._get_integers

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._start_controller()
