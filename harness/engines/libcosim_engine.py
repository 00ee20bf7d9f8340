"""Run a system read from SSP with the Open Simulation Platform's libcosim (libcosimpy).

libcosim loads the same ``SystemStructure.ssd`` through its own SSP loader (its own
parameter bindings, connections and step). Its fixed-step algorithm is Jacobi: all
components step in parallel from the values transferred after the previous step (see
:mod:`rise_cbf.harness.engines.master`, ``coupling="jacobi"``, for the exact semantics our master
reproduces). It loads FMI 1 and 2 co-simulation FMUs only: anything else is refused
here, before libcosim sees it (an FMI 3 FMU makes it crash).

Recording: a buffered time-series observer on every Real and Integer output, read
every ``chunk`` steps. libcosim's sample of step k holds every output after k steps; the
record is put in our convention (row k at t_k: plants' outputs at t_k, sampled
components' outputs computed at t_k, i.e. libcosim's sample k + 1), so records of both
engines compare row by row.

Times are integers in nanoseconds in libcosim: a step that is not a whole number of
nanoseconds is refused.

Parameters: libcosim applies the SSD's bindings itself and drops one whose type does not
match the variable with only a warning. After the first step every bound Real and
Integer parameter is read back (a time series of it on the same observer, stopped after
the check) and compared with the binding; a mismatch stops the run with
:class:`rise_cbf.harness.fmi.parameters.ParameterMismatch` naming it. (Boolean and String ones are
not read back: the observer's time series carry Real and Integer values only, and a
last-value observer would read every variable of every FMU at every step.)
"""
from __future__ import annotations

import time
from typing import Callable, Optional

import numpy as np

from rise_cbf.harness.engines.master import Record, step_count, time_grid
from rise_cbf.harness.engines.log_capture import StreamCapture
from rise_cbf.harness.fmi.archive import uri_safe_tmpdir
from rise_cbf.harness.fmi.parameters import check_parameters
from rise_cbf.harness.ssp.reader import SspSystem, SspError

INTEGER_TYPES = ("Integer", "Enumeration")


class LibcosimError(RuntimeError):
    """libcosim failed to load or step the system; the message carries libcosim's own."""


class LibcosimUnsupported(SspError):
    """The system has something libcosim cannot run (FMI 3, model exchange, a step not in ns)."""


def to_ns(seconds: float, what: str) -> int:
    ns = int(round(seconds * 1e9))
    if abs(ns * 1e-9 - seconds) > 1e-12 * max(1.0, abs(seconds)) or (what == "step" and ns < 1):
        raise LibcosimUnsupported(f"{what}: got {seconds!r} s, expected a whole number of nanoseconds "
                                  "(libcosim counts time in integer ns)")
    return ns


def check_supported(system: SspSystem) -> None:
    """Refuse what libcosim cannot load, naming the component."""
    for comp in system.spec.components:
        version = system.fmi_version(comp.name)
        if not version.startswith("2") and not version.startswith("1"):
            raise LibcosimUnsupported(
                f"component '{comp.name}' ({comp.fmu.name}) is FMI {version}: libcosim loads FMI 1 and 2 "
                "co-simulation FMUs only; use --tool fmpy for FMI 3, or --fmi 2")
        if comp.interface != "cs" or system.descriptions[comp.name].coSimulation is None:
            raise LibcosimUnsupported(f"component '{comp.name}' ({comp.fmu.name}) is run as model exchange: "
                                      "libcosim runs co-simulation FMUs only; use --tool fmpy")


def _last_error() -> str:
    from libcosimpy._internal import get_last_error_message  # optional dependency (the libcosim engine only)

    try:
        message = get_last_error_message()
    except Exception:  # the C library may have nothing to say
        return ""
    return message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message or "")


def run_libcosim(system: SspSystem, stop_time: Optional[float] = None,
                 progress: Optional[Callable[[int, int], None]] = None, chunk: int = 5000) -> Record:
    """Co-simulate ``system`` with libcosim.

    Parameters
    ----------
    system : SspSystem
        Read (and validated) by :func:`rise_cbf.harness.ssp.reader.read_ssp`; libcosim loads
        ``system.folder`` itself.
    stop_time : float, optional
        Override of the SSD's stop time.
    progress : callable, optional
        ``progress(k, n)`` after every chunk.
    chunk : int
        Steps between reads of the observer (its buffer holds chunk + 2 samples).

    Returns
    -------
    Record
        In the fmpy engine's layout and time convention; ``logs`` is empty (libcosim
        logs FMU messages through its own logger).
    """
    check_supported(system)
    # optional dependency: only the libcosim engine loads libcosimpy
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    spec = system.spec
    stop = spec.stop_time if stop_time is None else stop_time
    step_ns = to_ns(spec.step, "step")
    n = step_count(spec.start_time, stop, spec.step)
    log_output_level(CosimLogLevel.WARNING)
    try:
        with uri_safe_tmpdir():  # libcosim extracts the FMUs there: pythonfmu 0.7 crashes under non-ASCII paths
            execution = CosimExecution.from_ssp_file(str(system.folder), step_size=step_ns)
    except AssertionError:
        raise LibcosimError(f"libcosim could not load {system.source}: {_last_error()}") from None
    observer = CosimObserver.create_time_series(buffer_size=chunk + 2)
    execution.add_observer(observer)
    bound = _observe_parameters(execution, observer, system, CosimVariableType)
    columns, reads = [], []  # reads: (column, slave index, value reference, kind, sampled)
    for kinds, vtype in ((("Real",), CosimVariableType.REAL), (INTEGER_TYPES, CosimVariableType.INTEGER)):
        for comp in spec.components:
            index = execution.slave_index_from_instance_name(comp.name)
            refs = {v.name.decode() if isinstance(v.name, bytes) else v.name: v.reference
                    for v in execution.slave_variables(index)}
            for name in system.outputs(comp.name, kinds):
                observer.start_time_series(index, refs[name], vtype)
                reads.append((len(columns), index, refs[name], vtype, not comp.integrating))
                columns.append(f"{comp.name}.{name}")
    # samples 0 .. n: row k takes sample k (plants) or k + 1 (sampled components)
    samples = np.empty((n + 1, len(columns)))
    wall0 = time.perf_counter()
    done, error = 0, None
    read_back = {}
    with FmuLogCapture() as fmu_log:
        try:
            while done < n:
                count = 1 if done == 0 else min(chunk, n - done)  # one step first: then check the parameters
                first = 0 if done == 0 else done + 1
                if not execution.step(count):
                    reason = _last_error().strip()
                    # the observer holds every step completed before the failing one
                    done = _read_samples(observer, reads, samples, first, done + count, CosimVariableType.REAL,
                                         partial=True)
                    error = (f"libcosim stopped in the step at t = {spec.start_time + done * spec.step:.6g}: "
                             f"{reason} (libcosim does not pass on the FMI status)")
                    break
                _read_samples(observer, reads, samples, first, done + count, CosimVariableType.REAL)
                if done == 0:
                    read_back = check_bindings(observer, bound, CosimVariableType)
                done += count
                if progress is not None:
                    progress(done, n)
        except KeyboardInterrupt:
            error = f"interrupted by the user at t = {spec.start_time + done * spec.step:.6g}"
    wall = time.perf_counter() - wall0
    if error is not None and fmu_log.lines:
        error += "\n  last FMU log lines (as libcosim printed them):\n" + "\n".join(
            f"    {line}" for line in fmu_log.lines[-20:])
    rows = done  # rows 0 .. done - 1 are complete (each needs samples up to done)
    data = np.empty((rows, len(columns)))
    for col, _, _, _, sampled in reads:
        data[:, col] = samples[1:rows + 1, col] if sampled else samples[:rows, col]
    t = time_grid(spec.start_time, spec.step, rows)[:rows]
    del execution  # unloads the FMUs now, not at some later garbage collection
    return Record(t=t, columns=columns, data=data, completed=error is None, error=error, wall_s=wall,
                  warnings={c.name: 0 for c in spec.components}, parameters_read=read_back,
                  initial=samples[0].copy() if done > 0 else None)  # sample 0: after initialization


def _observe_parameters(execution, observer, system: SspSystem, types) -> list:
    """Start a time series on every bound Real and Integer parameter; returns
    [(component, {name: value}, slave index, {name: (reference, variable type)})]."""
    out = []
    for comp in system.spec.components:
        kinds = {v.name: v.type for v in system.descriptions[comp.name].modelVariables}
        names = [k for k in comp.parameters if kinds.get(k) in ("Real", "Integer", "Enumeration")]
        if not names:
            continue
        index = execution.slave_index_from_instance_name(comp.name)
        refs = {v.name.decode() if isinstance(v.name, bytes) else v.name: v.reference
                for v in execution.slave_variables(index)}
        series = {k: (refs[k], types.REAL if kinds[k] == "Real" else types.INTEGER) for k in names}
        for ref, vtype in series.values():
            observer.start_time_series(index, ref, vtype)
        out.append((comp.name, {k: comp.parameters[k] for k in names}, index, series))
    return out


def check_bindings(observer, bound: list, types) -> dict:
    """Compare the parameters observed by :func:`_observe_parameters` (after the first
    step) with their bindings, then stop their time series; ParameterMismatch naming a
    difference. Returns {component: {parameter: value read}}."""
    values = {}
    for component, expected, index, series in bound:
        def read(name, index=index, series=series):
            ref, vtype = series[name]
            read_samples = (observer.time_series_real_samples if vtype == types.REAL
                            else observer.time_series_integer_samples)
            _, steps, values = read_samples(index, ref, 1, 2)
            return values[0] if len(steps) else None

        try:
            values[component] = check_parameters(component, expected, read)
        finally:
            for ref, vtype in series.values():
                observer.stop_time_series(index, ref, vtype)
    return values


def _read_samples(observer, reads, samples: np.ndarray, first: int, last: int, vtype_real,
                  partial: bool = False) -> int:
    """Copy samples first .. last (inclusive) of every observed variable into ``samples``;
    returns the last step read. With ``partial`` (after a failed step) fewer samples are
    accepted: those of the steps completed before the failure."""
    last_read = last
    for col, index, ref, vtype, _ in reads:
        read = observer.time_series_real_samples if vtype == vtype_real else observer.time_series_integer_samples
        start = first
        while start <= min(last, last_read):
            # libcosimpy trims its result by counting zero step numbers, so a read that
            # starts at step 0 loses its last sample: ask for one more, read on from there
            _, steps, values = read(index, ref, start, last - start + 2)
            steps = np.asarray(steps, dtype=np.int64)
            keep = (steps >= start) & (steps <= last)
            got = steps[keep]
            if partial and (len(got) == 0 or got[0] != start):
                last_read = start - 1
                break
            if len(got) == 0 or got[0] != start or np.any(np.diff(got) != 1):
                raise LibcosimError(f"libcosim's observer returned steps {steps[:3].tolist()}.. for variable {ref} "
                                    f"of slave {index}, expected {start}..{last}")
            samples[got, col] = np.asarray(values, dtype=float)[keep]
            start = int(got[-1]) + 1
        if partial:
            last_read = min(last_read, start - 1)
    return last_read


class FmuLogCapture(StreamCapture):
    """Collect what libcosim prints (FMU log messages come through its logger, to
    stdout, with no instance name) while a run lasts, and pass it on unchanged
    (:class:`rise_cbf.harness.engines.log_capture.StreamCapture`); the FMU lines
    (``[FMI status=...]``) are kept in ``lines``.
    """

    def __exit__(self, *exc):
        super().__exit__(*exc)
        self.lines = ["[FMI status=" + line.split("[FMI status=", 1)[1] for line in self.captured
                      if "[FMI status=" in line]
        return False
