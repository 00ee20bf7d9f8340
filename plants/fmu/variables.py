"""Registering vector variables (FMI structured names ``x[1]``, ``x[2]``, ...) on a pythonfmu slave."""
from __future__ import annotations

import ctypes

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu.variables import Real


#: pythonfmu 0.7's C++ loader drops one reference to the slave module's globals dict and to
#: every value in it on each instantiation; extra references compensate (see
#: rise_cbf.rise_cbf_fmu.pythonfmu_guard, which has the same guard).
_incref = ctypes.pythonapi.Py_IncRef
_incref.argtypes = [ctypes.py_object]
_incref.restype = None


def hold_module_refs(module_globals: dict) -> None:
    """One extra reference to the module dict and to each of its values (Py_IncRef)."""
    _incref(module_globals)
    for value in list(module_globals.values()):
        _incref(value)


def register_vector(slave, name: str, owner, attribute: str, causality, description: str, size: int,
                    variability=Fmi2Variability.continuous) -> None:
    """Register ``name[1..size]`` read from (and, for inputs/parameters, written to) ``owner.attribute``.

    The attribute is looked up on every access, so the slave may rebind the array.
    Outputs get ``initial="exact"`` (fmpy validate requires it); the others a start of 0.
    """
    extra = {"initial": Fmi2Initial.exact} if causality == Fmi2Causality.output else {}
    writable = causality in (Fmi2Causality.input, Fmi2Causality.parameter)
    slots = slave.__dict__.setdefault("_vector_slots", {})
    for i in range(size):
        getter = (lambda i=i: float(getattr(owner, attribute)[i]))
        setter = (lambda v, i=i: getattr(owner, attribute).__setitem__(i, v)) if writable else None
        if writable:
            extra["start"] = float(np.asarray(getattr(owner, attribute))[i])
        var = Real(f"{name}[{i + 1}]", causality=causality, variability=variability,
                   description=f"{description}, component {i + 1}", getter=getter, setter=setter, **extra)
        slave.register_variable(var)
        slots[var.value_reference] = (owner, attribute, i, size, writable)


# --- vectorised get/set for slaves whose Real variables are vectors (register_vector) ----
# pythonfmu's Fmi2Slave.get_real calls one getter lambda per variable. A slave class
# assigns ``get_real = vector_get_real`` and ``set_real = vector_set_real``: a list of
# value references that covers whole vectors, in order, is then read with one
# ``tolist()`` per vector (written with one slice assignment); the values are the same
# (float(a[i]) == a.tolist()[i]). Any other list goes through pythonfmu's own methods.


def _vector_plan(slave, vrs, for_set: bool):
    """[(owner, attribute), ...] if ``vrs`` is a run of whole vectors in order, else None."""
    slots = slave.__dict__.get("_vector_slots")
    if not slots:
        return None
    plan, k = [], 0
    vrs = list(vrs)
    while k < len(vrs):
        slot = slots.get(vrs[k])
        if slot is None:
            return None
        owner, attribute, i, size, writable = slot
        if i != 0 or (for_set and not writable) or len(vrs) < k + size:
            return None
        for j in range(1, size):
            if slots.get(vrs[k + j]) != (owner, attribute, j, size, writable):
                return None
        plan.append((owner, attribute))
        k += size
    return plan


def _cached_plan(self, vrs, for_set: bool):
    """The plan for this list of value references, made once per instance and list."""
    cache = self.__dict__.setdefault("_vector_set_plans" if for_set else "_vector_get_plans", {})
    key = tuple(vrs)
    plan = cache.get(key, False)
    if plan is False:
        plan = cache[key] = _vector_plan(self, vrs, for_set=for_set)
    return plan


def vector_get_real(self, vrs):
    """Fmi2Slave.get_real with one ``tolist()`` per whole vector (see above)."""
    plan = _cached_plan(self, vrs, for_set=False)
    if plan is None:
        return Fmi2Slave.get_real(self, vrs)
    if len(plan) == 1:
        owner, attribute = plan[0]
        return getattr(owner, attribute).tolist()
    out = []
    for owner, attribute in plan:
        out += getattr(owner, attribute).tolist()
    return out


def vector_set_real(self, vrs, values):
    """Fmi2Slave.set_real with one slice assignment per whole vector (see above)."""
    plan = _cached_plan(self, vrs, for_set=True)
    if plan is None:
        Fmi2Slave.set_real(self, vrs, values)
        return
    if len(plan) == 1:
        owner, attribute = plan[0]
        getattr(owner, attribute)[:] = values
        return
    k = 0
    for owner, attribute in plan:
        target = getattr(owner, attribute)
        size = len(target)
        target[:] = values[k:k + size]
        k += size
