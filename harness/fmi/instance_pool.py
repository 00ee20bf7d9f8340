"""FMU instances kept between runs and reused with ``reset`` (sweeps run thousands of
short runs of the same FMUs; instantiating costs tens of milliseconds and fmpy has had
crashes after about a thousand instantiations).

An instance is keyed by what makes it interchangeable: the FMU's GUID and FMI version,
the component name and, for a model-exchange plant, its solver settings. A run takes an
idle instance (``fmi2Reset`` / ``fmi3Reset``, then initialization with the run's
parameters: everything else is back at its start value) or makes a new one, and gives
it back afterwards. An instance from a run that failed is closed, never reused.
Model-exchange plants are not pooled (the harness's integrator state lives outside the
FMU).
"""
from __future__ import annotations

from typing import Optional


class InstancePool:
    """Idle FMU instances by key; ``acquire`` / ``release`` around each run."""

    def __init__(self):
        self._idle = {}
        self.created = 0
        self.reused = 0

    @staticmethod
    def key(system, name: str) -> Optional[tuple]:
        comp = system.spec.component(name)
        if comp.interface != "cs":
            return None
        md = system.descriptions[name]
        return (md.guid, md.fmiVersion, name)

    def acquire(self, system, name: str, stop_time: float, open_instance, inputs=None):
        """An initialized instance of component ``name`` for this run, with ``inputs`` (``{name:
        value}``) set in initialization mode beside its bound parameters."""
        key = self.key(system, name)
        idle = self._idle.get(key) if key is not None else None
        if idle:
            inst = idle.pop()
            inst.log.clear()
            inst.reset({**system.spec.component(name).parameters, **(inputs or {})},
                       start_time=system.spec.start_time, stop_time=stop_time)
            self.reused += 1
            return inst
        inst = open_instance(system, name, stop_time, inputs)
        inst.pool_key = key
        self.created += 1
        return inst

    def release(self, inst, healthy: bool) -> None:
        """Keep ``inst`` for a later run, or close it (a failed run, or not poolable)."""
        key = getattr(inst, "pool_key", None)
        if healthy and key is not None:
            self._idle.setdefault(key, []).append(inst)
        else:
            inst.close()

    def close(self) -> None:
        """Close every idle instance."""
        idle, self._idle = self._idle, {}
        for instances in idle.values():
            for inst in instances:
                inst.close()
