"""A fixed list of FMU variables of one type, read or written with one raw C call.

fmpy's ``getReal``/``setReal`` build ctypes arrays on every call; the master loop calls
them 10^6 times per run, so a port binds the FMU's C function to preallocated buffers
once. ``values`` is a numpy array sharing memory with the ctypes buffer the FMU reads
from and writes to. The FMI 2 and FMI 3 ports (:mod:`rise_cbf.harness.fmi.fmi2_instance`,
:mod:`rise_cbf.harness.fmi.fmi3_instance`) differ only in their types and in the call's arity (FMI 3
passes the number of values again, ``COUNTED``); a status worse than warning raises
:class:`rise_cbf.harness.fmi.errors.FmuCallError` through the instance's ``check_status``.

Elements of FMI 3 arrays (``y[2]``: :mod:`rise_cbf.harness.fmi.arrays`) cannot be read or written
alone: a port with any of them reads and writes its variables whole (one value reference
per array, ``nValues`` their total size) through a buffer of its own, and gathers the
elements into ``values`` after a read (scatters them before a write; the elements it does
not name keep their start values, or what the FMU last returned).
"""
from __future__ import annotations

import ctypes
from typing import Optional, Sequence

import numpy as np

from rise_cbf.harness.fmi.arrays import Element, start_values


class RawPort:
    """The shared part: type checks, the buffer, the bound C functions.

    Subclasses set ``PREFIX`` ('fmi2' / 'fmi3'), ``VR_TYPE`` (the value-reference ctype),
    ``COUNTED`` (whether the C calls take the number of values after the buffer, as FMI 3's
    do) and ``kind`` = (FMI type names accepted, numpy dtype, ctypes element type, C
    function suffix).
    """

    PREFIX = "fmi2"
    VR_TYPE = ctypes.c_uint
    COUNTED = False
    kind = (("Real",), np.float64, ctypes.c_double, "Real")

    def __init__(self, instance, names: Sequence[str], buffer: Optional[np.ndarray] = None):
        types, dtype, ctype, self._suffix = self.kind
        self.instance, self.names = instance, list(names)
        n = len(self.names)
        refs = [instance.variable(name) for name in self.names]
        for name, var in zip(self.names, refs):
            if var.type not in types:
                raise TypeError(f"FMU '{instance.name}': variable '{name}' is {var.type}, expected {types[0]}")
        self.values = np.zeros(n, dtype=dtype) if buffer is None else buffer
        if self.values.shape != (n,) or self.values.dtype != dtype or not self.values.flags.c_contiguous:
            raise ValueError(f"buffer: got {self.values.shape} {self.values.dtype}, expected contiguous "
                             f"{np.dtype(dtype).name} ({n},)")
        gathered = any(isinstance(var, Element) for var in refs)
        if gathered and not self.COUNTED:
            raise TypeError(f"FMU '{instance.name}': array elements need FMI 3 calls, got a {self.PREFIX} port")
        if gathered:  # whole arrays through a buffer of the port's own (module docstring)
            vrs, self._whole, self._index = _whole_variables(refs, dtype)
            self.get, self.set = self._get_gathered, self._set_gathered
            total = len(self._whole)
            self._buf = (ctype * total).from_buffer(self._whole) if total else (ctype * 0)()
        else:
            vrs, total = [var.valueReference for var in refs], n
            self._buf = (ctype * n).from_buffer(self.values) if n else (ctype * 0)()
        self._vr = (self.VR_TYPE * len(vrs))(*vrs)
        # fresh function objects without argtypes (fmpy's own carry argtypes, whose per-call
        # conversion costs ~0.5 us): every argument is passed as a ready ctypes object
        dll = instance.fmu.dll
        self._get = dll[f"{self.PREFIX}Get{self._suffix}"]
        self._set = dll[f"{self.PREFIX}Set{self._suffix}"]
        self._get.restype = self._set.restype = ctypes.c_int
        self._c = ctypes.c_void_p(instance.fmu.component)
        self._n = ctypes.c_size_t(len(vrs))
        self._args = (self._c, self._vr, self._n, self._buf) + ((ctypes.c_size_t(total),) if self.COUNTED else ())

    def get(self, t: Optional[float] = None) -> np.ndarray:
        """Read the variables into ``values`` (and return it)."""
        status = self._get(*self._args)
        if status > 1:
            self.instance.check_status(f"{self.PREFIX}Get{self._suffix}", status, t)
        return self.values

    def set(self, t: Optional[float] = None) -> None:
        """Write ``values`` to the variables."""
        status = self._set(*self._args)
        if status > 1:
            self.instance.check_status(f"{self.PREFIX}Set{self._suffix}", status, t)

    def _get_gathered(self, t: Optional[float] = None) -> np.ndarray:
        status = self._get(*self._args)
        if status > 1:
            self.instance.check_status(f"{self.PREFIX}Get{self._suffix}", status, t)
        self._whole.take(self._index, out=self.values)
        return self.values

    def _set_gathered(self, t: Optional[float] = None) -> None:
        self._whole[self._index] = self.values
        status = self._set(*self._args)
        if status > 1:
            self.instance.check_status(f"{self.PREFIX}Set{self._suffix}", status, t)


def _whole_variables(refs, dtype) -> tuple:
    """(value references, buffer of every named variable whole, position of each ref in it):
    each array once, at its start values, in the order first named."""
    offsets, vrs, starts = {}, [], []
    for var in refs:
        whole = var.array if isinstance(var, Element) else var
        if whole.valueReference in offsets:
            continue
        offsets[whole.valueReference] = len(starts)
        vrs.append(whole.valueReference)
        size = var.size if isinstance(var, Element) else 1
        starts += start_values(whole, size) if isinstance(var, Element) else [float(whole.start or 0)]
    index = [offsets[var.valueReference] + (var.index if isinstance(var, Element) else 0) for var in refs]
    return vrs, np.array(starts, dtype=dtype), np.array(index, dtype=np.intp)
