"""Errors and logs of FMI calls, shared by the FMI 2 and FMI 3 instances.

:class:`FmuCallError` is raised for a status worse than warning (or an FMU that cannot be
loaded); it names the instance, the function, the time and the FMU's last log lines, and
it pickles (it crosses process pools). :class:`FmuLog` collects an instance's messages.
"""
from __future__ import annotations

import collections
from pathlib import Path
from typing import Optional, Sequence

from rise_cbf.harness.fmi.diagnosis import import_traceback

STATUS_NAMES = ("ok", "warning", "discard", "error", "fatal", "pending")



class FmuCallError(RuntimeError):
    """An FMI call returned discard, error or fatal (or an FMU could not be loaded).

    Attributes
    ----------
    instance : str
    function : str
    status : str
    time : float or None
    log : list of str
        The FMU's last log lines.
    """

    def __init__(self, instance: str, function: str, status: str, time: Optional[float], log: Sequence[str],
                 detail: str = ""):
        self.instance, self.function, self.status, self.time, self.log = instance, function, status, time, list(log)
        when = f" at t = {time:.6g}" if time is not None else ""
        lines = "\n".join(f"    {line}" for line in self.log[-20:]) or "    (the FMU logged nothing)"
        super().__init__(f"FMU '{instance}': {function} returned {status}{when}{detail}\n  last log lines:\n{lines}")

    def __reduce__(self):
        """Picklable (it crosses a process pool): rebuilt from its message and attributes,
        not through ``__init__``, whose arguments it does not keep."""
        return type(self).__new__, (type(self), *self.args), self.__dict__


def instantiation_error(instance: str, function: str, err: Exception, log: Sequence[str],
                        unzipdir: str) -> FmuCallError:
    """The error for an instantiation that returned NULL: the FMU's log and, for a
    Python-backed FMU, the full traceback of its import (the real cause: a missing
    dependency, a syntax error), which the FMU itself logs only as a one-line repr."""
    trace = import_traceback(Path(unzipdir))
    detail = f" ({err}); the FMU's own log below gives the cause"
    if trace:
        detail += ".\n  Importing the FMU's Python code (resources/) fails with:\n" + "\n".join(
            f"    {line}" for line in trace.splitlines())
    return FmuCallError(instance, function, "NULL", None, log, detail=detail)


class FmuLog:
    """Collects an instance's log messages: counts by status and the last ``keep`` lines."""

    def __init__(self, keep: int = 200):
        self.lines = collections.deque(maxlen=keep)
        self.counts = collections.Counter()

    def clear(self) -> None:
        """Forget every line and count (an instance reused for another run)."""
        self.lines.clear()
        self.counts.clear()

    def __call__(self, component, instance_name, status, category, message):
        status_name = STATUS_NAMES[status] if 0 <= status < len(STATUS_NAMES) else str(status)
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.counts[status_name] += 1
        self.lines.append(f"[{status_name}] {text}")
