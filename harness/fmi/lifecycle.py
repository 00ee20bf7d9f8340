"""What the FMI 2 and FMI 3 instances share beyond stepping: ``reset`` and the FMU-state
calls, and a set call whose refusal shows only in the log.

Both fmpy classes offer the same calls under names that differ in one letter's case
(``getFMUstate`` / ``getFMUState``), so a subclass gives its prefix (``FMI``) and
fmpy's method names (``STATE_METHODS``); it provides ``_call``, ``_initialize``,
``_experiment``, ``fmu``, ``log`` and ``name``.
"""
from __future__ import annotations

from typing import Mapping, Optional

from rise_cbf.harness.fmi.errors import FmuCallError


class InstanceLifecycle:
    """Mixin: reset, get/set/free/serialize/deserialize the FMU state."""

    FMI = "fmi2"
    STATE_METHODS = {"get": "getFMUstate", "set": "setFMUstate", "free": "freeFMUstate",
                     "serialize": "serializeFMUstate", "deserialize": "deSerializeFMUstate"}

    def _state_call(self, which: str, *args, checked: bool = False):
        method = self.STATE_METHODS[which]
        function = self.FMI + method[0].upper() + method[1:]
        thunk = lambda: getattr(self.fmu, method)(*args)  # noqa: E731
        return self._call_checked(function, thunk) if checked else self._call(function, thunk)

    def _call_checked(self, function: str, thunk, time: Optional[float] = None):
        """``_call``, and raise FmuCallError if the FMU logged an error or fatal message
        during the call although it returned OK (pythonfmu's setters can only return OK
        or, by raising, fatal: a refused set shows in the log)."""
        before = self.log.counts["error"] + self.log.counts["fatal"]
        result = self._call(function, thunk, time)
        if self.log.counts["error"] + self.log.counts["fatal"] > before:
            raise FmuCallError(self.name, function, "ok, but the FMU logged an error", time, self.log.lines)
        return result

    def reset(self, parameters: Optional[Mapping] = None, start_time: Optional[float] = None,
              stop_time: Optional[float] = None) -> None:
        """Reset, then initialise again with ``parameters`` (the ones given at construction
        when None) and the start and stop time (the previous ones when None). Every
        variable not in ``parameters`` is back at its start value."""
        start0, stop0, original = self._experiment
        start_time = start0 if start_time is None else start_time
        stop_time = stop0 if stop_time is None else stop_time
        parameters = original if parameters is None else dict(parameters)
        self._experiment = (start_time, stop_time, parameters)
        self._call(f"{self.FMI}Reset", self.fmu.reset)
        self._initialize(start_time, stop_time, parameters)

    def get_state(self):
        """Get the FMU state: an opaque state for :meth:`set_state` (free it with :meth:`free_state`)."""
        return self._state_call("get")

    def set_state(self, state) -> None:
        """Set the FMU state (an error the FMU logs while refusing it raises)."""
        self._state_call("set", state, checked=True)

    def free_state(self, state) -> None:
        self._state_call("free", state)

    def serialize_state(self, state) -> bytes:
        """The state as bytes (for another instance, process or file)."""
        return self._state_call("serialize", state)

    def deserialize_state(self, data: bytes):
        """A state for :meth:`set_state` from :meth:`serialize_state`'s bytes."""
        return self._state_call("deserialize", data)
