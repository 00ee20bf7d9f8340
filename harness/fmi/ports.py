"""A fixed list of FMU variables of one type, read or written with one raw C call.

fmpy's ``getReal``/``setReal`` build ctypes arrays on every call; the master loop calls
them 10^6 times per run, so a port binds the FMU's C function to preallocated buffers
once. ``values`` is a numpy array sharing memory with the ctypes buffer the FMU reads
from and writes to. The FMI 2 and FMI 3 ports (:mod:`rise_cbf.harness.fmi.fmi2_instance`,
:mod:`rise_cbf.harness.fmi.fmi3_instance`) differ only in their types and in the call's arity (FMI 3
passes the number of values again, ``COUNTED``); a status worse than warning raises
:class:`rise_cbf.harness.fmi.errors.FmuCallError` through the instance's ``check_status``.
"""
from __future__ import annotations

import ctypes
from typing import Optional, Sequence

import numpy as np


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
        for name in self.names:
            var = instance.variable(name)
            if var.type not in types:
                raise TypeError(f"FMU '{instance.name}': variable '{name}' is {var.type}, expected {types[0]}")
        self._vr = (self.VR_TYPE * n)(*[instance.variable(nm).valueReference for nm in self.names])
        self.values = np.zeros(n, dtype=dtype) if buffer is None else buffer
        if self.values.shape != (n,) or self.values.dtype != dtype or not self.values.flags.c_contiguous:
            raise ValueError(f"buffer: got {self.values.shape} {self.values.dtype}, expected contiguous "
                             f"{np.dtype(dtype).name} ({n},)")
        self._buf = (ctype * n).from_buffer(self.values) if n else (ctype * 0)()
        # fresh function objects without argtypes (fmpy's own carry argtypes, whose per-call
        # conversion costs ~0.5 us): every argument is passed as a ready ctypes object
        dll = instance.fmu.dll
        self._get = dll[f"{self.PREFIX}Get{self._suffix}"]
        self._set = dll[f"{self.PREFIX}Set{self._suffix}"]
        self._get.restype = self._set.restype = ctypes.c_int
        self._c = ctypes.c_void_p(instance.fmu.component)
        self._n = ctypes.c_size_t(n)
        self._args = (self._c, self._vr, self._n, self._buf) + ((self._n,) if self.COUNTED else ())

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
