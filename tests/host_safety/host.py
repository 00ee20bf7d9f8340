"""Child-side helpers of the host-safety suite: drive one FMU from plain fmpy or libcosimpy.

Each case runs in a child process (:mod:`tests.host_safety.runner`) that imports this
file by path and uses only fmpy or libcosimpy and the standard library, never the
project's harness: the FMUs are exercised the way any outside host would. Everything
the child has to say goes to stdout (fmpy's default logger prints the FMU's messages
there as ``[ERROR] ...``); the parent checks the return code (no signal) and the text.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
import zipfile


def say(*parts) -> None:
    """One line on stdout, flushed (a child may die right after)."""
    print(*parts, flush=True)


def wait(seconds: float) -> None:
    """Sleep ``seconds`` in short slices. An FMU hands a KeyboardInterrupt back with
    ``_thread.interrupt_main()``, which does not cut a ``time.sleep`` short: Python raises
    it at the next instruction, so within 10 ms here instead of after the whole sleep."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        time.sleep(min(0.01, max(0.0, deadline - time.monotonic())))


def description(fmu: str):
    """fmpy's model description of ``fmu``."""
    from fmpy import read_model_description

    return read_model_description(fmu, validate=False)


def variables(fmu: str) -> dict:
    """``{name: (value reference, type)}`` of an FMI 2 FMU, with the standard library only
    (a libcosim host may have no numpy, hence no fmpy)."""
    import xml.etree.ElementTree as ET

    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    found = {}
    for var in root.iter("ScalarVariable"):
        kind = next(iter(var)).tag
        found[var.get("name")] = (int(var.get("valueReference")), kind)
    return found


def extract_to(fmu: str, folder: str = None) -> str:
    """Unzip ``fmu`` into ``folder`` (default: a new temporary folder)."""
    folder = folder or tempfile.mkdtemp(prefix="hs_")
    os.makedirs(folder, exist_ok=True)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    return folder


def _fmi2_callbacks(log_message):
    """fmpy's FMI 2 callbacks with the logger ``log_message(status, message)`` (through
    fmpy's proxy, which formats the variadic message)."""
    from ctypes import byref

    from fmpy import fmi2
    from fmpy.logging import addLoggerProxy

    callbacks = fmi2.fmi2CallbackFunctions()
    callbacks.logger = fmi2.fmi2CallbackLoggerTYPE(
        lambda component, instance, status, category, message: log_message(status, message))
    callbacks.allocateMemory = fmi2.defaultCallbacks.allocateMemory
    callbacks.freeMemory = fmi2.defaultCallbacks.freeMemory
    addLoggerProxy(byref(callbacks))
    _KEPT.append(callbacks)  # the FMU calls them until the process ends
    return callbacks


_KEPT = []


class Fmpy:
    """One plain-fmpy instance (FMU2Slave / FMU3Slave) with name-based access."""

    def __init__(self, fmu: str, unzipdir: str = None, logging: bool = True, guid: str = None, name: str = "inst",
                 md=None, log_message=None):
        """``md``: the FMU's model description when the caller has read it already (a loop
        of instantiations need not parse it every time). ``log_message(status, message)``:
        the host's logger (default: fmpy's, which prints)."""
        md = md if md is not None else description(fmu)
        self.md = md
        self.fmi = int(md.fmiVersion[0])
        self.vars = {v.name: v for v in md.modelVariables}
        self.unzipdir = unzipdir or extract_to(fmu)
        if self.fmi == 2:
            from fmpy.fmi2 import FMU2Slave as cls
        else:
            from fmpy.fmi3 import FMU3Slave as cls
        self.fmu = cls(guid=guid or md.guid, unzipDirectory=self.unzipdir,
                       modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        if log_message is None:
            self.fmu.instantiate(loggingOn=logging)
        elif self.fmi == 2:
            self.fmu.instantiate(loggingOn=logging, callbacks=_fmi2_callbacks(log_message))
        else:
            self.fmu.instantiate(loggingOn=logging,
                                 logMessage=lambda env, status, category, message: log_message(status, message))
        self.t = 0.0

    def vr(self, name: str) -> int:
        return self.vars[name].valueReference

    def init(self, **parameters) -> None:
        fmu = self.fmu
        if self.fmi == 2:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
        else:
            fmu.enterInitializationMode(startTime=0.0)
        for name, value in parameters.items():
            self.set(name, value)
        fmu.exitInitializationMode()

    def set(self, name: str, value) -> None:
        var = self.vars[name]
        vr = [var.valueReference]
        fmu = self.fmu
        kind = var.type
        if kind == "String":
            fmu.setString(vr, [str(value)])
        elif kind in ("Real", "Float64"):
            (fmu.setReal if self.fmi == 2 else fmu.setFloat64)(vr, [float(value)])
        elif kind in ("Integer", "Int32"):
            (fmu.setInteger if self.fmi == 2 else fmu.setInt32)(vr, [int(value)])
        elif kind == "Boolean":
            fmu.setBoolean(vr, [bool(value)])
        else:
            raise TypeError(f"variable {name}: got type {kind}, expected Real/Integer/Boolean/String")

    def get_real(self, names):
        vrs = [self.vr(n) for n in names]
        return (self.fmu.getReal if self.fmi == 2 else self.fmu.getFloat64)(vrs)

    def real_outputs(self) -> list:
        """The names of the Real (Float64) outputs."""
        return [v.name for v in self.md.modelVariables if v.causality == "output" and v.type in ("Real", "Float64")]

    def step(self, h: float) -> None:
        """doStep(t, h); t advances only when it succeeds."""
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def terminated_flag(self) -> bool:
        from fmpy.fmi2 import fmi2Terminated

        return bool(self.fmu.getBooleanStatus(fmi2Terminated))

    def free(self) -> None:
        self.fmu.freeInstance()


def set_inputs(f: Fmpy, k: dict, **override) -> None:
    """Set the kind's good input values (``k["inputs"]``), some overridden."""
    for name, value in dict(k["inputs"], **override).items():
        f.set(name, value)


def initialized(spec: str):
    """(kind, instance) of a child case: the kind's JSON spec (``sys.argv[1]``), its FMU
    instantiated and initialized with plain fmpy, and the kind's good inputs set."""
    import json

    k = json.loads(spec)
    f = Fmpy(k["fmu"])
    f.init()
    set_inputs(f, k)
    return k, f


def check_finite(f: Fmpy, label: str) -> None:
    """Say ``<label>: outputs finite`` when every Real output is finite, else name the others
    (``NON-FINITE OUTPUTS``, which :func:`runner.assert_clean` looks for): a silent NaN is
    as wrong as a crash."""
    names = f.real_outputs()
    bad = [(n, x) for n, x in zip(names, f.get_real(names)) if not math.isfinite(x)]
    say(f"{label}: outputs finite" if not bad else f"{label}: NON-FINITE OUTPUTS {bad}")


def attempt(label: str, thunk):
    """Run an FMI call, print ``<label>: ok`` or ``<label>: <error>``; return the result."""
    try:
        result = thunk()
    except BaseException as err:  # noqa: B902 -- the child reports everything
        say(f"{label}: {type(err).__name__}: {err}")
        return err
    say(f"{label}: ok")
    return result


class Libcosim:
    """One FMI 2 slave in a libcosim execution (libcosimpy)."""

    def __init__(self, fmu: str, step: float = 1e-3):
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimSlave import CosimLocalSlave

        log_output_level(CosimLogLevel.WARNING)
        self.vars = variables(fmu)
        self.execution = CosimExecution.from_step_size(step_size=int(round(step * 1e9)))
        slave = CosimLocalSlave(fmu_path=os.path.abspath(fmu), instance_name="inst")
        self.index = self.execution.add_local_slave(local_slave=slave)
        say(f"libcosim slave index: {self.index}")

    def set_initial(self, name: str, value) -> None:
        vr, kind = self.vars[name]
        ex = self.execution
        if kind == "String":
            ex.string_initial_value(self.index, vr, str(value))
        elif kind == "Real":
            ex.real_initial_value(self.index, vr, float(value))
        elif kind == "Integer":
            ex.integer_initial_value(self.index, vr, int(value))
        else:
            ex.boolean_initial_value(self.index, vr, bool(value))

    def set_real(self, name: str, value: float) -> None:
        """Set a Real input during the run (libcosim's override manipulator)."""
        vr, _ = self.vars[name]
        self.manipulator().slave_real_values(self.index, [vr], [float(value)])

    def manipulator(self):
        if getattr(self, "_manipulator", None) is None:
            from libcosimpy.CosimManipulator import CosimManipulator

            self._manipulator = CosimManipulator.create_override()
            self.execution.add_manipulator(manipulator=self._manipulator)
        return self._manipulator

    def step(self, n: int = 1) -> bool:
        return bool(self.execution.step(n))

    def last_error(self) -> str:
        from libcosimpy._internal import get_last_error_message

        try:
            message = get_last_error_message()
        except Exception:  # noqa: BLE001 -- the C library may have nothing to say
            return ""
        return message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message or "")
