"""The parameter space of ``rise-cbf sweep``: axes, grid and random specifications, parsing.

A sweep crosses the *categories* (scenarios, controller modes, tools, FMI versions, plant
interfaces) with the points of its *axes*:

* ``grid``: the Cartesian product of every axis's value list;
* ``random``: ``samples`` draws of the axes (uniform or log-uniform ranges, or a uniform
  choice from a value list) from ``numpy.random.default_rng(seed)``; the same draws are used
  for every mode, tool, FMI version and interface, so those are compared on paired points
  (column ``sample``).

Axis names
----------
``step``, ``stop_time``
    The communication step and the horizon, s (run options).
``sensor_noise``
    The standard deviation of the sensor noise (a run option, >= 0; fmpy only: see
    :mod:`rise_cbf.harness.runs.loop_settings`). The bound form is the controller parameter
    ``bound_form`` (``--vary bound_form=floored,sampled``), or ``--bound`` for every point.
``x0``
    The whole initial state: ``x0=0.2,0.1`` is one vector, ``x0=0.2,0.1;0.3,0.1`` (or
    ``(0.2,0.1),(0.3,0.1)``) two. ``x0[i]`` (1-based) varies one component like any scalar.
``plant.NAME``
    A parameter of the plant FMU (e.g. ``plant.wind_1``).
anything else
    A parameter of the controller FMU (``beta``, ``alpha``, ``k_d``, ``d_bar``, ...), checked
    against the built FMU's model description (:func:`check_against_fmus`).

A name may be scoped to one scenario, ``robot.x0[2]=1,1.5`` or ``robot.k_p=0.5,1``: the axis
then belongs to that scenario's points only (and replaces an unscoped axis of the same name
there), which is how initial states and description-specific parameters are varied per
scenario.

Value forms
-----------
``a,b,c``
    A list (numbers, ``true``/``false``, or words such as ``floored,theorem``).
``lin:A:B:N`` / ``log:A:B:N``
    N values spaced linearly / logarithmically from A to B (grid sweeps).
``A:B`` (or ``lin:A:B``) / ``log:A:B``
    A uniform / log-uniform range (random sweeps; the count is ``--samples``).

A specification file (``--spec FILE``) is JSON (``.json``) or TOML (``.toml``), parsed as
data with :mod:`json` or :mod:`tomllib`, never executed::

    kind = "grid"
    scenarios = ["robot"]
    modes = ["rise"]
    stop_time = 2.0
    [vary]
    beta = [0, 0.5, 1]
    step = "log:5e-4:2e-3:3"
    "robot.x0" = [[-3, 1.5], [-3, 1.0]]
    alpha = {low = 4, high = 32, log = true}   # random sweeps
"""
from __future__ import annotations

import itertools
import json
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Sequence

import numpy as np
from fmpy import read_model_description

from rise_cbf.plants.plant_model import resolve_model
from rise_cbf.scenarios.library import SCENARIOS

from rise_cbf.harness.engines.tools import TOOLS
from rise_cbf.harness.runs.loop_settings import LoopSettings, SettingError
from rise_cbf.harness.runs.scenario_run import BACKENDS, FMI_VERSIONS, INTERFACES, RunOptions

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: no TOML reader in the standard library
    tomllib = None

KINDS = ("grid", "random")
MODES = ("rise", "robust", "model")
#: Axes that set run options rather than FMU parameters.
RUN_AXES = ("step", "stop_time", "sensor_noise")
#: Keys of a specification file.
SPEC_KEYS = ("kind", "scenarios", "modes", "tools", "fmi", "interfaces", "samples", "seed", "stop_time", "step",
             "bound", "sensor_noise", "noise_seed", "backend", "vary")
_X0_COMPONENT = re.compile(r"^x0\[([1-9][0-9]*)\]$")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?$")


class SpecError(ValueError):
    """A sweep specification that cannot be run (the message says what was got and expected)."""


def _finite(text: str, what: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise SpecError(f"{what}: got {text!r}, expected a number") from None
    if not math.isfinite(value):
        raise SpecError(f"{what}: got {text!r}, expected a finite number")
    return value


def _scalar(token, what: str):
    """A list element: bool, finite float or word (from CLI text or from a spec file)."""
    if isinstance(token, bool):
        return token
    if isinstance(token, (int, float)):
        return _finite(token, what)
    if not isinstance(token, str) or not token.strip():
        raise SpecError(f"{what}: got {token!r}, expected a number, true/false or a word")
    text = token.strip()
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    try:
        return _finite(text, what)
    except SpecError:
        if re.match(r"^[-+.0-9]", text) or text.lower() in ("nan", "inf", "-inf", "+inf", "infinity"):
            raise
    if not re.match(r"^[A-Za-z_][A-Za-z0-9_\-]*$", text):
        raise SpecError(f"{what}: got {text!r}, expected a number, true/false or a word")
    return text


@dataclass(frozen=True)
class Axis:
    """One varied quantity of a sweep.

    Attributes
    ----------
    name : str
        ``step``, ``stop_time``, ``x0``, ``x0[i]``, ``plant.NAME`` or a controller parameter.
    values : tuple
        The explicit values (a grid axis, or a random choice); tuples of floats for ``x0``.
    low, high : float, optional
        A range (random sweeps only).
    log : bool
        Log-uniform range (``low`` > 0).
    scenario : str, optional
        The scenario the axis is scoped to (None: every scenario).
    """

    name: str
    values: tuple = ()
    low: Optional[float] = None
    high: Optional[float] = None
    log: bool = False
    scenario: Optional[str] = None

    @property
    def is_range(self) -> bool:
        """Whether the axis is a range (drawn from) rather than a list of values."""
        return self.low is not None

    @property
    def target(self) -> str:
        """'run' (step, stop_time), 'x0' (the vector or one component), 'plant' or 'controller'."""
        if self.name in RUN_AXES:
            return "run"
        if self.name == "x0" or _X0_COMPONENT.match(self.name):
            return "x0"
        if self.name.startswith("plant."):
            return "plant"
        return "controller"

    @property
    def label(self) -> str:
        """``name``, or ``scenario.name`` for a scoped axis (unique within a spec)."""
        return self.name if self.scenario is None else f"{self.scenario}.{self.name}"

    def draw(self, rng: np.random.Generator, n: int) -> list:
        """``n`` values: uniform or log-uniform in [low, high], or uniform choices from ``values``."""
        if self.is_range:
            if self.log:
                return [float(v) for v in np.exp(rng.uniform(math.log(self.low), math.log(self.high), n))]
            return [float(v) for v in rng.uniform(self.low, self.high, n)]
        return [self.values[i] for i in rng.integers(0, len(self.values), n)]

    def to_dict(self) -> dict:
        """JSON-ready description (for ``sweep.json``)."""
        out = {"name": self.name, "scenario": self.scenario}
        if self.is_range:
            out.update(low=self.low, high=self.high, log=self.log)
        else:
            out["values"] = [list(v) if isinstance(v, tuple) else v for v in self.values]
        return out


def _split_name(name: str, what: str) -> tuple:
    """``[SCENARIO.]NAME`` -> (scenario or None, name), with the name checked for form."""
    name = name.strip()
    scenario = None
    head, dot, rest = name.partition(".")
    if dot and head in tuple(SCENARIOS):
        scenario, name = head, rest
    bare = name[len("plant."):] if name.startswith("plant.") else name
    if not name or not _NAME.match(bare):
        raise SpecError(f"{what}: got name {name!r}, expected [SCENARIO.]NAME with NAME a parameter name "
                        "(beta, x0[2], plant.wind_1, ...) and SCENARIO one of " + ", ".join(tuple(SCENARIOS)))
    if name in ("scenario", "scenarios", "mode", "modes", "tool", "tools", "fmi", "interface", "interfaces"):
        raise SpecError(f"{what}: got {name!r} as a varied parameter, expected it as --{name.rstrip('s')}s "
                        "(categories are always crossed with the axes)")
    return scenario, name


def _vector(text, what: str) -> tuple:
    if isinstance(text, str):
        parts = [p for p in text.strip().strip("()").split(",")]
    elif isinstance(text, (list, tuple)):
        parts = list(text)
    else:
        raise SpecError(f"{what}: got {text!r}, expected a vector of numbers such as 0.2,0.1")
    if not parts or any(isinstance(p, str) and not p.strip() for p in parts):
        raise SpecError(f"{what}: got {text!r}, expected a vector of numbers such as 0.2,0.1")
    return tuple(_finite(p, what) for p in parts)


def _range_or_grid(name: str, form: str, parts: list, kind: str, what: str) -> dict:
    """``lin``/``log`` forms: grid values (with a count) or a range (without)."""
    bounds = [_finite(p, what) for p in parts[:2]]
    log = form == "log"
    if log and min(bounds) <= 0:
        raise SpecError(f"{what}: got bounds {parts[0]}, {parts[1]}, expected both > 0 for a log form")
    if len(parts) == 2:
        if kind != "random":
            raise SpecError(f"{what}: got a range without a count in a grid sweep, expected "
                            f"{form}:{parts[0]}:{parts[1]}:N (or --random)")
        if bounds[1] < bounds[0]:
            raise SpecError(f"{what}: got low {parts[0]} > high {parts[1]}, expected low <= high")
        return {"low": bounds[0], "high": bounds[1], "log": log}
    if kind == "random":
        raise SpecError(f"{what}: got a count in a random sweep, expected {form}:{parts[0]}:{parts[1]} "
                        "(the number of draws is --samples)")
    try:
        count = int(parts[2])
    except ValueError:
        count = 0
    if count < 1 or str(count) != parts[2].strip():
        raise SpecError(f"{what}: got count {parts[2]!r}, expected an integer >= 1")
    values = np.geomspace(*bounds, count) if log else np.linspace(*bounds, count)
    return {"values": tuple(float(v) for v in values)}


def parse_axis(text: str, kind: str = "grid") -> Axis:
    """An axis from its command-line form ``[SCENARIO.]NAME=VALUES`` (module docstring).

    Parameters
    ----------
    text : str
        E.g. ``beta=0.5,1,2``, ``beta=log:0.1:10:9``, ``robot.x0=-3,1.5;-3,1``.
    kind : str
        'grid' or 'random' (decides whether ``lin``/``log`` forms take a count).

    Returns
    -------
    Axis

    Raises
    ------
    SpecError
        A malformed name or value, naming what was got and what is expected.
    """
    name, sep, values = text.partition("=")
    if not sep or not name.strip() or not values.strip():
        raise SpecError(f"--vary: got {text!r}, expected NAME=VALUES (e.g. beta=0.5,1,2 or beta=log:0.1:10:9)")
    return axis_from_value(name, values.strip(), kind)


def axis_from_value(name: str, value: Any, kind: str = "grid") -> Axis:
    """An axis from a name and a value as in a spec file: a list, a string form, or a
    mapping ``{low, high, log}`` (a range) / ``{start, stop, num, log}`` (a grid)."""
    if kind not in KINDS:
        raise SpecError(f"kind: got {kind!r}, expected one of {', '.join(KINDS)}")
    scenario, name = _split_name(name, "--vary")
    what = f"--vary {name}" if scenario is None else f"--vary {scenario}.{name}"
    fields_ = _axis_fields(name, value, kind, what)
    if fields_.get("values") == ():
        raise SpecError(f"{what}: got no values, expected at least one")
    axis = Axis(name=name, scenario=scenario, **fields_)
    if axis.name in RUN_AXES:
        noise = axis.name == "sensor_noise"
        for v in ([axis.low, axis.high] if axis.is_range else axis.values):
            if isinstance(v, bool) or not isinstance(v, float) or v < 0 or (v == 0 and not noise):
                raise SpecError(f"{what}: got {v!r}, expected " + ("a standard deviation >= 0" if noise else
                                                                   "a number > 0 (seconds)"))
    return axis


def _axis_fields(name: str, value: Any, kind: str, what: str) -> dict:
    if name == "x0":  # vectors: "a,b" is one, "a,b;c,d" or "(a,b),(c,d)" several; lists of lists in files
        if isinstance(value, str):
            if ":" in value:
                raise SpecError(f"{what}: got a range for the whole vector ({value!r}), expected vectors such as "
                                "0.2,0.1;0.3,0.1, or ranges per component as x0[1]=..., x0[2]=...")
            text = value.replace("),(", ";").replace("), (", ";")
            return {"values": tuple(_vector(v, what) for v in text.split(";"))}
        if isinstance(value, (list, tuple)) and value and all(isinstance(v, (list, tuple)) for v in value):
            return {"values": tuple(_vector(v, what) for v in value)}
        return {"values": (_vector(value, what),)}
    if isinstance(value, Mapping):
        return _mapping_fields(value, kind, what)
    if isinstance(value, (list, tuple)):
        return {"values": tuple(_scalar(v, what) for v in value)}
    if isinstance(value, (int, float, bool)):
        return {"values": (_scalar(value, what),)}
    if not isinstance(value, str):
        raise SpecError(f"{what}: got {value!r}, expected a list, a string form or a table")
    parts = value.split(":")
    if len(parts) > 1:
        form = parts[0].strip().lower()
        if form in ("lin", "log"):
            parts = parts[1:]
        else:
            form = "lin"
        if len(parts) not in (2, 3):
            raise SpecError(f"{what}: got {value!r}, expected lin:A:B:N, log:A:B:N (grid) or A:B, log:A:B (random)")
        return _range_or_grid(name, form, [p.strip() for p in parts], kind, what)
    return {"values": tuple(_scalar(v, what) for v in value.split(","))}


def _mapping_fields(value: Mapping, kind: str, what: str) -> dict:
    keys = set(value)
    log = value.get("log", False)
    if not isinstance(log, bool):
        raise SpecError(f"{what}: got log = {log!r}, expected true or false")
    form = "log" if log else "lin"
    if keys <= {"low", "high", "log"} and {"low", "high"} <= keys:
        return _range_or_grid("", form, [str(value["low"]), str(value["high"])], kind, what)
    if keys <= {"start", "stop", "num", "log"} and {"start", "stop", "num"} <= keys:
        return _range_or_grid("", form, [str(value["start"]), str(value["stop"]), str(value["num"])], kind, what)
    raise SpecError(f"{what}: got keys {', '.join(sorted(map(str, keys)))}, expected low, high[, log] (a range) "
                    "or start, stop, num[, log] (a grid)")


def _category(values, allowed: Sequence, what: str, convert=str) -> tuple:
    if isinstance(values, str):
        values = [v for v in values.split(",") if v.strip()]
    if isinstance(values, (int, float)) and not isinstance(values, bool):
        values = [values]
    if not isinstance(values, (list, tuple)):
        raise SpecError(f"{what}: got {values!r}, expected a comma-separated list or a list")
    out = []
    for v in values:
        try:
            item = convert(v.strip() if isinstance(v, str) else v)
        except (TypeError, ValueError):
            item = v
        if item not in allowed:
            raise SpecError(f"{what}: got {v!r}, expected one of {', '.join(map(str, allowed))}")
        if item not in out:
            out.append(item)
    if not out:
        raise SpecError(f"{what}: got no values, expected one or more of {', '.join(map(str, allowed))}")
    return tuple(out)


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs: categories crossed with the points of its axes.

    Attributes
    ----------
    scenarios : tuple of str
        Names from :data:`rise_cbf.scenarios.library.SCENARIOS`.
    kind : str
        'grid' or 'random'.
    modes : tuple of str
        Controller modes ('rise', 'robust', 'model').
    tools : tuple of str
        'fmpy', 'libcosim' (FMI 2 co-simulation only), 'ecos' (FMI 2 and 3 co-simulation).
    fmi : tuple of int
        FMI versions of the FMUs (2, 3).
    interfaces : tuple of str
        Plant interfaces ('cs'; 'me' needs FMI 3).
    axes : tuple of Axis
    samples : int
        Draws of a random sweep (>= 1; unused by a grid).
    seed : int
        Seed of a random sweep.
    stop_time, step : float, optional
        Fixed horizon and step (each scenario's own when None; an axis overrides them).
    bound : str, optional
        The controller's ``bound_form`` for every point (each scenario's own when None).
    sensor_noise : float
        Sensor noise of every point (an axis overrides it; see :mod:`rise_cbf.harness.runs.loop_settings`).
    noise_seed : int
    backend : str
        'python' or 'native': which FMUs are built on the client
        (:func:`rise_cbf.harness.runs.scenario_run.build_scenario_fmus`); a native sweep's points carry
        ``backend`` and their rows ``stepping_loop``.
    own : Scenario, optional
        The user's own description and plant FMU (``sweep --system D --plant P``,
        :func:`rise_cbf.harness.runs.own_plant.own_plant_scenario`): then the only scenario, named after
        its system, with the plant's FMI version and interface.
    """

    scenarios: tuple
    kind: str = "grid"
    modes: tuple = ("rise",)
    tools: tuple = ("fmpy",)
    fmi: tuple = (2,)
    interfaces: tuple = ("cs",)
    axes: tuple = ()
    samples: int = 0
    seed: int = 0
    stop_time: Optional[float] = None
    step: Optional[float] = None
    bound: Optional[str] = None
    sensor_noise: float = 0.0
    noise_seed: int = 0
    own: Optional[object] = None
    backend: str = "python"

    def scenario(self, name: str):
        """The :class:`rise_cbf.scenarios.scenario.Scenario` called ``name`` (the user's own, or the library's)."""
        if self.own is not None and name == self.own.name:
            return self.own
        return SCENARIOS[name]

    def __post_init__(self):
        if isinstance(self.sensor_noise, int) and not isinstance(self.sensor_noise, bool):
            object.__setattr__(self, "sensor_noise", float(self.sensor_noise))
        try:
            LoopSettings(self.bound, self.sensor_noise, self.noise_seed)
        except SettingError as err:
            raise SpecError(str(err)) from None

        if self.kind not in KINDS:
            raise SpecError(f"kind: got {self.kind!r}, expected one of {', '.join(KINDS)}")
        if self.backend not in BACKENDS:
            raise SpecError(f"backend: got {self.backend!r}, expected one of {', '.join(BACKENDS)}")
        if self.own is not None:
            if tuple(self.scenarios) != (self.own.name,):
                raise SpecError(f"scenarios: got {self.scenarios!r} with --system/--plant, expected only your own "
                                f"system {self.own.name!r}")
            for axis in self.axes:
                if axis.target == "x0":
                    raise SpecError(f"--vary {axis.label}: got an initial-state axis for your own plant, expected "
                                    "the plant's own start parameters as plant.NAME")
        else:
            object.__setattr__(self, "scenarios", _category(self.scenarios, tuple(SCENARIOS), "scenarios"))
        object.__setattr__(self, "modes", _category(self.modes, MODES, "modes"))
        object.__setattr__(self, "tools", _category(self.tools, TOOLS, "tools"))
        object.__setattr__(self, "fmi", _category(self.fmi, FMI_VERSIONS, "fmi", convert=int))
        object.__setattr__(self, "interfaces", _category(self.interfaces, INTERFACES, "interfaces"))
        for key in ("stop_time", "step"):
            value = getattr(self, key)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not math.isfinite(value) or value <= 0):
                raise SpecError(f"{key}: got {value!r}, expected a finite number > 0 (seconds)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise SpecError(f"seed: got {self.seed!r}, expected an integer >= 0")
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 0:
            raise SpecError(f"samples: got {self.samples!r}, expected an integer >= 0")
        if self.kind == "random" and self.samples < 1:
            raise SpecError(f"samples: got {self.samples}, expected an integer >= 1 for a random sweep (--samples N)")
        seen = set()
        for axis in self.axes:
            if not isinstance(axis, Axis):
                raise SpecError(f"axes: got {axis!r}, expected Axis objects")
            if axis.label in seen:
                raise SpecError(f"--vary: got {axis.label} twice, expected each parameter once")
            seen.add(axis.label)
            if axis.scenario is not None and axis.scenario not in self.scenarios:
                raise SpecError(f"--vary {axis.label}: got scenario {axis.scenario!r}, expected one of the swept "
                                f"scenarios {', '.join(self.scenarios)}")
            if axis.is_range and self.kind == "grid":
                raise SpecError(f"--vary {axis.label}: got a range in a grid sweep, expected a list or "
                                "lin:A:B:N / log:A:B:N (or --random)")
            if axis.name == "x0" and any(a.scenario == axis.scenario and _X0_COMPONENT.match(a.name)
                                         for a in self.axes):
                raise SpecError(f"--vary {axis.label}: got both the vector x0 and components x0[i], expected one")

        self.combinations()  # refuse a spec no tool can run

    def axes_for(self, scenario: str) -> list:
        """The axes of one scenario's points: unscoped ones, with scoped ones replacing them."""
        scoped = {a.name: a for a in self.axes if a.scenario == scenario}
        out = [scoped.pop(a.name, a) for a in self.axes if a.scenario is None]
        return out + list(scoped.values())

    def combinations(self) -> tuple:
        """(valid, skipped): the (mode, tool, fmi, interface) tuples the tools can run, and
        ``(combination, reason)`` for those refused (e.g. libcosim with FMI 3).

        Raises
        ------
        SpecError
            When no combination is valid.
        """
        valid, skipped = [], []
        for mode, tool, fmi, interface in itertools.product(self.modes, self.tools, self.fmi, self.interfaces):
            try:
                RunOptions(fmi=fmi, interface=interface, mode=mode, tool=tool, sensor_noise=self.sensor_noise)
                if self.own is None and interface == "me" and fmi != 3:
                    raise ValueError(f"interface 'me': got fmi {fmi}, expected fmi 3 (the library's FMI 2 plant "
                                     "FMUs are co-simulation only)")
            except ValueError as err:
                skipped.append(((mode, tool, fmi, interface), str(err)))
                continue
            valid.append((mode, tool, fmi, interface))
        if not valid:
            reasons = "; ".join(sorted({r for _, r in skipped}))
            raise SpecError(f"tools x fmi x interfaces: got no combination a tool can run ({reasons})")
        return valid, skipped

    def points(self) -> list:
        """Every point as a flat dict: ``point`` (index), ``scenario``, ``mode``, ``tool``,
        ``fmi``, ``interface``, ``sample`` (random sweeps), ``step``, ``stop_time`` (the
        scenario's when not varied or fixed) and one key per axis (its name)."""
        valid, _ = self.combinations()
        rng = np.random.default_rng(self.seed)
        draws = {}
        if self.kind == "random":  # unscoped axes first, in order, then each scenario's scoped ones
            for axis in self.axes:
                if axis.scenario is None:
                    draws[axis.label] = axis.draw(rng, self.samples)
            for scenario in self.scenarios:
                for axis in self.axes:
                    if axis.scenario == scenario:
                        draws[axis.label] = axis.draw(rng, self.samples)
        points = []
        for scenario in self.scenarios:
            sc = self.scenario(scenario)
            axes = self.axes_for(scenario)
            if self.kind == "grid":
                rows = [dict(zip([a.name for a in axes], values), sample=None)
                        for values in itertools.product(*(a.values for a in axes))]
            else:
                rows = [dict({a.name: draws[a.label][i] for a in axes}, sample=i) for i in range(self.samples)]
            for mode, tool, fmi, interface in valid:
                for row in rows:
                    point = {"point": len(points), "scenario": scenario, "mode": mode, "tool": tool, "fmi": fmi,
                             "interface": interface}
                    if self.kind == "random":
                        point["sample"] = row["sample"]
                    point["step"] = self.step or sc.step
                    point["stop_time"] = self.stop_time or sc.stop_time
                    if self.bound is not None:
                        point["bound"] = self.bound
                    if self.backend != "python":
                        point["backend"] = self.backend
                    if self.sensor_noise > 0 or any(a.name == "sensor_noise" for a in axes):
                        point["sensor_noise"] = self.sensor_noise
                        point["noise_seed"] = self.noise_seed
                    point.update({k: v for k, v in row.items() if k != "sample"})
                    points.append(point)
        return points

    def axis_names(self) -> list:
        """Column names of every axis, in axis order (each once)."""
        return list(dict.fromkeys(axis.name for axis in self.axes))

    def varied(self) -> list:
        """Column names of the axes with more than one value (or a range), in axis order."""
        out = []
        for axis in self.axes:
            if (axis.is_range or len(axis.values) > 1) and axis.name not in out:
                out.append(axis.name)
        return out

    def to_dict(self) -> dict:
        """JSON-ready description (for ``sweep.json``)."""
        return {"kind": self.kind, "scenarios": list(self.scenarios), "modes": list(self.modes),
                "tools": list(self.tools), "fmi": list(self.fmi), "interfaces": list(self.interfaces),
                "samples": self.samples if self.kind == "random" else None,
                "seed": self.seed if self.kind == "random" else None, "stop_time": self.stop_time,
                "step": self.step, "bound": self.bound, "sensor_noise": self.sensor_noise,
                "noise_seed": self.noise_seed, "backend": self.backend, "axes": [a.to_dict() for a in self.axes],
                "own": None if self.own is None else {
                    "description": str(self.own.description), "plant_fmu": str(self.own.plant_fmu),
                    "nominal_fmu": None if self.own.nominal_fmu is None else str(self.own.nominal_fmu),
                    "connect": dict(self.own.connect)}}


def read_spec_file(path: Path) -> dict:
    """The mapping of a JSON (``.json``) or TOML (``.toml``) specification file, parsed as
    data (never executed), with its keys checked against :data:`SPEC_KEYS`.

    Raises
    ------
    SpecError
        Unreadable file, other extension, syntax error, or an unknown key.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".json", ".toml"):
        raise SpecError(f"--spec: got {path.name!r}, expected a .json or .toml file")
    if suffix == ".toml" and tomllib is None:
        raise SpecError(f"--spec {path}: got a TOML file in Python {sys.version_info[0]}.{sys.version_info[1]}, "
                        "expected Python 3.11 or later for TOML (tomllib), or a .json specification")
    try:
        if suffix == ".json":
            data = json.loads(path.read_text())
        else:
            data = tomllib.loads(path.read_text())
    except OSError as err:
        raise SpecError(f"--spec {path}: got {type(err).__name__}: {err}, expected a readable file") from None
    except (json.JSONDecodeError, ValueError) as err:  # tomllib.TOMLDecodeError is a ValueError
        raise SpecError(f"--spec {path}: got a syntax error ({err}), expected valid {suffix[1:].upper()}") from None
    if not isinstance(data, dict):
        raise SpecError(f"--spec {path}: got a {type(data).__name__} at the top level, expected a table/object")
    unknown = [k for k in data if k not in SPEC_KEYS]
    if unknown:
        raise SpecError(f"--spec {path}: got key(s) {', '.join(map(repr, unknown))}, expected some of "
                        + ", ".join(SPEC_KEYS))
    if "vary" in data and not isinstance(data["vary"], dict):
        raise SpecError(f"--spec {path}: got vary = {data['vary']!r}, expected a table NAME = VALUES")
    return data


def build_spec(data: Optional[Mapping] = None, vary: Iterable[str] = (), own=None, **overrides) -> SweepSpec:
    """A :class:`SweepSpec` from a spec file's mapping, command-line ``--vary`` texts and
    option overrides (None values are ignored; ``--vary`` replaces a file axis of the
    same label).

    Parameters
    ----------
    data : mapping, optional
        As returned by :func:`read_spec_file`.
    vary : iterable of str
        ``NAME=VALUES`` texts (:func:`parse_axis`).
    own : Scenario, optional
        The user's own scenario (:attr:`SweepSpec.own`); ``scenarios`` is then its name.
    **overrides
        ``kind``, ``scenarios``, ``modes``, ``tools``, ``fmi``, ``interfaces``, ``samples``,
        ``seed``, ``stop_time``, ``step``, ``bound``, ``sensor_noise``, ``noise_seed``, ``backend``.
    """
    data = dict(data or {})
    unknown = [k for k in overrides if k not in SPEC_KEYS or k == "vary"]
    if unknown:
        raise SpecError(f"got option(s) {', '.join(unknown)}, expected some of {', '.join(SPEC_KEYS[:-1])}")
    data.update({k: v for k, v in overrides.items() if v is not None})
    kind = data.get("kind", "grid")
    if kind not in KINDS:
        raise SpecError(f"kind: got {kind!r}, expected one of {', '.join(KINDS)}")
    axes = {}
    for name, value in (data.get("vary") or {}).items():
        axis = axis_from_value(name, value, kind)
        axes[axis.label] = axis
    for text in vary:
        axis = parse_axis(text, kind)
        axes.pop(axis.label, None)
        axes[axis.label] = axis
    if own is not None:
        if "scenarios" in data and data["scenarios"] not in ((own.name,), [own.name], own.name):
            raise SpecError(f"scenarios: got {data['scenarios']!r} with --system/--plant, expected none (the sweep "
                            f"runs your own system {own.name!r})")
        data["scenarios"] = (own.name,)
    if "scenarios" not in data:
        raise SpecError(f"scenarios: got none, expected --scenarios NAME[,NAME...] (or 'scenarios' in the spec "
                        f"file) from {', '.join(tuple(SCENARIOS))}")
    fixed = {k: data[k] for k in ("modes", "tools", "fmi", "interfaces", "samples", "seed", "stop_time", "step",
                                  "bound", "sensor_noise", "noise_seed", "backend") if k in data}
    for key in ("samples", "seed", "noise_seed"):
        if key in fixed and isinstance(fixed[key], float) and fixed[key].is_integer():
            fixed[key] = int(fixed[key])
    return SweepSpec(scenarios=data["scenarios"], kind=kind, axes=tuple(axes.values()), own=own, **fixed)


@dataclass(frozen=True)
class FmuParameters:
    """The parameters of one scenario's FMUs, from their model descriptions.

    Attributes
    ----------
    controller, plant : dict
        {name: type} ('Real', 'Integer', 'Boolean', 'String', 'Float64', ...).
    n : int
        State dimension (the number of ``x0[i]`` parameters of the plant).
    """

    controller: dict
    plant: dict
    n: int = field(default=0)

    @classmethod
    def from_fmus(cls, fmus: Mapping) -> "FmuParameters":
        """Read the controller's and plant's parameters from ``fmus`` ({role: path})."""
        tables = {}
        for role in ("controller", "plant"):
            md = read_model_description(str(fmus[role]), validate=False)
            tables[role] = {v.name: v.type for v in md.modelVariables if v.causality == "parameter"}
        n = sum(1 for k in tables["plant"] if _X0_COMPONENT.match(k))
        return cls(tables["controller"], tables["plant"], n)


_REAL = ("Real", "Float64", "Float32")
_INTEGER = ("Integer", "Int32", "Int64", "Int16", "Int8", "UInt32", "UInt64", "UInt16", "UInt8")


def coerce_value(name: str, value, kind: str, rounded: bool = False):
    """``value`` as an FMU parameter of type ``kind``; SpecError when it cannot be one.

    ``rounded``: round a drawn number to the nearest integer for an Integer parameter.
    """
    what = f"parameter '{name}'"
    if kind in _REAL:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SpecError(f"{what}: got {value!r}, expected a number (a {kind} parameter)")
        return float(value)
    if kind in _INTEGER or kind == "Enumeration":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SpecError(f"{what}: got {value!r}, expected an integer (an {kind} parameter)")
        if rounded:
            return int(round(value))
        if float(value) != int(value):
            raise SpecError(f"{what}: got {value!r}, expected an integer (an {kind} parameter)")
        return int(value)
    if kind == "Boolean":
        if not isinstance(value, bool):
            raise SpecError(f"{what}: got {value!r}, expected true or false (a Boolean parameter)")
        return value
    if kind == "String":
        if not isinstance(value, str):
            raise SpecError(f"{what}: got {value!r}, expected a word (a String parameter)")
        return value
    raise SpecError(f"{what}: got type {kind}, expected a Real, Integer, Boolean or String parameter")


def check_against_fmus(spec: SweepSpec, parameters: Mapping) -> dict:
    """Check every axis against the built FMUs and coerce its values to the parameter types.

    Parameters
    ----------
    spec : SweepSpec
    parameters : mapping
        {(scenario, fmi): FmuParameters} for every swept scenario and FMI version.

    Returns
    -------
    dict
        {(scenario, axis name): callable value -> coerced value}, used when a point is
        turned into a run (:func:`point_run`).

    Raises
    ------
    SpecError
        An unknown parameter name ("got 'betta', expected one of ..."), a value of the wrong
        type, an ``x0`` of the wrong length or an ``x0[i]`` beyond the state dimension.
    """
    converters = {}
    for scenario in spec.scenarios:
        for axis in spec.axes_for(scenario):
            for fmi in spec.fmi:
                if (scenario, fmi) not in parameters:  # no runnable combination has this version
                    continue
                table = parameters[scenario, fmi]
                converters[scenario, axis.name] = _converter(axis, table, scenario, fmi)
                values = [axis.low, axis.high] if axis.is_range else list(axis.values)
                for v in values:
                    converters[scenario, axis.name](v)
    return converters


def _converter(axis: Axis, table: FmuParameters, scenario: str, fmi: int):
    where = f"scenario {scenario} (FMI {fmi})"
    if axis.target == "run":
        return float
    if axis.target == "x0":
        if axis.name == "x0":
            def vector(v):
                if len(v) != table.n:
                    raise SpecError(f"--vary {axis.label}: got {len(v)} values {v} for {where}, expected {table.n} "
                                    "(its state dimension)")
                return tuple(float(x) for x in v)
            return vector
        index = int(_X0_COMPONENT.match(axis.name).group(1))
        if index > table.n:
            raise SpecError(f"--vary {axis.label}: got component {index} for {where}, expected 1..{table.n} "
                            "(its state dimension)")
        return lambda v: coerce_value(axis.name, v, "Real")
    if axis.target == "plant":
        name, names = axis.name[len("plant."):], table.plant
        role = "plant"
    else:
        name, names = axis.name, table.controller
        role = "controller"
    if name == "mode" and role == "controller":
        raise SpecError(f"--vary {axis.label}: got the controller mode as a parameter, expected --modes")
    if name not in names:
        hint = " (initial states: x0 or x0[i])" if role == "plant" and name.startswith("x0") else ""
        allowed = sorted(n for n in names if not (role == "controller" and n == "mode"))
        raise SpecError(f"--vary {axis.label}: got {name!r}, expected a {role} parameter of {where}: one of "
                        f"{', '.join(allowed)}{hint}")
    kind = names[name]
    return lambda v: coerce_value(name, v, kind, rounded=axis.is_range)


def point_run(point: Mapping, spec: SweepSpec, converters: Mapping) -> dict:
    """What a point runs: {"x0": tuple or None, "plant": {..}, "controller": {..}} overrides,
    each value coerced by :func:`check_against_fmus`'s converters."""
    scenario = point["scenario"]
    run = {"x0": None, "plant": {}, "controller": {}}
    components = {}
    for axis in spec.axes_for(scenario):
        value = converters[scenario, axis.name](point[axis.name])
        if axis.target == "x0":
            if axis.name == "x0":
                run["x0"] = value
            else:
                components[int(_X0_COMPONENT.match(axis.name).group(1)) - 1] = value
        elif axis.target == "plant":
            run["plant"][axis.name[len("plant."):]] = value
        elif axis.target == "controller":
            run["controller"][axis.name] = value
    if spec.own is not None:  # the worker has no library entry for it: the scenario travels with the run
        run["definition"] = spec.own
    if components:
        sc = SCENARIOS[scenario]
        x0 = list(sc.x0 if sc.x0 is not None else resolve_model(sc.plant_ref).x0)
        for i, v in components.items():
            x0[i] = v
        run["x0"] = tuple(float(v) for v in x0)
    return run
