"""FMI 3 array variables as scalars: element names, sizes from structural parameters.

An FMI 3 variable with ``<Dimension>`` elements is one array, read and written by one value
reference with the number of values (``nValues``) of all its elements, flattened row-major.
The harness addresses its elements as scalars, 1-based in that flattened order: ``y[1]``,
``y[2]`` ... (``A[3]`` is A's row 2, column 1 for a 2 x 2 A), in ``--connect`` maps,
``--plant-set`` (element by element, or the whole array: :func:`expand_array_settings`), SSP
connectors and parameter bindings, and the record's columns.

A dimension is either fixed (``<Dimension start="3"/>``) or the value of a structural
parameter (``<Dimension valueReference="2"/>``, causality ``structuralParameter``), which a
host sets in configuration mode (:meth:`rise_cbf.harness.fmi.access.FmuAccess._configure`). Sizes are
computed here from the structural parameters' start values and the values to be set
(:func:`array_shapes`), so every element name is checked before anything is instantiated.

Nothing here calls an FMU: it reads model descriptions (fmpy ModelDescription).
"""
from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from typing import Mapping, Optional

#: ``name[i]``: an element of an array (1-based, flattened).
ELEMENT = re.compile(r"^(?P<base>.+)\[(?P<index>[0-9]+)\]$")
#: The causality of structural parameters (FMI 3).
STRUCTURAL = "structuralParameter"


@dataclass(frozen=True)
class Element:
    """One element of an array variable, seen as a scalar variable.

    Attributes
    ----------
    name : str
        ``<array>[<i>]``, 1-based in the flattened (row-major) order.
    array : object
        The fmpy ModelVariable of the whole array.
    index : int
        0-based position in the flattened array.
    size : int
        The array's number of elements.
    """

    name: str
    array: object
    index: int
    size: int

    @property
    def causality(self) -> str:
        return self.array.causality

    @property
    def variability(self) -> str:
        return self.array.variability

    @property
    def type(self) -> str:
        return self.array.type

    @property
    def valueReference(self) -> int:  # noqa: N802 - fmpy's attribute name
        return self.array.valueReference


def is_array(variable) -> bool:
    """Whether an fmpy ModelVariable has dimensions (FMI 3 arrays)."""
    return bool(getattr(variable, "dimensions", None))


def structural_parameters(md) -> dict:
    """{name: variable} of the model description's structural parameters."""
    return {v.name: v for v in md.modelVariables if v.causality == STRUCTURAL}


def _integer(text, what: str) -> int:
    try:
        number = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: got {text!r}, expected a whole number >= 0") from None
    if not number.is_integer() or number < 0:
        raise ValueError(f"{what}: got {text!r}, expected a whole number >= 0")
    return int(number)


def array_shapes(md, structural: Optional[Mapping] = None) -> dict:
    """{name: shape} of every array variable of ``md``, with the structural parameters at
    ``structural`` ({name: value}, the values a host sets) or else their start values.

    Raises
    ------
    ValueError
        A dimension that names no variable, or a size that is not a whole number >= 0.
    """
    structural = dict(structural or {})
    by_vr = {v.valueReference: v for v in md.modelVariables}
    shapes = {}
    for v in md.modelVariables:
        if not is_array(v):
            continue
        shape = []
        for d in v.dimensions:
            if d.start is not None:
                shape.append(_integer(d.start, f"variable '{v.name}': dimension start"))
                continue
            size = by_vr.get(d.valueReference)
            if size is None:
                raise ValueError(f"variable '{v.name}': got a dimension valueReference {d.valueReference}, expected "
                                 "the value reference of a structural parameter or constant")
            value = structural.get(size.name, size.start)
            shape.append(_integer(value, f"variable '{v.name}': dimension {size.name}"))
        shapes[v.name] = tuple(shape)
    return shapes


def size_of(shape) -> int:
    """The number of elements of an array of ``shape``."""
    return int(math.prod(shape))


def count_elements(md, unknowns, structural: Optional[Mapping] = None) -> int:
    """The number of scalars in ``unknowns`` (fmpy Unknowns of ``md``'s model structure, e.g.
    its derivatives), arrays counted at the sizes of :func:`array_shapes`."""
    shapes = array_shapes(md, structural)
    return sum(size_of(shapes[u.variable.name]) if is_array(u.variable) else 1 for u in unknowns)


def flat_variables(md, structural: Optional[Mapping] = None) -> dict:
    """{name: variable} of ``md`` with every array replaced by its elements
    (:class:`Element`, named ``<array>[<i>]``) at the sizes of :func:`array_shapes`; a scalar
    variable named like an element (FMI 2's ``x[1]``) stays as it is."""
    shapes = array_shapes(md, structural)
    out = {}
    for v in md.modelVariables:
        if not is_array(v):
            out[v.name] = v
            continue
        n = size_of(shapes[v.name])
        for i in range(n):
            name = f"{v.name}[{i + 1}]"
            out.setdefault(name, Element(name, v, i, n))
    return out


def describe_shape(md, variable, shapes: Mapping) -> str:
    """``'2 x 2 (n x n)'``: an array's shape and where its sizes come from."""
    shape = shapes[variable.name]
    by_vr = {v.valueReference: v.name for v in md.modelVariables}
    names = [str(d.start) if d.start is not None else by_vr.get(d.valueReference, "?") for d in variable.dimensions]
    text = " x ".join(str(s) for s in shape)
    return text if all(d.start is not None for d in variable.dimensions) else f"{text} ({' x '.join(names)})"


def start_values(variable, size: int) -> list:
    """The start values of an array (its ``start`` attribute, space-separated), or zeros."""
    text = getattr(variable, "start", None)
    if text in (None, ""):
        return [0.0] * size
    parts = str(text).split()
    if len(parts) == 1:
        parts = parts * size
    if len(parts) != size:
        return [0.0] * size  # the start was for other sizes (a structural parameter was changed)
    return [float(p) for p in parts]


def parse_array(text: str, what: str) -> list:
    """The numbers of an array setting: ``"0 1 -2 -0.6"`` (spaces or commas) or a TOML array
    ``"[0, 1, -2, -0.6]"``."""
    text = text.strip()
    if text.startswith("["):
        try:
            values = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"{what}: got {text!r}, expected a TOML array of numbers ({err})") from None
        flat = []

        def walk(item):
            if isinstance(item, list):
                for x in item:
                    walk(x)
            else:
                flat.append(item)

        walk(values)
        return flat
    return [p for p in re.split(r"[\s,]+", text) if p]


def expand_array_settings(raw: Mapping, md, option: str = "--plant-set") -> dict:
    """``raw`` ({name: text or value}) with every whole-array setting (``A="0 1 -2 -0.6"``)
    replaced by its elements (``A[1]`` .. ``A[4]``), sized by the structural parameters of
    ``raw`` (or their starts); element settings (``A[2]=1``) are checked against the sizes.

    Raises
    ------
    ValueError
        ``got 3 values, expected 4 (A is 2 x 2 (n x n))``, an element beyond the array, or
        a structural size that is not a whole number.
    """
    variables = {v.name: v for v in md.modelVariables}
    structural = {k: v for k, v in raw.items() if k in variables and variables[k].causality == STRUCTURAL}
    try:
        shapes = array_shapes(md, {k: _integer(v, f"{option} {k}") for k, v in structural.items()})
    except ValueError as err:
        raise ValueError(str(err)) from None
    out = {}
    for name, value in raw.items():
        var = variables.get(name)
        if var is not None and is_array(var):
            n = size_of(shapes[name])
            values = value if isinstance(value, (list, tuple)) else parse_array(str(value), f"{option} {name}")
            if len(values) != n:
                raise ValueError(f"{option} {name}: got {len(values)} values, expected {n} ({name} is "
                                 f"{describe_shape(md, var, shapes)})")
            out.update({f"{name}[{i + 1}]": x for i, x in enumerate(values)})
            continue
        match = ELEMENT.match(name)
        if var is None and match and match["base"] in variables and is_array(variables[match["base"]]):
            base = variables[match["base"]]
            n = size_of(shapes[base.name])
            if not 1 <= int(match["index"]) <= n:
                raise ValueError(f"{option} {name}: got element {match['index']}, expected 1 .. {n} ({base.name} is "
                                 f"{describe_shape(md, base, shapes)})")
        out[name] = value
    return out
