"""Physical units and allowed ranges of FMU variables, as data (no FMI, no dependencies).

A top-level module, not part of :mod:`rise_cbf_filter`, so that the plant models
(:class:`rise_cbf.plants.plant_model.PlantModel`) and the system descriptions
(:class:`rise_cbf.rise_cbf_filter.system.SystemDescription`) can both use it without the plant
FMUs importing the filter's dependencies (scipy, osqp). Every FMU that imports it
carries it (``rise_cbf.harness.build.plants``, ``rise_cbf.harness.build.controller``).

Units are strings in the syntax of Modelica and of FMI's ``unit`` attribute: factors
joined by ``.``, an optional signed integer exponent on each factor, at most one ``/``
and parentheses for a compound denominator, e.g. ``m``, ``m/s2``, ``N.m``, ``N.s2/m2``,
``1/s``, ``kg/(m.s)``; ``1`` is dimensionless. :func:`parse_unit` reduces one to the
exponents of the base units FMI's ``<BaseUnit>`` element knows (kg, m, s, A, K, mol, cd,
rad), which is what a model description's ``<UnitDefinitions>`` states for each unit.

Allowed ranges are :class:`Interval` records, written in the same words as the error
messages (``"> 0"``, ``">= 0"``, ``">= 0 and <= 1"``). FMI's ``min`` and ``max`` are
inclusive: an open bound (``> 0``) has no ``min`` attribute and lives in the variable's
description text only (:attr:`Interval.fmi_min`).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Optional

#: Exponent attributes of FMI's ``<BaseUnit>``, in the schema's order.
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _exps(**kw) -> tuple:
    return tuple(kw.get(b, 0) for b in BASE_UNITS)


#: Unit symbols :func:`parse_unit` knows, as base-unit exponents (SI, factor 1 only).
SYMBOLS = {
    "kg": _exps(kg=1), "m": _exps(m=1), "s": _exps(s=1), "A": _exps(A=1), "K": _exps(K=1), "mol": _exps(mol=1),
    "cd": _exps(cd=1), "rad": _exps(rad=1),
    "N": _exps(kg=1, m=1, s=-2), "J": _exps(kg=1, m=2, s=-2), "W": _exps(kg=1, m=2, s=-3),
    "Pa": _exps(kg=1, m=-1, s=-2), "Hz": _exps(s=-1), "V": _exps(kg=1, m=2, s=-3, A=-1),
}

_FACTOR = re.compile(r"([A-Za-z]+)([+-]?\d+)?")


class UnitError(ValueError):
    """A unit string or range that cannot be used, with what was got and what was expected."""


def _factors(text: str, unit: str) -> list:
    exps = [0] * len(BASE_UNITS)
    for factor in text.split("."):
        m = _FACTOR.fullmatch(factor)
        if m is None or m.group(1) not in SYMBOLS:
            raise UnitError(f"unit {unit!r}: got the factor {factor!r}, expected a symbol of {sorted(SYMBOLS)} "
                            "with an optional integer exponent (factors joined by '.')")
        power = int(m.group(2) or 1)
        for i, e in enumerate(SYMBOLS[m.group(1)]):
            exps[i] += power * e
    return exps


def parse_unit(unit: str) -> tuple:
    """The base-unit exponents of a unit string, in the order of :data:`BASE_UNITS`.

    Parameters
    ----------
    unit : str
        E.g. ``"m/s2"``, ``"N.m"``, ``"1/s"``, ``"1"``.

    Returns
    -------
    tuple of int

    Raises
    ------
    UnitError
        For an empty string, an unknown symbol or a malformed expression.
    """
    if not isinstance(unit, str) or not unit or unit != unit.strip():
        raise UnitError(f"unit: got {unit!r}, expected a non-empty unit string such as 'm/s2' without spaces")
    numerator, sep, denominator = unit.partition("/")
    if "/" in denominator or (sep and not denominator):
        raise UnitError(f"unit {unit!r}: got a malformed quotient, expected 'numerator/denominator' with one '/'")
    if numerator.startswith("(") and numerator.endswith(")"):
        numerator = numerator[1:-1]
    num = [0] * len(BASE_UNITS) if numerator == "1" else _factors(numerator, unit)
    if sep:
        if denominator.startswith("(") and denominator.endswith(")"):
            denominator = denominator[1:-1]
        elif "." in denominator:
            raise UnitError(f"unit {unit!r}: got the compound denominator {denominator!r}, expected it in "
                            f"parentheses, e.g. 'kg/(m.s)'")
        den = _factors(denominator, unit)
        num = [a - b for a, b in zip(num, den)]
    return tuple(num)


def check_unit(unit: str, what: str = "unit") -> str:
    """Return ``unit`` if :func:`parse_unit` accepts it, else raise UnitError naming ``what``."""
    try:
        parse_unit(unit)
    except UnitError as err:
        raise UnitError(f"{what}: {err}") from None
    return unit


def per_second(unit: Optional[str]) -> Optional[str]:
    """The unit of the time derivative of a quantity in ``unit`` (None stays None).

    ``m`` -> ``m/s``, ``m/s`` -> ``m/s2``, ``s`` -> ``1``, ``1`` -> ``1/s``,
    ``N.s/m`` -> ``N.s/(m.s)``.
    """
    if unit is None:
        return None
    exps = parse_unit(unit)
    m = re.fullmatch(r"(.+)/s(\d*)", unit)
    if unit == "s":
        out = "1"
    elif m:
        out = f"{m.group(1)}/s{int(m.group(2) or 1) + 1}"
    elif "/" not in unit:
        out = f"{unit}/s"
    else:
        numerator, _, denominator = unit.partition("/")
        out = f"{numerator}/({denominator.strip('()')}.s)"
    expected = tuple(e - (b == "s") for e, b in zip(exps, BASE_UNITS))
    if parse_unit(out) != expected:  # a wrong rule above, not a user error
        raise UnitError(f"per_second({unit!r}): got {out!r}, expected a unit with exponents {expected}")
    return out


_BOUND = re.compile(r"\s*(>=|<=|>|<)\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*")


@dataclass(frozen=True)
class Interval:
    """An allowed range ``lower (<|<=) value (<|<=) upper`` of a numeric parameter.

    Attributes
    ----------
    lower, upper : float or None
        Bounds; None where unbounded.
    lower_open, upper_open : bool
        Whether the bound itself is excluded (``> lower`` rather than ``>= lower``).
    """

    lower: Optional[float] = None
    upper: Optional[float] = None
    lower_open: bool = False
    upper_open: bool = False

    def __post_init__(self):
        for key in ("lower", "upper"):
            v = getattr(self, key)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
                raise UnitError(f"Interval.{key}: got {v!r}, expected a finite number or None")
        if self.lower is None and self.upper is None:
            raise UnitError("Interval: got no bound, expected a lower or an upper bound")
        if self.lower is not None and self.upper is not None and not (
                self.lower < self.upper or (self.lower == self.upper and not (self.lower_open or self.upper_open))):
            raise UnitError(f"Interval: got lower {self.lower!r} and upper {self.upper!r}, expected a nonempty range")

    @classmethod
    def parse(cls, text) -> "Interval":
        """An Interval from ``"> 0"``, ``">= 0"``, ``"< 5"``, ``">= 0 and <= 1"`` (or an Interval, returned as is)."""
        if isinstance(text, Interval):
            return text
        if not isinstance(text, str):
            raise UnitError(f"range: got {type(text).__name__} {text!r}, expected an Interval or a string like '> 0'")
        parts = text.split(" and ")
        lower = upper = None
        lower_open = upper_open = False
        for part in parts:
            m = _BOUND.fullmatch(part)
            if m is None or len(parts) > 2:
                raise UnitError(f"range: got {text!r}, expected one or two bounds like '> 0', '>= 0 and <= 1'")
            op, value = m.group(1), float(m.group(2))
            if op.startswith(">"):
                if lower is not None:
                    raise UnitError(f"range: got {text!r} with two lower bounds, expected at most one")
                lower, lower_open = value, op == ">"
            else:
                if upper is not None:
                    raise UnitError(f"range: got {text!r} with two upper bounds, expected at most one")
                upper, upper_open = value, op == "<"
        return cls(lower, upper, lower_open, upper_open)

    def text(self) -> str:
        """``"> 0"``, ``">= 0 and <= 1"``: the form :meth:`parse` reads and error messages use."""
        parts = []
        if self.lower is not None:
            parts.append(f"{'>' if self.lower_open else '>='} {self.lower:.16g}")
        if self.upper is not None:
            parts.append(f"{'<' if self.upper_open else '<='} {self.upper:.16g}")
        return " and ".join(parts)

    def contains(self, value) -> bool:
        """Whether a number lies in the range (False for NaN and non-numbers)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
            return False
        if self.lower is not None and (value <= self.lower if self.lower_open else value < self.lower):
            return False
        if self.upper is not None and (value >= self.upper if self.upper_open else value > self.upper):
            return False
        return True

    @property
    def fmi_min(self) -> Optional[float]:
        """The inclusive lower bound FMI's ``min`` can state (None for an open or missing bound)."""
        return None if self.lower_open else self.lower

    @property
    def fmi_max(self) -> Optional[float]:
        """The inclusive upper bound FMI's ``max`` can state (None for an open or missing bound)."""
        return None if self.upper_open else self.upper


def check_annotations(units, ranges, unit_names, numeric_defaults: dict, what: str) -> tuple:
    """Validate the ``units`` and ``ranges`` mappings of a model against its variable names.

    Parameters
    ----------
    units : mapping or None
        ``{name: unit string}``.
    ranges : mapping or None
        ``{parameter name: Interval or range string}``.
    unit_names : collection of str
        The names that may carry a unit.
    numeric_defaults : dict
        ``{parameter name: default value}`` of the parameters that may carry a range.
    what : str
        Prefix of error messages (e.g. ``"PlantModel 'AccPlant'"``).

    Returns
    -------
    (dict, dict)
        The units and the ranges (as Interval).

    Raises
    ------
    UnitError
        For an unknown name, a bad unit or range, or a default outside its range.
    """
    if units is not None and not hasattr(units, "items"):
        raise UnitError(f"{what} units: got {type(units).__name__}, expected a mapping name -> unit")
    if ranges is not None and not hasattr(ranges, "items"):
        raise UnitError(f"{what} ranges: got {type(ranges).__name__}, expected a mapping name -> range")
    units = dict(units or {})
    for key, unit in units.items():
        if key not in unit_names:
            raise UnitError(f"{what} units: got the name {key!r}, expected one of {sorted(unit_names)}")
        check_unit(unit, f"{what} units[{key!r}]")
    out = {}
    for key, spec in dict(ranges or {}).items():
        if key not in numeric_defaults:
            raise UnitError(f"{what} ranges: got the name {key!r}, expected a numeric parameter of "
                            f"{sorted(numeric_defaults)}")
        interval = Interval.parse(spec)
        if not interval.contains(numeric_defaults[key]):
            raise UnitError(f"{what} ranges[{key!r}]: got the default {numeric_defaults[key]!r}, "
                            f"expected it {interval.text()}")
        out[key] = interval
    return units, out


__all__ = ["BASE_UNITS", "SYMBOLS", "UnitError", "parse_unit", "check_unit", "per_second", "Interval",
           "check_annotations"]
