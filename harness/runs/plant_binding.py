"""How a plant FMU's variables stand for a system description's states, inputs and ground truth.

By name: the plant's outputs are named like the description's states (``state_names``),
its inputs like the description's inputs (``input_names``), and, when it has them, its
outputs ``d_true[1]`` .. ``d_true[n]`` are the ground truth of the unknown dynamics,
relative to the description's known part: xdot = f(x) + g(x) u + d_true. A plant named
otherwise gets an explicit map, ``{description name: plant variable}``, e.g. from a TOML
file (:func:`read_connect_map`)::

    # description name = plant variable
    p1 = "body.position_x"
    v1 = "command_vx"
    "d_true[1]" = "wind_x"

FMI 3 arrays (:mod:`rise_cbf.harness.fmi.arrays`) bind element by element: ``x1 = "y[1]"`` (1-based,
flattened row-major), by name too (a plant with an array output ``d_true`` of n elements
has the ground truth ``d_true[1]`` .. ``d_true[n]``). When the states (the inputs, the
ground truth) are all elements of one array, that array must have exactly n (m, n)
elements: ``got 3, expected 2``.

Every mismatch is found before anything runs and reported at once, naming the variable,
what it must be, and the plant's closest candidates.
"""
from __future__ import annotations

import difflib
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Optional, Sequence, Tuple

from rise_cbf.harness.fmi.arrays import ELEMENT, Element


class CouplingError(ValueError):
    """The controller FMU and the plant FMU do not fit together (named variables missing)."""


def ground_truth_names(n: int) -> Tuple[str, ...]:
    """``d_true[1]`` .. ``d_true[n]``: the ground-truth outputs a plant may have."""
    return tuple(f"d_true[{i + 1}]" for i in range(n))


@dataclass(frozen=True)
class PlantBinding:
    """The plant variables of one loop, in the description's order.

    Attributes
    ----------
    states : tuple of str
        Plant outputs carrying x_1 .. x_n (sent to the controller's ``state_names``).
    inputs : tuple of str
        Plant inputs receiving u_1 .. u_m (from the controller's ``input_names``).
    ground_truth : tuple of str or None
        Plant outputs carrying d_true_1 .. d_true_n; None when the plant has none (the
        verdicts then use what is measurable only).
    """

    states: Tuple[str, ...]
    inputs: Tuple[str, ...]
    ground_truth: Optional[Tuple[str, ...]] = None

    @property
    def state_names(self) -> Tuple[str, ...]:
        """The plant outputs of the states (the record's ``plant.<name>`` columns)."""
        return self.states

    @classmethod
    def identity(cls, state_names: Sequence[str], input_names: Sequence[str], ground_truth: bool = True):
        """The library's plants: every variable named as in the description."""
        return cls(tuple(state_names), tuple(input_names),
                   ground_truth_names(len(state_names)) if ground_truth else None)


def _candidates(name: str, pool: Sequence[str]) -> str:
    element = ELEMENT.match(name)
    siblings = [p for p in pool if element and p.startswith(element["base"] + "[")]
    if siblings:  # an element beyond an array: the array's elements, in order
        return ", ".join(siblings[:8]) + ("" if len(siblings) <= 8 else f", ... ({len(siblings)} in all)")
    close = difflib.get_close_matches(name, list(pool), n=3, cutoff=0.4)
    listed = close or list(pool)[:8]
    more = "" if close or len(pool) <= 8 else f", ... ({len(pool)} in all)"
    return ", ".join(listed) + more if listed else "(none)"


def resolve_binding(state_names: Sequence[str], input_names: Sequence[str], plant_variables: Mapping,
                    connect: Optional[Mapping[str, str]] = None, plant: str = "plant") -> PlantBinding:
    """Bind the description's states, inputs and ground truth to a plant's variables.

    Parameters
    ----------
    state_names, input_names : sequence of str
        The description's (the controller FMU's inputs and outputs).
    plant_variables : mapping
        ``{name: variable}`` of the plant FMU (fmpy ModelVariables: ``.causality``; FMI 3
        arrays as their elements, :func:`rise_cbf.harness.fmi.arrays.flat_variables`).
    connect : mapping, optional
        ``{description name: plant variable}`` for the names that differ.
    plant : str
        The plant's name in messages (its file name).

    Raises
    ------
    CouplingError
        Naming every missing or miscast variable and the plant's candidates, and every
        key of ``connect`` that is not a description name.
    """
    connect = dict(connect or {})
    n = len(state_names)
    truth_names = ground_truth_names(n)
    known = set(state_names) | set(input_names) | set(truth_names)
    problems = [f"--connect names '{key}', which is not a state, input or d_true[i] of the description "
                f"(expected one of {', '.join(list(state_names) + list(input_names) + list(truth_names))})"
                for key in connect if key not in known]
    outputs = [k for k, v in plant_variables.items() if v.causality == "output"]
    inputs = [k for k, v in plant_variables.items() if v.causality == "input"]

    def bind(name: str, causality: str, pool: Sequence[str], what: str) -> Optional[str]:
        target = connect.get(name, name)
        variable = plant_variables.get(target)
        mapped = f" (mapped from '{name}')" if name in connect else ""
        if variable is None:
            problems.append(f"{what} '{name}': {plant} has no {causality} '{target}'{mapped}; candidates: "
                            f"{_candidates(target, pool)}")
            return None
        if variable.causality != causality:
            problems.append(f"{what} '{name}': {plant}'s '{target}'{mapped} is {variable.causality}, expected "
                            f"{causality}; candidates: {_candidates(target, pool)}")
            return None
        if getattr(variable, "type", "Real") not in ("Real", "Float64", "Float32"):
            problems.append(f"{what} '{name}': {plant}'s '{target}' is {variable.type}, expected a Real")
            return None
        return target

    states = tuple(bind(s, "output", outputs, "state") for s in state_names)
    controls = tuple(bind(u, "input", inputs, "input") for u in input_names)
    truth = None
    given = [name for name in truth_names if connect.get(name, name) in plant_variables]
    if given or any(name in connect for name in truth_names):  # the plant has ground truth: all of it
        truth = tuple(bind(name, "output", outputs, "ground truth") for name in truth_names)
    for what, names, bound in (("states", state_names, states), ("inputs", input_names, controls),
                               ("ground truth", truth_names, truth or ())):
        problems += _vector_problem(what, names, bound, plant_variables)
    if problems:
        raise CouplingError(f"{plant} does not fit the description: " + "; ".join(problems))
    return PlantBinding(states, controls, truth)


def _vector_problem(what: str, names: Sequence[str], bound: Sequence[Optional[str]], plant_variables: Mapping) -> list:
    """[the problem] when the description's ``names`` are all bound to elements of one array
    whose size is not their number, else []."""
    elements = [plant_variables.get(b) for b in bound if b is not None]
    if not elements or len(elements) != len(names) or not all(isinstance(e, Element) for e in elements):
        return []
    arrays = {e.array.name for e in elements}
    if len(arrays) != 1 or elements[0].size == len(names):
        return []
    array = arrays.pop()
    return [f"{what}: the plant's array '{array}' got {elements[0].size} elements, expected {len(names)} "
            f"(the description's {', '.join(names)}; its size comes from the plant's dimensions and "
            f"structural parameters: --plant-set)"]


def read_connect_map(path: Path) -> dict:
    """``{description name: plant variable}`` from a TOML file: top-level ``key = "value"``
    pairs, or the same under a ``[connect]`` table.

    Raises
    ------
    ValueError
        For a file that is not TOML, or a value that is not a string.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"--connect {path}: no such file") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"--connect {path}: not valid TOML: {err}") from None
    table = data.get("connect", data) if isinstance(data.get("connect"), dict) else data
    out = {}
    for key, value in table.items():
        if not isinstance(value, str):
            raise ValueError(f"--connect {path}: '{key}' got {type(value).__name__} {value!r}, expected the name "
                             "of a plant variable (a string)")
        out[str(key)] = value
    return out
