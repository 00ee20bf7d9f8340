"""Units and allowed ranges in the model description of a built FMU, and a checker for them.

pythonfmu 0.7's ``Real`` has no ``unit``, ``min`` or ``max``, so the builders
(:mod:`rise_cbf.harness.build.plants`, :mod:`rise_cbf.harness.build.controller`, :mod:`rise_cbf.harness.build.paper_fmus`) write
them afterwards: :func:`annotate_fmu` rewrites ``modelDescription.xml`` inside the
``.fmu`` zip, for FMI 2 and FMI 3 alike (one mechanism for both, although pythonfmu3's
``Float64`` has a ``unit``), with

* ``unit="..."`` on each Real (FMI 2) / Float64 (FMI 3) variable that has one, and a
  ``<UnitDefinitions>`` element (placed after ``ModelExchange`` / ``CoSimulation``, as
  both schemas require) with one ``<Unit>`` and its ``<BaseUnit>`` exponents per unit used;
* for a parameter with an allowed range, ``min`` / ``max`` where the bound is inclusive
  (FMI's min and max are; an open bound such as ``alpha > 1`` has none) and, always, the
  range in words at the end of its description, ``"...; allowed: > 1"``, which the
  documentation page (:mod:`rise_cbf.harness.build.documentation`) shows.

The units are data: the plant's :attr:`~rise_cbf.plants.plant_model.PlantModel.units` (and the
derived ones of :func:`rise_cbf.plants.fmu.fmi2_plant.variable_annotations`), the system
description's :attr:`~rise_cbf.rise_cbf_filter.system.SystemDescription.units` (and the derived
ones of :func:`controller_annotations`). :func:`unit_problems` checks a built FMU.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Optional

from rise_cbf.fmi_units import BASE_UNITS, Interval, UnitError, parse_unit

from rise_cbf.rise_cbf_filter.variables import entries, resolve_unit
from rise_cbf.scenarios.library import SCENARIOS

from rise_cbf.harness.fmi.output_timing import declare_sampled_outputs
import zipfile
from rise_cbf.harness.fmi.archive import replace_members
from fmpy import read_model_description

#: Allowed ranges of the controller's parameters, as :class:`rise_cbf.rise_cbf_filter.config.FilterConfig`
#: validates them: the table :data:`rise_cbf.rise_cbf_filter.variables.CONTROLLER_VARIABLES`'s.
GAIN_RANGES = {e.name: e.range for e in entries(2, causality="parameter", per=None) if e.range is not None}

#: The words :func:`annotate_fmu` puts before a range in a variable's description.
RANGE_PREFIX = "allowed: "

_REAL_TYPES = {"2.0": ("Real",), "3.0": ("Float64", "Float32")}
_BOUNDED_TYPES = {"2.0": ("Real", "Integer"),
                  "3.0": ("Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64",
                          "UInt64")}
#: Elements that precede UnitDefinitions in fmiModelDescription (FMI 2 and FMI 3 schemas).
_BEFORE_UNITS = ("ModelExchange", "CoSimulation", "ScheduledExecution")
#: Elements that follow DefaultExperiment in fmiModelDescription (FMI 2 and FMI 3 schemas).
_AFTER_EXPERIMENT = ("VendorAnnotations", "ModelVariables", "ModelStructure", "Annotations")


@dataclass(frozen=True)
class Experiment:
    """The ``DefaultExperiment`` of a model description: the run an FMU proposes to a host
    that is given none (``fmpy.simulate_fmu`` takes its stop time and step from it).

    The library's FMUs carry their scenario's (:func:`scenario_experiment`); a controller
    built from a description alone carries :data:`DEFAULT_EXPERIMENT`. The controller FMUs
    also compute their outputs at the start time with this step (docs/user_guide.md, "What a
    host sees at t0").
    """

    start_time: float = 0.0
    stop_time: float = 10.0
    step_size: float = 1e-3

    def __post_init__(self):
        values = (self.start_time, self.stop_time, self.step_size)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values) \
                or not (self.stop_time > self.start_time and self.step_size > 0.0):
            raise ValueError(f"default experiment: got start {self.start_time!r}, stop {self.stop_time!r}, step "
                             f"{self.step_size!r}, expected finite numbers with stop > start and step > 0")


#: The DefaultExperiment of an FMU built without a scenario (``rise-cbf build --system``).
DEFAULT_EXPERIMENT = Experiment()


def scenario_experiment(scenario) -> Experiment:
    """The DefaultExperiment of a library scenario's FMUs: from 0 to its stop time at its step."""
    return Experiment(0.0, float(scenario.stop_time), float(scenario.step))


def library_experiment(description=None, plant_ref: Optional[str] = None) -> Experiment:
    """The DefaultExperiment of an FMU built from a description file or a plant model: that
    of the first library scenario (:data:`rise_cbf.scenarios.library.SCENARIOS`) with this description
    or plant, else :data:`DEFAULT_EXPERIMENT` (a user's description)."""
    wanted = Path(description).resolve() if description is not None else None
    for scenario in SCENARIOS.values():
        if (wanted is not None and Path(scenario.description).resolve() == wanted) or \
                (plant_ref is not None and scenario.plant_ref == plant_ref):
            return scenario_experiment(scenario)
    return DEFAULT_EXPERIMENT


def set_default_experiment(root: ET.Element, experiment: Experiment) -> None:
    """Write ``experiment`` as the ``DefaultExperiment`` of a parsed ``fmiModelDescription``
    (FMI 2.0 or 3.0; in place, replacing one already there), where both schemas place it."""
    for old in root.findall("DefaultExperiment"):
        root.remove(old)
    children = list(root)
    position = next((i for i, child in enumerate(children) if child.tag in _AFTER_EXPERIMENT), len(children))
    root.insert(position, ET.Element("DefaultExperiment", startTime=repr(float(experiment.start_time)),
                                     stopTime=repr(float(experiment.stop_time)),
                                     stepSize=repr(float(experiment.step_size))))


def controller_annotations(system, fmi_version: int = 2) -> tuple:
    """Units and allowed ranges of the variables of a controller FMU, by variable name.

    Parameters
    ----------
    system : rise_cbf.rise_cbf_filter.system.SystemDescription
    fmi_version : int
        2 or 3 (3 adds the independent variable ``time``, in s).

    Returns
    -------
    (dict, dict)
        ``{variable name: unit}`` and ``{parameter name: rise_cbf.fmi_units.Interval}``.

    Notes
    -----
    Each entry of the table :data:`rise_cbf.rise_cbf_filter.variables.CONTROLLER_VARIABLES` states its
    unit (:func:`rise_cbf.rise_cbf_filter.variables.resolve_unit`) from the description's ``units``:
    the measured states ``x`` and ``x_hat[i]`` in the state's unit; ``d_hat[i]`` and
    ``f_hat[i]`` in the state's unit per second; ``u`` and ``u_nom`` in the input's; ``B[i]``
    and the description's parameters as given. The gains alpha, k_d and k_b are in 1/s.
    beta (the unit of d per second), d_bar, d_ub_floor and ``d_ub`` (the unit of d), and
    ``x_tilde_norm`` bound norms of vectors, so they have a unit only when every state has
    the same one; likewise ``du_norm`` needs one unit for all inputs. ``qp_residual`` and
    ``slack`` mix constraint rows of different units and have none.
    """
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version: got {fmi_version!r}, expected 2 or 3")
    given = dict(system.units)
    state_units = [given.get(s) for s in system.state_names]
    input_units = [given.get(u) for u in system.input_names]
    r = len(system.barrier_value(system.sample_center, system.params))
    labels = {"state": list(system.state_names), "input": list(system.input_names), "parameter": list(system.params),
              "barrier": [f"B[{i + 1}]" for i in range(r)]}
    units = {}
    for entry in entries(fmi_version):
        for i, (name, _) in enumerate(entry.components(labels.get(entry.per, ()))):
            unit = resolve_unit(entry.unit, state_units, input_units, i, given.get(name))
            if unit is not None:
                units[name] = unit
    ranges = dict(GAIN_RANGES)
    ranges.update(system.ranges)
    return units, ranges


def _number(value: float) -> str:
    return f"{value:.16g}"


def _unit_element(name: str) -> ET.Element:
    unit = ET.Element("Unit", name=name)
    exps = parse_unit(name)
    ET.SubElement(unit, "BaseUnit", {b: str(e) for b, e in zip(BASE_UNITS, exps) if e})
    return unit


def _variables(root: ET.Element, version: str) -> dict:
    """{name: (element with name/description, type element)} of the model description."""
    out = {}
    variables = root.find("ModelVariables")
    for var in (variables if variables is not None else []):
        if version == "2.0":
            typed = next((c for c in var if c.tag in ("Real", "Integer", "Boolean", "String", "Enumeration")), None)
            out[var.get("name")] = (var, typed)
        else:
            out[var.get("name")] = (var, var)
    return out


def annotate_model_description(xml: bytes, units: Mapping[str, str], ranges: Mapping[str, object],
                               sampled_outputs: bool = False, experiment: Optional[Experiment] = None) -> bytes:
    """The model description ``xml`` with the units and ranges written in (see the module docstring),
    for ``sampled_outputs`` the declaration of :mod:`rise_cbf.harness.fmi.output_timing`, and the
    ``DefaultExperiment`` (:class:`Experiment`; :data:`DEFAULT_EXPERIMENT` when None).

    Parameters
    ----------
    xml : bytes
        ``modelDescription.xml`` of an FMI 2.0 or 3.0 FMU.
    units : mapping
        ``{variable name: unit}``; each name must be a Real / Float variable.
    ranges : mapping
        ``{variable name: Interval or range text}``; each name must be a numeric variable
        whose start value lies in the range.

    Raises
    ------
    ValueError
        For an unknown variable, a unit on a non-real variable, an invalid unit, or a
        start value outside its range.
    """
    root = ET.fromstring(xml)
    version = root.get("fmiVersion", "")
    version = "3.0" if version.startswith("3.") else version
    if version not in _REAL_TYPES:
        raise ValueError(f"fmiVersion: got {root.get('fmiVersion')!r}, expected 2.0 or 3.0")
    variables = _variables(root, version)
    used = set()
    for name, unit in units.items():
        if name not in variables:
            raise ValueError(f"units: got the variable {name!r}, expected one of the FMU's variables "
                             f"{sorted(variables)}")
        _, typed = variables[name]
        if typed is None or typed.tag not in _REAL_TYPES[version]:
            raise ValueError(f"units[{name!r}]: got a {getattr(typed, 'tag', 'untyped')} variable, expected a "
                             f"{' or '.join(_REAL_TYPES[version])} (only real variables have units)")
        try:
            parse_unit(unit)
        except UnitError as err:
            raise ValueError(f"units[{name!r}]: {err}") from None
        typed.set("unit", unit)
        used.add(unit)
    for name, spec in ranges.items():
        if name not in variables:
            raise ValueError(f"ranges: got the variable {name!r}, expected one of the FMU's variables "
                             f"{sorted(variables)}")
        var, typed = variables[name]
        if typed is None or typed.tag not in _BOUNDED_TYPES[version]:
            raise ValueError(f"ranges[{name!r}]: got a {getattr(typed, 'tag', 'untyped')} variable, expected a "
                             "numeric one")
        interval = Interval.parse(spec)
        start = typed.get("start")
        if start is not None and not interval.contains(float(start)):
            raise ValueError(f"ranges[{name!r}]: got the start value {start}, expected it {interval.text()}")
        if interval.fmi_min is not None:
            typed.set("min", _number(interval.fmi_min))
        if interval.fmi_max is not None:
            typed.set("max", _number(interval.fmi_max))
        phrase = RANGE_PREFIX + interval.text()
        description = var.get("description") or ""
        if phrase not in description:
            var.set("description", f"{description}; {phrase}" if description else phrase)
    if used:
        definitions = root.find("UnitDefinitions")
        if definitions is None:
            definitions = ET.Element("UnitDefinitions")
            position = max([i + 1 for i, child in enumerate(root) if child.tag in _BEFORE_UNITS], default=0)
            root.insert(position, definitions)
        defined = {u.get("name") for u in definitions.findall("Unit")}
        for unit in sorted(used - defined):
            definitions.append(_unit_element(unit))
    if sampled_outputs:
        declare_sampled_outputs(root)
    set_default_experiment(root, DEFAULT_EXPERIMENT if experiment is None else experiment)
    ET.indent(root, space="\t")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def annotate_fmu(fmu_path, units: Mapping[str, str], ranges: Optional[Mapping[str, object]] = None,
                 sampled_outputs: bool = False, experiment: Optional[Experiment] = None) -> Path:
    """Write units and ranges into the ``modelDescription.xml`` of a built FMU (in place).

    Parameters
    ----------
    fmu_path : path-like
    units, ranges : mapping
        As in :func:`annotate_model_description`.
    sampled_outputs : bool
        Declare the outputs sampled at the start of each step (:mod:`rise_cbf.harness.fmi.output_timing`).
    experiment : Experiment, optional
        The ``DefaultExperiment`` (:data:`DEFAULT_EXPERIMENT` when None).

    Returns
    -------
    Path
        ``fmu_path``.
    """

    fmu_path = Path(fmu_path)
    with zipfile.ZipFile(fmu_path) as zf:
        xml = zf.read("modelDescription.xml")
    replace_members(fmu_path, {"modelDescription.xml": annotate_model_description(xml, units, ranges or {},
                                                                                    sampled_outputs, experiment)})
    return fmu_path


def _in_range(value: float, low: Optional[str], high: Optional[str]) -> bool:
    return (low is None or value >= float(low)) and (high is None or value <= float(high))


def unit_problems(fmu_path, expected_units: Optional[Mapping[str, str]] = None) -> list:
    """What is wrong with the units and ranges in an FMU's model description.

    Checks that every unit a variable uses is defined in ``<UnitDefinitions>``, that
    every defined unit's ``<BaseUnit>`` agrees with its name (where
    :func:`rise_cbf.fmi_units.parse_unit` reads the name), that ``min <= start <= max`` and
    ``min <= max``, and, given ``expected_units``, that each named variable has that unit.

    Parameters
    ----------
    fmu_path : path-like
    expected_units : mapping, optional
        ``{variable name: unit}`` that must be present.

    Returns
    -------
    list of str
        One "got ..., expected ..." line per problem; empty when there is none.
    """

    md = read_model_description(str(fmu_path), validate=False)
    definitions = {u.name: u for u in md.unitDefinitions}
    problems = []
    for name, unit in definitions.items():
        try:
            exps = parse_unit(name)
        except UnitError:
            continue  # a unit this module cannot read (another tool's): not checked
        base = unit.baseUnit
        got = tuple(int(getattr(base, b, 0) or 0) for b in BASE_UNITS) if base is not None else None
        factor = float(getattr(base, "factor", 1.0) or 1.0) if base is not None else 1.0
        offset = float(getattr(base, "offset", 0.0) or 0.0) if base is not None else 0.0
        if got != exps or factor != 1.0 or offset != 0.0:
            problems.append(f"unit {name!r}: got BaseUnit {got} (factor {factor}, offset {offset}), expected "
                            f"exponents {exps} of {BASE_UNITS} with factor 1 and offset 0")
    variables = {v.name: v for v in md.modelVariables}
    for v in md.modelVariables:
        if v.unit is not None and v.unit not in definitions:
            problems.append(f"variable {v.name!r}: got unit {v.unit!r}, expected one of the UnitDefinitions "
                            f"{sorted(definitions)}")
        if v.min is not None and v.max is not None and float(v.min) > float(v.max):
            problems.append(f"variable {v.name!r}: got min {v.min} > max {v.max}, expected min <= max")
        if v.start is not None and (v.min is not None or v.max is not None) and v.type not in ("String", "Boolean"):
            start = float(v.start)
            if not (math.isfinite(start) and _in_range(start, v.min, v.max)):
                problems.append(f"variable {v.name!r}: got start {v.start}, expected min {v.min} <= start <= "
                                f"max {v.max}")
    for name, unit in (expected_units or {}).items():
        if name not in variables:
            problems.append(f"variable {name!r}: got no such variable, expected one with unit {unit!r}")
        elif variables[name].unit != unit:
            problems.append(f"variable {name!r}: got unit {variables[name].unit!r}, expected {unit!r}")
    return problems


__all__ = ["GAIN_RANGES", "RANGE_PREFIX", "Experiment", "DEFAULT_EXPERIMENT", "scenario_experiment",
           "library_experiment", "set_default_experiment", "controller_annotations", "annotate_model_description",
           "annotate_fmu", "unit_problems"]
