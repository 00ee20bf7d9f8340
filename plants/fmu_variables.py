"""Registering vector variables (FMI structured names ``x[1]``, ``x[2]``, ...) on a pythonfmu slave."""
from __future__ import annotations

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Variability
from pythonfmu.variables import Real


#: pythonfmu 0.7's C++ loader drops one reference to the slave module's globals dict and to
#: every value in it on each instantiation; held references compensate (see
#: rise_cbf_filter.system_controller_fmu, which has the same guard).
_MODULE_REFS = []


def hold_module_refs(module_globals: dict) -> None:
    """Hold one reference to the module dict and its values for the next instantiation."""
    _MODULE_REFS.append((module_globals, tuple(module_globals.values())))


def register_vector(slave, name: str, owner, attribute: str, causality, description: str, size: int,
                    variability=Fmi2Variability.continuous) -> None:
    """Register ``name[1..size]`` read from (and, for inputs/parameters, written to) ``owner.attribute``.

    The attribute is looked up on every access, so the slave may rebind the array.
    Outputs get ``initial="exact"`` (fmpy validate requires it); the others a start of 0.
    """
    extra = {"initial": Fmi2Initial.exact} if causality == Fmi2Causality.output else {}
    writable = causality in (Fmi2Causality.input, Fmi2Causality.parameter)
    for i in range(size):
        getter = (lambda i=i: float(getattr(owner, attribute)[i]))
        setter = (lambda v, i=i: getattr(owner, attribute).__setitem__(i, v)) if writable else None
        if writable:
            extra["start"] = float(np.asarray(getattr(owner, attribute))[i])
        slave.register_variable(Real(f"{name}[{i + 1}]", causality=causality, variability=variability,
                                     description=f"{description}, component {i + 1}",
                                     getter=getter, setter=setter, **extra))
