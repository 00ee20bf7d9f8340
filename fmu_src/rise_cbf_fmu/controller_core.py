"""What a controller FMU does, independent of the FMI version: variables and one step.

:class:`ControllerCore` loads the bundled system description, lays out the variables of
the table :data:`rise_cbf.rise_cbf_filter.variables.CONTROLLER_VARIABLES` (families named from the
description) as plain :class:`VariableSpec` records, builds the filter when initialization
ends, and performs one step. The facade (:mod:`rise_cbf.rise_cbf_fmu.controller_facade`, with its
FMI 2 and FMI 3 adapters) only translates these records into its library's variable
classes and the returned messages into log calls, so both FMUs give the same outputs by
construction.

Failure policy (what the FMU does; every case is logged with the time and the
offending values, and shows in the ``fault`` / ``qp_status`` outputs):

* **bad input** (NaN, inf, |v| > 1e100 in ``x`` or ``u_nom``), **bad step** (h not a
  finite h > 0, or t not where the previous step ended), **bad computed value** (the
  description's drift, gain, barrier, Jacobian or nominal law gives NaN/inf, or QP data
  beyond 1e20), or an **exception** in the description: the step is refused, doStep
  fails (fmi2Discard / fmi3Discard), ``fault`` says why (:class:`~.safety_filter.Fault`),
  every other output and the whole state stay as they were, so the step may be retried
  with corrected inputs.
* **QP infeasible or inaccurate**: the slack-relaxed u is returned (``qp_status`` 2 or 3,
  ``slack``), a warning is logged (the first EVENT_LOG_FIRST events one by one, then
  every EVENT_LOG_EVERY-th, each with its count; ``qp_events`` counts them all), doStep
  succeeds (FMI 3: with fmi3Warning).
* **QP failed** (relaxation failed too, e.g. the iteration budget ``qp_max_iter`` is too
  small): the previous u is held and applied, the observer integrates it, ``qp_status``
  is 4, ``fault`` 4, an error is logged and doStep fails. The step *was* taken (t moves
  on): do not retry it.
* **parameter set after initialization**: fixed parameters (everything but the
  tunable gains beta, d_bar, d_ub_floor, k_b) are refused, and so is a tunable value
  out of range; the old value is kept, an error is logged at the set ("parameter
  'beta': got -1.0, expected beta >= 0 ... value 1.5 kept"), ``fault`` becomes 3 and the
  next doStep fails once (not taken) with the same message. Setting a fixed parameter
  to the value it has is accepted. Before initialization ends, values are only
  stored; a bad one fails ``ExitInitializationMode``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Callable, Optional

import numpy as np

from rise_cbf.rise_cbf_filter.config import ConfigError, FilterConfig
from rise_cbf.rise_cbf_filter.qp import QPStatus
from rise_cbf.rise_cbf_filter.safety_filter import ComputedValueError, Fault, SafetyFilter, StepRefusedError, _first_bad
from rise_cbf.rise_cbf_filter.system import DescriptionError, load_description
from rise_cbf.rise_cbf_filter.variables import FMU_CONFIG_NAMES, TUNABLE, VARIABLES, entries

DESCRIPTION_FILE = "system_description.py"

#: How many QP events are logged one by one before only every EVENT_LOG_EVERY-th is.
EVENT_LOG_FIRST = 10
EVENT_LOG_EVERY = 1000

#: The Real outputs one step writes from :class:`~rise_cbf.rise_cbf_filter.safety_filter.StepValues`,
#: in one slice of ``io`` (the table's order: :data:`rise_cbf.rise_cbf_filter.variables.CONTROLLER_VARIABLES`).
STEP_OUTPUTS = ("u", "x_hat", "d_hat", "f_hat", "B", "d_ub", "du_norm", "x_tilde_norm", "qp_residual", "slack")

#: The step the outputs at the start time are computed with when the FMU names none
#: (:meth:`ControllerCore.sample_start`; the builds pass their DefaultExperiment's stepSize).
DEFAULT_SAMPLE_STEP = 1e-3

#: Version of the :meth:`ControllerCore.get_state` layout.
STATE_VERSION = 3

#: The table's kind of a description parameter's value.
_PARAMETER_KINDS = ((bool, "boolean"), (int, "integer"), (str, "string"))


@dataclass(frozen=True)
class VariableSpec:
    """One FMU variable, independent of the FMI version.

    Attributes
    ----------
    name : str
    kind : str
        'real', 'integer', 'boolean' or 'string'.
    causality : str
        'parameter', 'input', 'output' or 'independent' (FMI 3's time).
    description : str
    getter, setter : callable
        Read / write the value (setter None for outputs).
    variability : str
        'fixed' or 'tunable' (parameters), 'continuous' (inputs, real outputs) or
        'discrete' (integer outputs).
    """

    name: str
    kind: str
    causality: str
    description: str
    getter: Callable
    setter: Optional[Callable]
    variability: str = "continuous"


class ControllerCore:
    """The controller's state and step for the description in ``resources``.

    Parameters
    ----------
    resources : Path
        Folder with ``system_description.py`` (and its data files, and the package).
    log : callable, optional
        ``log(level, text)`` with level 'error', 'warning' or 'info', for messages
        outside :meth:`step` (a refused parameter set). None drops them.
    """

    def __init__(self, resources: Path, log: Optional[Callable] = None):
        self.resources = Path(resources)
        self.system = load_description(self.resources / DESCRIPTION_FILE, self.resources)
        self._log = log
        s = self.system
        self.n, self.m = s.n, s.m
        self.r = len(s.barrier_value(s.sample_center, s.params))
        cfg = s.config
        self.gains = {}
        for name in FMU_CONFIG_NAMES:
            value = getattr(cfg, name)
            self.gains[name] = value.value if hasattr(value, "value") else value  # an Enum as its string
        self.params = dict(s.params)
        #: the component labels of each kind of family (rise_cbf.rise_cbf_filter.variables.PER)
        self.labels = {"state": list(s.state_names), "input": list(s.input_names), "parameter": list(self.params),
                       "barrier": list(s.barrier_names or [f"B[{i + 1}]" for i in range(self.r)])}
        # every Real input and output in one array, in the table's order; the families are
        # views into it, and one step writes all its outputs in one go
        #: io index of every Real input and output, by FMU variable name
        self.io_index = {}
        spans = {}
        for entry in entries(kind="real", causality=("input", "output")):
            start = len(self.io_index)
            for name, _ in self._components(entry):
                self.io_index[name] = len(self.io_index)
            spans[entry.name] = (start, len(self.io_index))
        self.io = np.zeros(len(self.io_index))
        self.arrays = {name: self.io[start:stop] for name, (start, stop) in spans.items()
                       if VARIABLES[name].per is not None}
        step_spans = [spans[name] for name in STEP_OUTPUTS]
        if any(a[1] != b[0] for a, b in zip(step_spans, step_spans[1:])):
            raise RuntimeError(f"the variable table's Real outputs: got {list(spans)}, expected {STEP_OUTPUTS} in "
                               "one run (a step writes them as one slice)")
        self._outputs = self.io[step_spans[0][0]:step_spans[-1][1]]
        self.x, self.u_nom = self.arrays["x"], self.arrays["u_nom"]
        self._d_residual_at = self.io_index["d_residual"]
        self.integers = {e.name: e.default for e in entries(kind="integer", causality="output")}
        if cfg.mode.value == "model":
            self.integers["guarantee"] = 0
        self.has_nominal_input = s.nominal is None
        self.filter = None
        self.time = 0.0
        self._refused = []
        self._built_with = None
        self._event_summary = self._no_events()

    @property
    def events(self) -> int:
        """Steps whose QP was not solved to optimality since initialization."""
        return self.integers["qp_events"]

    # --- layout -----------------------------------------------------------------------
    def _components(self, entry) -> list:
        """(name, description) of the variables of one table entry for this description."""
        return entry.components(self.labels.get(entry.per, ()), self.system.name)

    def variables(self, fmi_version: int = 2) -> list:
        """Every variable of the FMU of ``fmi_version``, in the table's (registration) order."""
        out = []
        for entry in entries(fmi_version):
            for name, description in self._components(entry):
                out.append(self._spec(entry, name, description))
        return out

    def _spec(self, entry, name: str, description: str) -> VariableSpec:
        if entry.causality == "independent":
            return VariableSpec(name, entry.kind, entry.causality, description, lambda: self.time, None,
                                entry.variability)
        if entry.per == "parameter":
            value = self.params[name]
            kind = next((k for t, k in _PARAMETER_KINDS if isinstance(value, t)), "real")
            return self._parameter(self.params, name, kind, description, "fixed")
        if entry.causality == "parameter":
            usage = entry.usage()
            if usage:
                description = f"{description} (acts with {usage})"
            return self._parameter(self.gains, name, entry.kind, description, entry.variability)
        causality = entry.causality
        if entry.nominal_law_causality is not None and not self.has_nominal_input:
            causality = entry.nominal_law_causality
        if entry.kind == "real":
            io, i = self.io, self.io_index[name]
            setter = (lambda v: io.__setitem__(i, v)) if causality != "output" else None
            return VariableSpec(name, "real", causality, description, lambda: float(io[i]), setter,
                                entry.variability)
        ints = self.integers
        return VariableSpec(name, entry.kind, causality, description, lambda: ints[name], None, entry.variability)

    def _parameter(self, store, key, kind, description, variability):
        return VariableSpec(key, kind, "parameter", description, lambda: store[key],
                            lambda v: self._set_parameter(store, key, v), variability)

    # --- parameters after initialization ---------------------------------------------
    def _set_parameter(self, store: dict, key: str, value) -> None:
        """A parameter's setter: stored as is before initialization ends; afterwards a
        tunable gain is validated and applied, anything else refused (module docstring)."""
        if self.filter is None:
            store[key] = value
            return
        old = store[key]
        if value == old:
            return
        when = f"t = {self.time:.6g}"
        if not (store is self.gains and key in TUNABLE):
            self._refuse(f"{when}: parameter '{key}' is fixed: set to {value!r} after initialization refused, "
                         f"value {old!r} kept (fixed parameters are set before initialization ends; tunable are "
                         f"{', '.join(TUNABLE)})")
            return
        try:
            self.filter.set_gains(**{key: value})
        except ConfigError as err:
            self._refuse(f"{when}: {err}: set refused, value {old!r} kept")
            return
        store[key] = float(value)
        self._emit("info", f"{when}: parameter '{key}' set to {value!r} (was {old!r}); it acts from the next step")

    def _refuse(self, text: str) -> None:
        self._refused.append(text)
        self.integers["fault"] = int(Fault.PARAMETER_REFUSED)
        self._emit("error", text)

    def _emit(self, level: str, text: str) -> None:
        if self._log is not None:
            self._log(level, text)

    # --- behaviour --------------------------------------------------------------------
    def _config(self) -> FilterConfig:
        g = self.gains
        return FilterConfig(**{name: g[name] for name in FMU_CONFIG_NAMES})

    def initialize(self, start_time: float = 0.0, sample_step: Optional[float] = None) -> list:
        """Build the filter from the current parameter values, and compute the outputs at the
        start time (:meth:`sample_start`).

        Parameters
        ----------
        start_time : float
            The experiment's start time t0 (setupExperiment / EnterInitializationMode).
        sample_step : float, optional
            The step h the outputs at t0 are computed with (the FMU's DefaultExperiment
            stepSize; :data:`DEFAULT_SAMPLE_STEP` when None).

        Returns
        -------
        list of (str, str)
            (level, text) messages of the sample at t0, to be logged.

        Raises
        ------
        ConfigError, DescriptionError
            A value out of range (the message names it, its value and the range).
        """
        self.filter = self.system.build_filter(self.params, self._config())
        self._built_with = self._fixed_values()
        self.integers.update(qp_events=0, fault=int(Fault.NONE), guarantee=self.filter.monitor.guarantee,
                             monitor_trips=0)
        self.io[self._d_residual_at] = 0.0
        self._refused.clear()
        self._event_summary = self._no_events()
        self.time = float(start_time)
        return self.sample_start(float(start_time), DEFAULT_SAMPLE_STEP if sample_step is None else sample_step)

    def sample_start(self, t0: float, h: float) -> list:
        """Set every output to the step-0 sample at ``t0``: what ``doStep(t0, h)`` computes
        from the inputs set now (u, B, f_hat, x_hat, d_hat, the diagnostics), so that a host
        recording the outputs after initialization sees the values of t0 (FMI's initial
        unknowns), not zeros.

        ``u`` at t0 is the input the filter takes as applied over [t0, t0 + h): the sample's u,
        or 0 with ``input_delay`` = 1 (as the filter assumes before its first step; B and the
        rest are the sample's).

        The sample runs on a twin of the filter (built from the same parameters, never
        stepped), so the filter, its observer and QP warm start, the times and the event
        counts stay as initialization left them: the first ``doStep`` computes exactly what
        it computed without the sample (with the same inputs, the same outputs). ``qp_events``
        stays 0 (no step has been taken). A refused sample (inputs not finite yet, a value
        the description cannot take) leaves the outputs at their start values, ``fault`` saying
        why: the first ``doStep`` decides.

        Returns
        -------
        list of (str, str)
            (level, text) to be logged: the sample's messages at info level (they would count as
            the first step's warnings otherwise), naming t0.
        """
        real, events, summary = self.filter, self.integers["qp_events"], self._event_summary
        self.filter = self.system.build_filter(self.params, self._config())
        try:
            ok, messages = self.step(t0, h)
        finally:
            self.filter = real
            self.time = t0
            self.integers["qp_events"] = events
            self._event_summary = summary
        if ok and real.config.input_delay:
            # u at t0 is the input applied over [t0, t0 + h): with a one-sample delay the filter
            # takes it as 0 (the plant holds 0 until the first computed u acts)
            self.arrays["u"][:] = 0.0
        prefix = f"the outputs at the start time t0 = {t0:.6g} (the step-0 sample, h = {h:.6g}): "
        out = [("info", prefix + text) for _, text in messages]
        if not ok and not messages:
            out.append(("info", prefix + "not computed"))
        return out

    @staticmethod
    def _no_events() -> dict:
        return {"infeasible": 0, "inaccurate": 0, "failed": 0, "first_t": None, "last_t": None}

    def _fixed_values(self) -> dict:
        return {"gains": {k: v for k, v in self.gains.items() if k not in TUNABLE}, "params": dict(self.params)}

    def step(self, t: float, h: float) -> tuple:
        """One sample: u(t) from the inputs, observer to t + h.

        Parameters
        ----------
        t : float
            Communication point (where the previous step ended).
        h : float
            Communication step size (> 0; it may change from step to step).

        Returns
        -------
        ok : bool
            False when the step was refused or failed (see the module docstring).
        messages : list of (str, str)
            (level, text) with level 'error' or 'warning', to be logged.
        """
        if self.filter is None:
            return False, [("error", "doStep before a successful initialization")]
        ints = self.integers
        if self._refused:
            text = (f"doStep at t = {t:.6g} refused (not taken; retry it): {len(self._refused)} parameter set(s) "
                    "refused since the previous step: " + " | ".join(self._refused))
            self._refused.clear()
            return False, [("error", text)]
        try:
            if not self.has_nominal_input:
                SafetyFilter.check_input(t, "x", self.x)
                u_nom = np.asarray(self.system.nominal(t, self.x, self.params), dtype=float).ravel()
                bad = _first_bad(u_nom) if u_nom.shape == (self.m,) else ((0,), float("nan"))
                if bad is not None:
                    raise ComputedValueError(f"u_nom[{bad[0][0] + 1}] (the description's nominal law)", bad[1], t,
                                             self.x)
                self.u_nom[:] = u_nom
            v = self.filter.step_values(t, self.x, self.u_nom, h)
        except StepRefusedError as err:
            ints["fault"] = int(err.fault)
            return False, [("error", f"{err}; the step is not taken")]
        except Exception as err:  # a bug in the description must not kill the instance
            ints["fault"] = int(Fault.EXCEPTION)
            return False, [("error", f"t = {t:.6g}: {type(err).__name__} in the controller step (system "
                                     f"description {self.system.name}): {err}; x = {self.x.tolist()}; the step "
                                     "is not taken")]
        self.time = t + h
        # u, x_hat, d_hat, f_hat, B, d_ub, du_norm, x_tilde_norm, qp_residual, slack
        self._outputs[:] = v.u_list + v.x_hat + v.d_hat + v.f_known + v.b + [v.d_ub, v.du_norm, v.x_tilde_norm,
                                                                            v.residual, v.slack]
        ints["qp_status"] = int(v.status)
        ints["n_active"] = v.n_active
        monitor = self.filter.monitor
        ints["guarantee"] = monitor.guarantee
        ints["monitor_trips"] = monitor.trips
        self.io[self._d_residual_at] = self.filter.d_residual
        if v.status is QPStatus.OPTIMAL:
            ints["fault"] = 0  # Fault.NONE
            return True, []
        s = SimpleNamespace(status=v.status, u=np.array(v.u_list), b=np.array(v.b), slack=v.slack,
                            residual=v.residual)
        events = ints["qp_events"] = ints["qp_events"] + 1
        summary = self._event_summary
        summary[s.status.name.lower()] += 1
        summary["last_t"] = t
        if summary["first_t"] is None:
            summary["first_t"] = t
        failed = s.status is QPStatus.FAILED
        ints["fault"] = int(Fault.QP_FAILED if failed else Fault.NONE)
        messages = []
        if failed or events <= EVENT_LOG_FIRST or events % EVENT_LOG_EVERY == 0:
            note = ""
            if events == EVENT_LOG_FIRST:
                note = (f"; further events are logged every {EVENT_LOG_EVERY}th (qp_status reports each step, "
                        "qp_events counts them)")
            messages.append(("error" if failed else "warning",
                             f"t = {t:.6g}: QP {s.status.name.lower()} (event {events}); x = {self.x.tolist()}, "
                             f"u_nom = {self.u_nom.tolist()}, B = {s.b.tolist()}, u = {s.u.tolist()}, "
                             f"slack = {s.slack:.3g}, residual = {s.residual:.3g}"
                             + ("; previous u held and applied (the step is taken: do not retry it)" if failed
                                else "; slack-relaxed u returned") + note))
        return not failed, messages

    def terminate_messages(self) -> list:
        """The summary of all QP events (also those not logged one by one)."""
        if self.events:
            e = self._event_summary
            return [("warning", f"{self.events} QP steps were not optimal (infeasible: {e['infeasible']}, "
                                f"inaccurate: {e['inaccurate']}, failed: {e['failed']}) between t = "
                                f"{e['first_t']:.6g} and t = {e['last_t']:.6g}; the first {EVENT_LOG_FIRST} and "
                                f"every {EVENT_LOG_EVERY}th were logged (qp_status reports each step)")]
        return []

    # --- FMU state --------------------------------------------------------------------
    def get_state(self) -> dict:
        """The complete state (parameters, inputs, outputs, filter), as JSON.

        Returns
        -------
        dict
            Plain lists, floats, ints, strings, bools and None; ``reals`` holds every Real
            input and output by name (``io``), ``filter`` is
            :meth:`SafetyFilter.get_state` (observer, QP warm start, rho, times) or None
            before initialization.
        """
        return {
            "version": STATE_VERSION, "system": self.system.name, "shape": [self.n, self.m, self.r],
            "gains": dict(self.gains), "params": dict(self.params),
            "reals": dict(zip(self.io_index, self.io.tolist())),
            "integers": {k: int(v) for k, v in self.integers.items()},
            "time": float(self.time), "refused": list(self._refused), "events": dict(self._event_summary),
            "filter": self.filter.get_state() if self.filter is not None else None,
        }

    def set_state(self, state: dict) -> None:
        """Restore a state of :meth:`get_state`, also into a fresh instance of the same FMU.

        The filter is rebuilt when the state's fixed parameters differ from those it was
        built with (or when there is none yet).

        Raises
        ------
        ValueError
            A state of another layout version, system or shape (the message says which).
        """
        if not isinstance(state, dict) or state.get("version") != STATE_VERSION:
            got = state.get("version") if isinstance(state, dict) else type(state).__name__
            raise ValueError(f"FMU state: got version {got!r}, expected {STATE_VERSION} (a state of this FMU)")
        if state["system"] != self.system.name or list(state["shape"]) != [self.n, self.m, self.r]:
            raise ValueError(f"FMU state: got system {state['system']!r} with (n, m, r) = {state['shape']}, "
                             f"expected {self.system.name!r} with {[self.n, self.m, self.r]}")
        self.gains.update(state["gains"])
        self.params.update(state["params"])
        if state["filter"] is None:
            self.filter = None
        else:
            if self.filter is None or self._built_with != self._fixed_values():
                self.filter = self.system.build_filter(self.params, self._config())
                self._built_with = self._fixed_values()
            self.filter.set_state(state["filter"])
        for name, value in state["reals"].items():
            self.io[self.io_index[name]] = float(value)
        self.integers.update(state["integers"])
        self.time = float(state["time"])
        self._refused[:] = state["refused"]
        self._event_summary = dict(state["events"])


__all__ = ["ControllerCore", "VariableSpec", "DESCRIPTION_FILE", "STEP_OUTPUTS", "STATE_VERSION", "DEFAULT_SAMPLE_STEP",
           "ConfigError",
           "DescriptionError"]
