"""Tracing Python callbacks with CasADi SX symbols, for the native FMUs' generators.

Both generators use it: :mod:`rise_cbf.native_controller.generate` (a system description's callbacks)
and :mod:`rise_cbf.harness.build.native_plants` (a plant model's dynamics and ground truth). CasADi is
needed at build time only (``pip install '.[native]'``); the FMUs need nothing at run time.

* :func:`import_casadi`: the ``casadi`` module, or :class:`TraceError` saying what to install;
* :func:`trace_forms`: a callback's value on symbols, with its array arguments first as SX
  columns, then as object arrays of SX entries (what numpy-style code needs), as a dense SX
  column (:func:`to_sx`); what fails in both raises :class:`TraceError` naming the callback,
  both failures and :data:`TRACE_HINT`;
* :func:`symbolic_builtins`: while active, ``min``/``max`` in a callback's module and
  ``np.asarray``/``np.clip`` accept symbols (saturations trace).
"""
from __future__ import annotations

import builtins
import contextlib
from typing import Callable

import numpy as np


class TraceError(ValueError):
    """A callback that CasADi SX symbols cannot trace (the message says which and why)."""


#: What traces and what does not, and what to write instead: the end of every TraceError.
TRACE_HINT = ("the native generator traces the callbacks with CasADi SX symbols: numpy arithmetic, @, ufuncs "
              "(np.sin, np.tanh, np.sqrt, ...), indexing x[i], np.array([...]) of traced entries, builtin min/max, "
              "np.clip and np.asarray(x) work; Python if/while/and/or on the state or on a float parameter, "
              "float(x[i]), math.* functions and in-place writes into numpy arrays do not (write a branch as "
              "casadi.if_else(cond, a, b), or make the value a boolean parameter, which is traced per value)")


def import_casadi():
    """The ``casadi`` module (numpy ufuncs on SX give SX), or TraceError saying what to install."""
    try:  # an optional dependency: the [native] extra, build time only
        import casadi
    except ImportError:
        raise TraceError("the native FMU generators need CasADi at build time: pip install 'casadi>=3.6'") from None
    if hasattr(casadi.GlobalOptions, "setNumpyMode"):
        casadi.GlobalOptions.setNumpyMode(-1)  # legacy behaviour (numpy ufuncs on SX give SX), silently
    return casadi


def to_sx(ca, value, shape: tuple, what: str):
    """A traced callback's return value as a dense SX column of its row-major entries.

    Parameters
    ----------
    ca : module
        casadi.
    value : SX or array_like of SX and numbers
        What the callback returned.
    shape : tuple of int
        (rows, cols) expected.
    what : str
        The callback, for messages.
    """
    rows, cols = shape
    if isinstance(value, ca.SX):
        sx = value
        if sx.numel() != rows * cols:
            raise TraceError(f"{what}: got {sx.shape[0]}x{sx.shape[1]} entries, expected shape {shape}")
        if cols > 1 and sx.shape == (rows, cols):
            sx = sx.T  # column-major of the transpose = row-major
        return ca.densify(ca.reshape(sx, -1, 1))
    try:
        arr = np.asarray(value, dtype=object)
    except Exception as err:  # noqa: BLE001
        raise TraceError(f"{what}: got {type(value).__name__}, expected an array of shape {shape}: {err}") from None
    if arr.size != rows * cols:
        raise TraceError(f"{what}: got shape {arr.shape}, expected {shape}")
    entries = []
    for e in arr.reshape(-1):
        if isinstance(e, ca.SX):
            if e.numel() != 1:
                raise TraceError(f"{what}: got a {e.shape[0]}x{e.shape[1]} entry, expected scalars")
            entries.append(e)
        else:
            entries.append(ca.SX(float(e)))
    return ca.densify(ca.vertcat(*entries)) if entries else ca.SX(0, 1)


def as_objects(column) -> np.ndarray:
    """An SX column as an object array of its SX entries."""
    return np.array([column[i] for i in range(column.shape[0])], dtype=object)


def trace_forms(ca, evaluate: Callable[[bool], object], what: str, shape: tuple, arguments: str = "x"):
    """The traced value of a callback, as :func:`to_sx` gives it.

    Parameters
    ----------
    ca : module
        casadi.
    evaluate : callable
        ``evaluate(objects)`` calls the callback on symbols: its array arguments as SX
        columns (``objects`` False), else as object arrays of SX entries (:func:`as_objects`).
    what : str
        The callback, for messages ("barrier B(t, x, params)").
    shape : tuple of int
        (rows, cols) of its value.
    arguments : str
        The array arguments, for messages ("x" or "x, u").

    Raises
    ------
    TraceError
        Both forms failed (naming the callback, both errors and a Python branch on a traced
        value when that is the cause), or the value has another shape.
    """
    errors = []
    for objects in (False, True):
        try:
            value = evaluate(objects)
            return to_sx(ca, value, shape, what)
        except TraceError:
            raise
        except Exception as err:  # noqa: BLE001 - any failure is reported with its construct
            errors.append(f"{type(err).__name__}: {err}".strip().splitlines()[0][:300])
    construct = ""
    if any("truth value" in e for e in errors):
        construct = (" a Python branch on a traced value (if/while, min()/max(), sorted, 'and'/'or' on the state or "
                     "on a float parameter) needs a concrete number, which a symbol is not;")
    raise TraceError(f"cannot trace {what} with CasADi SX symbols:{construct} ({arguments} as SX columns: {errors[0]}; "
                     f"{arguments} as object arrays of SX: {errors[1]}); {TRACE_HINT}")


@contextlib.contextmanager
def symbolic_builtins(fun):
    """While active, ``min`` and ``max`` in the module of ``fun`` accept CasADi symbols
    (``casadi.fmin`` / ``fmax``, the same values as the builtins on numbers): saturations
    like ``min(max(k (v - x[0]), -U), U)`` then trace. The module's globals are restored after."""
    ca = import_casadi()
    g = getattr(fun, "__globals__", None)
    if g is None:
        yield
        return

    def make(builtin, pair):
        def sym(*args, **kwargs):
            items = list(args[0]) if len(args) == 1 and not isinstance(args[0], ca.SX) else list(args)
            if kwargs or not any(isinstance(a, (ca.SX, ca.MX)) for a in items):
                return builtin(*args, **kwargs)
            acc = items[0]
            for a in items[1:]:
                acc = pair(acc, a)
            return acc
        return sym

    saved = {name: g[name] for name in ("min", "max") if name in g}
    g["min"] = make(builtins.min, ca.fmin)
    g["max"] = make(builtins.max, ca.fmax)
    # np.asarray(x, dtype=float) of a symbol would give NaN, np.clip of one a wrong value: while
    # tracing, numpy's module attributes pass symbols through (calls from numpy's own code are
    # not affected: it binds these functions at import)
    asarray, clip = np.asarray, np.clip

    def sym_asarray(a, *args, **kwargs):
        if isinstance(a, ca.SX):
            return a
        return asarray(a, *args, **kwargs)

    def sym_clip(a, lo, hi, *args, **kwargs):
        if isinstance(a, ca.SX) and not args and not kwargs:
            return ca.fmin(ca.fmax(a, ca.SX(np.broadcast_to(lo, (a.numel(),)).reshape(-1, 1)) if np.ndim(lo)
                                    else lo), ca.SX(np.broadcast_to(hi, (a.numel(),)).reshape(-1, 1)) if np.ndim(hi)
                           else hi)
        return clip(a, lo, hi, *args, **kwargs)

    np.asarray, np.clip = sym_asarray, sym_clip
    try:
        yield
    finally:
        np.asarray, np.clip = asarray, clip
        for name in ("min", "max"):
            if name in saved:
                g[name] = saved[name]
            else:
                g.pop(name, None)


__all__ = ["TraceError", "TRACE_HINT", "import_casadi", "to_sx", "as_objects", "trace_forms", "symbolic_builtins"]
