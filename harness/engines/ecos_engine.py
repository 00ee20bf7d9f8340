"""Run a system read from SSP with ecos (PyPI ``ecospy``), a C++ co-simulation engine.

ecos loads the same ``SystemStructure.ssd`` with its own SSP loader (connections,
parameter bindings, FMUs) and steps it with its fixed-step algorithm. What it does, as
measured with a probe FMU (``tests/test_ecos_engine.py``) and read in its sources:

Coupling
    Jacobi, as libcosim: every component steps from the values transferred after the
    previous step (the components of one step run in parallel threads), and after
    initialization every output is transferred once. Our master's ``coupling="jacobi"``
    is the same loop; ``input_delay`` is 1 under ecos (:mod:`rise_cbf.harness.runs.loop_settings`).
Times
    ecos adds the step to the time in floating point, t_{k+1} = t_k + h, and passes
    ``doStep(t_k, h)``; our master passes t_k = k h computed from integer nanoseconds
    (:func:`rise_cbf.harness.engines.master.time_grid`). The FMUs therefore see times that differ
    in the last bits (t_10 = 0.010000000000000002 at h = 1e-3), and records agree with
    the fmpy Jacobi run to a small gap, not bit for bit.
Parameter bindings
    ecos groups the SSD's bindings by their ``ssv:ParameterSet`` name and applies **one**
    named set, chosen at initialization; a set that is not named is not applied at all
    (the FMU's start values run). Our writer gives every component's bindings one set name,
    which is passed to ecos; a file with several names (another tool's) has the bindings of
    the sets not chosen set through ecos' variable setters before initialization. After
    initialization every bound parameter is read back through ecos and compared with its
    binding (:func:`rise_cbf.harness.fmi.parameters.check_parameters`), except the String ones of
    FMI 3 FMUs: ecos 0.7.2 reads every FMI 3 String variable as '' (the robot's FMI 3 plant's
    ``integrator`` = 'rk4' arrives: its record matches the fmpy run's to round-off).
Statuses
    ecos does not act on an FMI status: a refused initialization or a failed ``doStep``
    goes unnoticed and the run steps on to the end (it reports only errors of its own: a
    file it cannot load, an FMU it cannot instantiate). The FMUs' messages reach its logger
    (at level 'debug', on stdout, with the status and the FMU's path or instance name).
    So this engine, after initialization and after every step, reads those messages
    (:class:`rise_cbf.harness.engines.log_capture.StreamCapture`) and every Integer output named
    ``fault`` (our controllers' reason for a refused or failed step). A message of status
    discard, error or fatal, or a ``fault`` other than 0, stops the run: at
    initialization with :class:`EcosError` carrying the FMU's message, during the run with
    a record of the steps before the failing one and the message in ``error`` (as the
    fmpy engine does for a failed ``doStep``). A run with no complete step is never
    reported as completed.

Recording: after initialization and after every step every Real and Integer output is
read through ecos; row k holds the plants' outputs at t_k (sample k) and the sampled
components' outputs computed at t_k (sample k + 1), the fmpy engine's convention, so
records of the engines compare row by row. ecos loads co-simulation FMUs (FMI 1, 2, 3)
only: a component run as model exchange is refused before ecos sees it.
"""
from __future__ import annotations

import re
import time
from ctypes import POINTER, byref, c_bool, c_char_p, c_double, c_int, c_size_t, c_void_p, create_string_buffer
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from rise_cbf.harness.engines.log_capture import StreamCapture
from rise_cbf.harness.engines.master import Record, step_count, time_grid
from rise_cbf.harness.fmi.archive import uri_safe_tmpdir
from rise_cbf.harness.fmi.parameters import check_parameters
from rise_cbf.harness.ssp.reader import SspError, SspSystem
from rise_cbf.harness.ssp.writer import NS, SSD_NAME

REAL_TYPES = ("Real", "Float64", "Float32")
INTEGER_TYPES = ("Integer", "Enumeration", "Int32", "Int16", "Int8", "UInt32", "UInt16", "UInt8")
#: FMI statuses that mean the call failed (the fmpy engine stops on them too).
FAILED = ("discard", "error", "fatal")

#: An FMU message as ecos logs it: ``[...] [ecos] [debug] [<FMU path or instance>] <status> <text>``
#: (FMI 2 statuses are written ``fmi2Error``, FMI 3 ones ``Error``).
_FMU_LINE = re.compile(r"\[ecos\] \[debug\] \[(?P<source>[^\]]+)\] (?:fmi[123])?(?P<status>OK|Warning|Discard|"
                       r"Error|Fatal|Pending)\b ?(?P<text>.*)$")


class EcosError(RuntimeError):
    """ecos could not load or initialize the system, or an FMU refused its
    initialization; the message carries ecos' or the FMU's own."""


class EcosUnsupported(SspError):
    """The system has something ecos cannot run (a component run as model exchange)."""


def check_supported(system: SspSystem) -> None:
    """Refuse what ecos cannot load, naming the component."""
    for comp in system.spec.components:
        if comp.interface != "cs" or system.descriptions[comp.name].coSimulation is None:
            raise EcosUnsupported(f"component '{comp.name}' ({comp.fmu.name}) is run as model exchange: ecos runs "
                                  "co-simulation FMUs only; use --tool fmpy")


def parameter_sets(folder: Path) -> dict:
    """{component: [ParameterSet names of its inline bindings]} from the SSD in ``folder``."""
    root = ET.parse(Path(folder) / SSD_NAME).getroot()
    out = {}
    for el in root.iter(f"{{{NS['ssd']}}}Component"):
        names = [p.get("name", "") for p in el.iter(f"{{{NS['ssv']}}}ParameterSet")]
        if names:
            out[el.get("name")] = names
    return out


class _Variables:
    """Typed access to ecos' variables, ``component::variable``, through its C API."""

    def __init__(self, sim, dll, last_error):
        self._sim, self._last_error, self._byref, self._buffer = sim, last_error, byref, create_string_buffer
        self._get, self._set, self._cells = {}, {}, {}
        for kind, ctype in (("real", c_double), ("integer", c_int), ("bool", c_bool)):
            get, put = getattr(dll, f"ecos_simulation_get_{kind}"), getattr(dll, f"ecos_simulation_set_{kind}")
            get.argtypes, get.restype = [c_void_p, c_char_p, POINTER(ctype)], c_bool
            put.argtypes, put.restype = [c_void_p, c_char_p, ctype], c_bool
            self._get[kind], self._set[kind], self._cells[kind] = get, put, ctype()
        get, put = dll.ecos_simulation_get_string, dll.ecos_simulation_set_string
        get.argtypes, get.restype = [c_void_p, c_char_p, c_char_p, c_size_t], c_bool
        put.argtypes, put.restype = [c_void_p, c_char_p, c_char_p], c_bool
        self._get["string"], self._set["string"] = get, put

    @staticmethod
    def kind(fmi_type: str) -> str:
        if fmi_type in REAL_TYPES:
            return "real"
        if fmi_type in INTEGER_TYPES:
            return "integer"
        return "bool" if fmi_type == "Boolean" else "string"

    def reader(self, component: str, name: str, kind: str) -> Callable[[], object]:
        """A function that returns the variable's current value (EcosError naming it if ecos has none)."""
        key, get = f"{component}::{name}".encode(), self._get[kind]
        if kind == "string":
            def read():
                buffer = self._buffer(4096)
                if not get(self._sim, key, buffer, len(buffer)):
                    raise EcosError(f"ecos: reading {key.decode()}: {self._last_error()}")
                return buffer.value.decode("utf-8", "replace")
            return read
        cell, ref, sim = self._cells[kind], self._byref(self._cells[kind]), self._sim

        def read():
            if not get(sim, key, ref):
                raise EcosError(f"ecos: reading {key.decode()}: {self._last_error()}")
            return cell.value
        return read

    def write(self, component: str, name: str, kind: str, value) -> None:
        key = f"{component}::{name}".encode()
        if not self._set[kind](self._sim, key, value.encode() if kind == "string" else value):
            raise EcosError(f"ecos: setting {key.decode()} = {value!r}: {self._last_error()}")


def _fmu_messages(lines: list, system: SspSystem) -> list:
    """[(component, status, text)] of the FMU messages among ecos' log lines; the source
    (an instance name, or the path of the FMU ecos unpacked) is mapped to the component."""
    if not lines:
        return []
    by_file = {}
    for comp in system.spec.components:
        by_file.setdefault(Path(comp.fmu).name, []).append(comp.name)
    names = {c.name for c in system.spec.components}
    out = []
    for line in lines:
        m = _FMU_LINE.search(line)
        if m is None:
            continue
        source = m["source"]
        component = source if source in names else "/".join(by_file.get(Path(source).name, [source]))
        out.append((component, m["status"].lower(), m["text"].strip()))
    return out


def _failure(messages: list) -> Optional[tuple]:
    return next(((c, s, t) for c, s, t in messages if s in FAILED), None)


def _keep_line(line: str) -> bool:
    """What is passed on to the real stdout after a run: FMU messages and anything ecos
    says above its debug chatter (loading, initializing)."""
    return "[ecos] [debug]" not in line or _FMU_LINE.search(line) is not None


def run_ecos(system: SspSystem, stop_time: Optional[float] = None,
             progress: Optional[Callable[[int, int], None]] = None, chunk: int = 1000) -> Record:
    """Co-simulate ``system`` with ecos.

    Parameters
    ----------
    system : SspSystem
        Read (and validated) by :func:`rise_cbf.harness.ssp.reader.read_ssp`; ecos loads
        ``system.folder`` itself.
    stop_time : float, optional
        Override of the SSD's stop time.
    progress : callable, optional
        ``progress(k, n)`` every ``chunk`` steps.

    Returns
    -------
    Record
        In the fmpy engine's layout and time convention; ``logs`` holds each component's
        messages as ecos logged them.

    Raises
    ------
    EcosError
        ecos could not load or initialize the system, or an FMU refused its initialization
        (the message is the FMU's).
    ParameterMismatch
        A bound parameter reads back with another value after initialization.
    """
    check_supported(system)
    # optional dependency: only the ecos engine loads ecospy
    from ecospy import EcosSimulation
    from ecospy.lib import EcosLib, dll

    spec = system.spec
    n = step_count(spec.start_time, spec.stop_time if stop_time is None else stop_time, spec.step)
    EcosLib.set_log_level("debug")  # ecos logs the FMUs' messages at level debug only
    with StreamCapture(keep=_keep_line) as capture:
        try:
            with uri_safe_tmpdir():  # ecos extracts the FMUs there: pythonfmu 0.7 crashes under non-ASCII paths
                sim = EcosSimulation(step_size=spec.step, ssp_path=str(system.folder))
        except Exception as err:  # ecospy raises a bare Exception carrying ecos' message
            raise EcosError(f"ecos could not load {system.source}: {err}") from None
        try:
            run = _EcosRun(system, sim, _Variables(sim.sim, dll, EcosLib.get_last_error), capture)
            run.initialize(parameter_sets(system.folder), EcosLib.get_last_error)
            step = dll.ecos_simulation_step
            step.argtypes, step.restype = [c_void_p, c_size_t], c_double
            return run.steps(n, progress, chunk, step)
        finally:
            sim.free()


class _EcosRun:
    """One ecos run: its variables, the FMU messages read so far, the record."""

    def __init__(self, system: SspSystem, sim, variables: _Variables, capture: StreamCapture):
        self.system, self.sim, self.variables, self.capture = system, sim, variables, capture
        spec = system.spec
        self.logs = {c.name: [] for c in spec.components}
        self.warnings = {c.name: 0 for c in spec.components}
        self.types = {c.name: {v.name: v.type for v in system.descriptions[c.name].modelVariables}
                      for c in spec.components}
        self.read_back = {}

    def _messages(self, flush: bool = True) -> Optional[tuple]:
        """Read the FMU messages printed since the last call; the first failed one, if any
        (``flush``: :meth:`rise_cbf.harness.engines.log_capture.StreamCapture.poll`)."""
        messages = _fmu_messages(self.capture.poll(flush), self.system)
        for component, status, text in messages:
            self.logs.setdefault(component, []).append(f"[{status}] {text}")
            if status == "warning" and component in self.warnings:
                self.warnings[component] += 1
        return _failure(messages)

    def initialize(self, sets: dict, last_error: Callable[[], str]) -> None:
        """Apply the bindings (one named set by ecos, any other through its setters),
        initialize, fail on a refusal, read the parameters back."""
        spec, variables = self.system.spec, self.variables
        chosen = next(iter(sets.values()))[0] if sets else None
        for comp in spec.components:  # bindings ecos will not apply itself: those of the sets not chosen
            if comp.parameters and chosen not in sets.get(comp.name, ()):
                for name, value in comp.parameters.items():
                    variables.write(comp.name, name, variables.kind(self.types[comp.name][name]), value)
        if not self.sim.init(parameter_set=chosen):
            raise EcosError(f"ecos could not initialize {self.system.source}: {last_error()}")
        refused = self._messages()
        if refused is not None:
            component, status, text = refused
            raise EcosError(f"FMU '{component}' refused its initialization under ecos ({status}): {text}")
        for comp in spec.components:
            kinds = {name: variables.kind(self.types[comp.name][name]) for name in comp.parameters}
            # ecos 0.7.2 reads every FMI 3 String as '': those are not read back (the record shows them applied)
            bound = {name: value for name, value in comp.parameters.items()
                     if kinds[name] != "string" or self.system.fmi_version(comp.name).startswith(("1", "2"))}
            if bound:
                self.read_back[comp.name] = check_parameters(
                    comp.name, bound, lambda name, c=comp.name: variables.reader(c, name, kinds[name])())

    def steps(self, n: int, progress, chunk: int, step) -> Record:
        """Step n times (``step(sim, 1)`` is ecos' C call), reading every output after each."""
        system, spec = self.system, self.system.spec
        columns, reads, sampled, faults = [], [], [], []
        for kinds, kind in ((REAL_TYPES, "real"), (INTEGER_TYPES, "integer")):
            for comp in spec.components:
                for name in system.outputs(comp.name, kinds):
                    if kind == "integer" and name == "fault":
                        faults.append((len(columns), comp.name))
                    reads.append(self.variables.reader(comp.name, name, kind))
                    sampled.append(not comp.integrating)
                    columns.append(f"{comp.name}.{name}")
        samples = np.empty((n + 1, len(columns)))
        samples[0] = [read() for read in reads]
        grid = time_grid(spec.start_time, spec.step, n)
        wall0 = time.perf_counter()
        done, error = 0, None
        try:
            while done < n:
                now = step(self.sim.sim, 1)
                row = samples[done + 1]
                row[:] = [read() for read in reads]
                error = self._step_error(grid, done, now, row, faults)
                if error is not None:
                    break
                done += 1
                if progress is not None and (done % chunk == 0 or done == n):
                    progress(done, n)
        except KeyboardInterrupt:
            error = f"interrupted by the user at t = {grid[done]:.6g}"
        wall = time.perf_counter() - wall0
        self.sim.terminate()
        self._messages()
        if error is not None:
            lines = [f"    {component}: {line}" for component, lines in self.logs.items() for line in lines[-10:]]
            if lines:
                error += "\n  last FMU log lines (as ecos logged them):\n" + "\n".join(lines)
        rows = done  # rows 0 .. done - 1 are complete (each needs samples up to done)
        data = np.empty((rows, len(columns)))
        for col, is_sampled in enumerate(sampled):
            data[:, col] = samples[1:rows + 1, col] if is_sampled else samples[:rows, col]
        return Record(t=grid[:rows], columns=columns, data=data, completed=error is None, error=error, wall_s=wall,
                      warnings=self.warnings, logs=self.logs, parameters_read=self.read_back, stepping_loop="ecos",
                      initial=samples[0].copy() if done > 0 else None)  # sample 0: after initialization

    def _step_error(self, grid, k: int, now: float, row, faults) -> Optional[str]:
        """Why step k (from t_k) failed, or None: an FMU message of a failed status, a
        ``fault`` output other than 0, or an ecos time that did not advance to t_{k+1}."""
        at = f"t = {grid[k]:.6g}"
        failed = self._messages(flush=False)  # ecos' logger flushes every line
        if failed is not None:
            component, status, text = failed
            return f"FMU '{component}': the step at {at} failed under ecos ({status}): {text}"
        bad = [f"'{c}' fault = {int(row[col])}" for col, c in faults if row[col] != 0]
        if bad:
            return f"the step at {at} failed under ecos: {', '.join(bad)} (the controller's fault output)"
        if abs(now - grid[k + 1]) > 1e-9 * max(1.0, abs(grid[k + 1])):
            return f"ecos did not advance in the step at {at}: its time is {now!r}, expected {grid[k + 1]!r}"
        return None
