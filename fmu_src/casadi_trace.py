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
  ``np.asarray``/``np.clip`` accept symbols (saturations trace);
* :func:`vectorized_numpy` and :func:`object_params`: a third form for numpy's vectorized
  idioms (reshape, index arrays, ``np.triu_indices``, a Jacobian written into ``np.zeros``).
"""
from __future__ import annotations

import builtins
import contextlib
import math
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


#: numpy's array constructors, made to build object arrays while a vectorized form is traced.
_CONSTRUCTORS = ("zeros", "ones", "empty", "full", "zeros_like", "ones_like", "empty_like", "full_like", "eye",
                 "identity")

#: Idioms the three forms cannot trace, recognised in their errors: (text in an error, the idiom).
IDIOMS = (
    ("has no attribute 'reshape'", "x.reshape(...) of a CasADi symbol"),
    ("has no attribute 'ravel'", ".ravel() of a CasADi symbol (a float parameter times a numpy array is an SX "
                                 "matrix, not an array)"),
    ("has no attribute 'flatten'", ".flatten() of a CasADi symbol"),
    ("NaN constant", "an in-place write of a symbol into a float numpy array (a = np.zeros(...); a[i, j] = ...)"),
    ("must be real number", "an in-place write of a symbol into a float numpy array (a = np.zeros(...); "
                            "a[i, j] = ...)"),
    ("float() argument", "an in-place write of a symbol into a float numpy array, or float() of a symbol"),
    ("truth value", "a Python branch on a traced value"),
)

#: Where the traceable form of a vectorized description is documented (the end of a vectorized failure).
VECTORIZED_DOC = "docs/native_controller.md, section 'Vectorized descriptions'"


def object_params(ca, params: dict) -> dict:
    """The parameters for the vectorized form: each SX symbol as a 1-element object array,
    so that a parameter times a numpy array stays an object array of SX entries (an SX
    scalar would make it an SX matrix, which has no ``reshape``/``ravel`` of numpy's)."""
    out = {}
    for key, value in params.items():
        if isinstance(value, ca.SX):
            box = np.empty(1, dtype=object)
            box[0] = value
            out[key] = box
        else:
            out[key] = value
    return out


@contextlib.contextmanager
def vectorized_numpy():
    """While active, numpy's array constructors (``np.zeros``, ``np.eye``, ...) build object
    arrays (of Python floats), so in-place writes of symbols into them trace: a Jacobian
    assembled from blocks or written at index arrays (``J[rows, 2 * i] = -2 * e[:, 0]``)."""
    saved = {name: getattr(np, name) for name in _CONSTRUCTORS}

    def objects(builder):
        def make(*args, **kwargs):
            kwargs.pop("dtype", None)
            out = builder(*args, **kwargs)
            return out.astype(object) if isinstance(out, np.ndarray) else out
        return make

    for name, builder in saved.items():
        setattr(np, name, objects(builder))
    try:
        yield
    finally:
        for name, builder in saved.items():
            setattr(np, name, builder)


def _has_nan_constant(sx) -> bool:
    """Whether a traced column has an entry that is the constant NaN."""
    for i in range(sx.shape[0]):
        e = sx[i]
        if e.is_constant() and math.isnan(float(e)):
            return True
    return False


def trace_forms(ca, evaluate: Callable[[bool], object], what: str, shape: tuple, arguments: str = "x",
                vectorized: bool = False):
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

    vectorized : bool
        Try a third form when both fail: ``evaluate("vectorized")``, the caller's object
        arrays with :func:`object_params` and :func:`vectorized_numpy` (numpy's vectorized
        idioms: reshape, index arrays, in-place writes into ``np.zeros``).

    Raises
    ------
    TraceError
        Every form failed (naming the callback, each error, the idioms recognised in them
        (:data:`IDIOMS`) and, for a vectorized form, :data:`VECTORIZED_DOC`), or the value
        has another shape.
    """
    errors = []
    forms = (False, True, "vectorized") if vectorized else (False, True)
    for form in forms:
        try:
            value = evaluate(form)
            if form == "vectorized" and isinstance(value, np.ndarray) and value.dtype == object:
                value = np.array([e[0] if isinstance(e, np.ndarray) and e.shape == (1,) else e
                                  for e in value.reshape(-1)], dtype=object)
            sx = to_sx(ca, value, shape, what)
            if form is not forms[-1] and _has_nan_constant(sx):
                # a symbol written into a float array becomes NaN (SX's float()): not this form
                errors.append("ValueError: a symbol became a NaN constant (an in-place write of a symbol into "
                              "a float numpy array)")
                continue
            return sx
        except TraceError:
            raise
        except Exception as err:  # noqa: BLE001 - any failure is reported with its construct
            errors.append(f"{type(err).__name__}: {err}".strip().splitlines()[0][:300])
    construct = ""
    if any("truth value" in e for e in errors):
        construct = (" a Python branch on a traced value (if/while, min()/max(), sorted, 'and'/'or' on the state or "
                     "on a float parameter) needs a concrete number, which a symbol is not;")
    idioms = [idiom for text, idiom in IDIOMS if any(text in e for e in errors) and "branch" not in idiom]
    named = f" the idiom {'; '.join(dict.fromkeys(idioms))} does not trace;" if idioms else ""
    third = f"; {arguments} as object arrays with object-array numpy constructors: {errors[2]}" if vectorized else ""
    doc = f" For numpy's vectorized idioms see {VECTORIZED_DOC}." if vectorized else ""
    raise TraceError(f"cannot trace {what} with CasADi SX symbols:{construct}{named} ({arguments} as SX columns: "
                     f"{errors[0]}; {arguments} as object arrays of SX: {errors[1]}{third}); {TRACE_HINT}.{doc}")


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
        if isinstance(a, np.ndarray) and a.dtype == object and not args and not kwargs:
            lo_b, hi_b = np.broadcast_to(lo, a.shape), np.broadcast_to(hi, a.shape)
            out = np.empty(a.shape, dtype=object)
            for idx in np.ndindex(a.shape):
                out[idx] = ca.fmin(ca.fmax(a[idx], lo_b[idx]), hi_b[idx])
            return out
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


__all__ = ["TraceError", "TRACE_HINT", "IDIOMS", "VECTORIZED_DOC", "import_casadi", "to_sx", "as_objects",
           "object_params", "vectorized_numpy", "trace_forms", "symbolic_builtins"]
