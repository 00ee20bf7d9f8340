"""The FMU kinds of the host-safety suite: one table for both backends.

A kind is one FMU the project builds, named as the suite reports it. The ``python``
backend is the pythonfmu (FMI 2) / pythonfmu3 (FMI 3) FMUs, the ``native`` one the C FMUs
of issue 14 (no Python at run time). What a host needs to drive a kind (its String
parameter, a refused parameter value, good inputs, the input to make NaN) depends on its
role only, not on its backend: the native FMUs have the variables of the Python ones.

Tests parametrize ``name`` with :func:`kind_names` and take the built kind from the
``kind`` fixture (``conftest.py``), which builds only the backend the name belongs to.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple, Optional

PYTHON, NATIVE = "python", "native"
BACKENDS = (PYTHON, NATIVE)


class Row(NamedTuple):
    backend: str
    fmi: int
    role: str


#: name -> (backend, FMI version, role), in the order the suite reports them.
KINDS = {
    "controller-fmi2": Row(PYTHON, 2, "controller"),
    "controller-fmi3": Row(PYTHON, 3, "controller"),
    "plant-fmi2": Row(PYTHON, 2, "plant"),
    "plant-fmi3": Row(PYTHON, 3, "plant"),
    "tracker-fmi2": Row(PYTHON, 2, "tracker"),
    "native-controller-fmi2": Row(NATIVE, 2, "controller"),
    "native-controller-fmi3": Row(NATIVE, 3, "controller"),
    "native-plant-fmi2": Row(NATIVE, 2, "plant"),
    "native-tracker-fmi2": Row(NATIVE, 2, "tracker"),
}

#: role -> how a host drives it (the fields of :class:`Kind` below).
ROLES = {
    "controller": dict(string="mode", bad=("alpha", 0.5), nan_input="x[1]",
                       inputs={"x[1]": 0.1, "x[2]": -0.1, "u_nom[1]": 0.5, "u_nom[2]": 0.0}),
    "plant": dict(string="integrator", bad=("integrator", "bogus"), nan_input="u[1]",
                  inputs={"u[1]": 0.1, "u[2]": 0.0}),
    "tracker": dict(string=None, bad=("gain", -1.0), nan_input="x[1]", inputs={"x[1]": 0.1, "x[2]": 0.0}),
}


def kind_names(backend: Optional[str] = None, fmi: Optional[int] = None, role: Optional[str] = None,
               string: Optional[bool] = None) -> tuple:
    """The names of :data:`KINDS` that match every given criterion (``string``: whether the
    kind has a String parameter), in table order."""
    return tuple(name for name, row in KINDS.items()
                 if backend in (None, row.backend) and fmi in (None, row.fmi) and role in (None, row.role)
                 and string in (None, ROLES[row.role]["string"] is not None))


@dataclass(frozen=True)
class Kind:
    """One built FMU kind: where its FMU is and how a host drives it.

    Attributes
    ----------
    name : str
        A key of :data:`KINDS`: ``controller-fmi2``, ``native-plant-fmi2``, ...
    path : Path
    backend : str
        'python' or 'native'.
    fmi : int
    role : str
        'controller', 'plant' or 'tracker'.
    string : str or None
        A String parameter (user text the FMU echoes in its messages), if it has one.
    bad : tuple
        ``(parameter, value)`` refused at initialization.
    inputs : dict
        Good input values for a run.
    nan_input : str
        The input to make NaN for a refused step.
    """

    name: str
    path: Path
    backend: str
    fmi: int
    role: str
    string: Optional[str]
    bad: tuple
    inputs: dict = field(default_factory=dict)
    nan_input: str = ""

    @classmethod
    def of(cls, name: str, path: Path) -> "Kind":
        """The kind ``name`` of :data:`KINDS`, built at ``path``."""
        row = KINDS[name]
        return cls(name, Path(path), row.backend, row.fmi, row.role, **ROLES[row.role])

    def spec(self) -> str:
        """The child's ``sys.argv[1]``: what it needs to know about the kind, as JSON."""
        return json.dumps({"fmu": str(self.path), "backend": self.backend, "fmi": self.fmi, "role": self.role,
                           "string": self.string, "bad": list(self.bad), "inputs": self.inputs,
                           "nan_input": self.nan_input})
