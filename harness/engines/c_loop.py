"""The master's Gauss-Seidel stepping loop in C, for FMI 2 co-simulation components (issue 14).

:func:`run_master_c` runs a prepared :class:`rise_cbf.harness.engines.master.CoSimulation` like ``CoSimulation.run`` but
steps it in compiled code (``gs_loop.c`` beside this module, built with gcc on first use
and cached): the same FMI calls in the same order on the same ports, so the record is the
Python loop's, bit for bit, without the per-call Python and ctypes overhead (about 2/3 of
the all-native paper loop's 16 us a step). It handles the common case only: Gauss-Seidel
coupling, no sensor noise, FMI 2 components (any FMU: it calls the FMU's own functions,
native or pythonfmu); :func:`supports` says whether a master qualifies, and
:func:`run_master_c` raises ``ValueError`` otherwise, so a caller falls back to
``CoSimulation.run``. :func:`rise_cbf.harness.engines.fmpy_engine.run_fmpy` uses it when every
component is a native FMI 2 co-simulation FMU (``stepping_loop="auto"``, see there).

The loop is compiled with :func:`rise_cbf.harness.build.native_toolchain.c_compiler` (``$CC``, gcc or
cc); without one, :func:`library_problem` says so (and what to install) and
:func:`run_master_c` raises :class:`rise_cbf.harness.build.native_toolchain.NativeBuildError`.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from rise_cbf.harness.build.native_toolchain import NativeBuildError, c_compiler
from rise_cbf.harness.fmi.errors import STATUS_NAMES, FmuCallError
from rise_cbf.harness.engines.master import Record, time_grid

#: The loop's C, shipped beside this module (package data).
_SOURCE = Path(__file__).resolve().parent / "gs_loop.c"
_LIB = None
_FUNCTIONS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal", "fmi2GetInteger")


class _Comp(ctypes.Structure):
    _fields_ = [("comp", ctypes.c_void_p), ("set_real", ctypes.c_void_p), ("get_real", ctypes.c_void_p),
                ("get_int", ctypes.c_void_p), ("do_step", ctypes.c_void_p),
                ("n_in", ctypes.c_long), ("in_vr", ctypes.c_void_p), ("in_index", ctypes.c_void_p),
                ("in_values", ctypes.c_void_p),
                ("n_out", ctypes.c_long), ("out_vr", ctypes.c_void_p), ("out_first", ctypes.c_long),
                ("n_int", ctypes.c_long), ("int_vr", ctypes.c_void_p), ("int_values", ctypes.c_void_p),
                ("int_col", ctypes.c_long), ("mode", ctypes.c_int)]


def _library():
    global _LIB
    if _LIB is not None:
        return _LIB
    source = _SOURCE.read_bytes()
    tag = hashlib.sha256(source).hexdigest()[:16]
    path = Path(tempfile.gettempdir()) / f"rise_cbf_gs_loop_{os.getuid()}_{tag}.so"
    if not path.is_file():
        cc = c_compiler()  # NativeBuildError naming what to install
        part = path.with_suffix(f".{os.getpid()}.part")
        proc = subprocess.run([cc, "-O2", "-fPIC", "-shared", "-std=c99", "-o", str(part), str(_SOURCE)],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            raise NativeBuildError(f"{cc} failed building the C stepping loop:\n{proc.stderr[-3000:]}")
        os.replace(part, path)
    lib = ctypes.CDLL(str(path))
    lib.gs_run.restype = ctypes.c_long
    lib.gs_run.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p,
                           ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long,
                           ctypes.c_void_p]
    _LIB = lib
    return lib


def library_problem() -> Optional[str]:
    """None when the C loop is compiled (or can be, now), else why not (no compiler: what to install)."""
    try:
        _library()
    except (NativeBuildError, OSError) as err:
        return str(err)
    return None


def _fn(port_or_dll, name=None) -> int:
    obj = port_or_dll if name is None else port_or_dll[name]
    return ctypes.cast(obj, ctypes.c_void_p).value


def supports(master) -> Optional[str]:
    """None when :func:`run_master_c` can run ``master``, else the reason it cannot."""
    if master.coupling == "jacobi":
        return "Jacobi coupling (the C loop does Gauss-Seidel only)"
    if master.noise is not None:
        return "sensor noise"
    for c in master.components:
        fmu = getattr(c.instance, "fmu", None)
        dll = getattr(fmu, "dll", None)
        if dll is None or not all(hasattr(dll, f) for f in _FUNCTIONS) or \
                getattr(c.instance, "_do_step", None) is None:
            return f"component '{c.instance.name}' is not an FMI 2 co-simulation instance"
    for ports in (master._out_ports, master._in_ports, master._int_ports):
        for p in ports:
            if p is not None and getattr(p, "PREFIX", "") != "fmi2":
                return "a port that is not FMI 2"
    return None


def run_master_c(master, stop_time: float, step: float, start_time: float = 0.0,
                 progress: Optional[Callable[[int, int], None]] = None, progress_every: int = 2000,
                 block: int = 50_000) -> Record:
    """``master.run(stop_time, step, start_time, progress, progress_every)`` with the stepping in C.

    Raises
    ------
    ValueError
        The master does not qualify (:func:`supports`), or the arguments are invalid as for
        ``CoSimulation.run``.
    """
    reason = supports(master)
    if reason is not None:
        raise ValueError(f"the C stepping loop cannot run this system: {reason}")
    if not (step > 0.0 and np.isfinite(step)):
        raise ValueError(f"step: got {step!r}, expected a finite step > 0")
    n = int(round((stop_time - start_time) / step))
    if n < 1 or abs(n * step - (stop_time - start_time)) > 1e-9 * max(1.0, stop_time):
        raise ValueError(f"stop_time - start_time = {stop_time - start_time!r} is not a positive multiple of "
                         f"step = {step!r}")
    lib = _library()
    n_cols = len(master.columns)
    data = np.empty((n, n_cols))
    t_grid = time_grid(start_time, step, n)
    h_grid = np.ascontiguousarray(np.diff(t_grid))
    t_grid = np.ascontiguousarray(t_grid[:n])
    buffer = master._buffer
    saved = np.empty(master.n_real)
    keep = []  # arrays the structures point into
    comps = (_Comp * len(master.components))()
    order = [c.instance.name for c in master.components]
    col = master.n_real
    for i, (c, inp, idx, out, ip) in enumerate(zip(master.components, master._in_ports, master._in_index,
                                                   master._out_ports, master._int_ports)):
        s = comps[i]
        dll = c.instance.fmu.dll
        s.comp = c.instance.fmu.component
        s.set_real, s.get_real = _fn(dll, "fmi2SetReal"), _fn(dll, "fmi2GetReal")
        s.get_int, s.do_step = _fn(dll, "fmi2GetInteger"), _fn(dll, "fmi2DoStep")
        if inp is not None and len(idx):
            index = np.ascontiguousarray(idx, dtype=np.int64)
            keep.append(index)
            s.n_in, s.in_vr, s.in_index = len(index), ctypes.addressof(inp._vr), index.ctypes.data
            s.in_values = inp.values.ctypes.data
        a, b = master._slices[i]
        s.n_out, s.out_vr, s.out_first = b - a, ctypes.addressof(out._vr), a
        read_later = any(master._reads_from(j, c.instance.name) for j in range(i + 1, len(order)))
        s.mode = 0 if not c.integrating else (1 if read_later and b > a else 2)
        if ip is not None:
            s.n_int, s.int_vr, s.int_values, s.int_col = len(ip.values), ctypes.addressof(ip._vr), \
                ip.values.ctypes.data, col
            col += len(ip.values)
    fail = (ctypes.c_int * 3)()
    wall0 = time.perf_counter()
    k = 0
    error = None
    initial = None
    chunk = max(1, min(block, progress_every if progress is not None else block))
    try:
        for out in master._out_ports:
            out.get(start_time)
        initial = master.initial_values(start_time)
        while k < n:
            m = min(chunk, n - k)
            done = lib.gs_run(len(comps), ctypes.addressof(comps), m, t_grid.ctypes.data + 8 * k,
                              h_grid.ctypes.data + 8 * k, master.n_real, buffer.ctypes.data, saved.ctypes.data,
                              data.ctypes.data + 8 * n_cols * k, n_cols, ctypes.addressof(fail))
            k += done
            if done < m:
                i, what, status = fail[0], fail[1], fail[2]
                inst = master.components[i].instance
                t = float(t_grid[k])
                function = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal", "fmi2GetInteger")[what]
                raise FmuCallError(inst.name, function, STATUS_NAMES[status], t, inst.log.lines)
            if progress is not None:
                progress(k, n)
    except FmuCallError as err:
        error = str(err)
    except KeyboardInterrupt:
        error = f"interrupted by the user at t = {t_grid[min(k, n - 1)]:.6g}"
    wall = time.perf_counter() - wall0
    warnings = {c.instance.name: c.instance.log.counts.get("warning", 0) for c in master.components}
    del keep
    return Record(t=t_grid[:k], columns=list(master.columns), data=data[:k], completed=error is None,
                  error=error, wall_s=wall, warnings=warnings, stepping_loop="c", initial=initial)


__all__ = ["run_master_c", "supports", "library_problem"]
