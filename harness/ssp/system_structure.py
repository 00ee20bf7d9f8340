"""The data model of a coupled system: FMU components, connections, parameter bindings,
the experiment. No FMI calls and no XML here: :mod:`rise_cbf.harness.ssp.writer` writes it as an
SSP archive, :mod:`rise_cbf.harness.ssp.reader` reads it back (validated against the FMUs), and
the engines (:mod:`rise_cbf.harness.engines.fmpy_engine`, :mod:`rise_cbf.harness.engines.libcosim_engine`) run it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Optional, Tuple

#: How values travel between FMUs within one communication step.
#: 'gauss-seidel': components step in order and each sees its predecessors' outputs of
#: the same step (our default; the paper's Euler loop). 'jacobi': every component sees
#: the outputs of the previous step (what libcosim's fixed-step algorithm does).
COUPLINGS = ("gauss-seidel", "jacobi")

#: How the harness drives a plant FMU that offers model exchange.
INTERFACES = ("cs", "me")


@dataclass(frozen=True)
class ComponentSpec:
    """One FMU in the system.

    Attributes
    ----------
    name : str
        Instance name (unique in the system).
    fmu : Path
        The .fmu file.
    parameters : mapping
        Start values bound before initialization, by variable name (float, int, bool or str).
    integrating : bool
        True for plants (outputs after ``doStep(t, h)`` are at t + h), False for sampled
        components (controllers: outputs computed at t and held over the step).
    interface : str
        'cs' (co-simulation) or 'me' (model exchange, integrated by the fmpy engine).
    me_solver : str
        'rk4' or 'cvode', for interface 'me'.
    substeps : int
        RK4 substeps per communication step, for interface 'me'.
    """

    name: str
    fmu: Path
    parameters: Mapping = field(default_factory=dict)
    integrating: bool = False
    interface: str = "cs"
    me_solver: str = "rk4"
    substeps: int = 4

    def __post_init__(self):
        if not self.name or not isinstance(self.name, str):
            raise ValueError(f"component name: got {self.name!r}, expected a non-empty string")
        if self.interface not in INTERFACES:
            raise ValueError(f"component '{self.name}' interface: got {self.interface!r}, expected 'cs' or 'me'")
        if self.me_solver not in ("rk4", "cvode"):
            raise ValueError(f"component '{self.name}' me_solver: got {self.me_solver!r}, expected 'rk4' or 'cvode'")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"component '{self.name}' substeps: got {self.substeps!r}, expected an integer >= 1")
        for key, value in self.parameters.items():
            if not isinstance(value, (bool, int, float, str)):
                raise ValueError(f"component '{self.name}' parameter '{key}': got {type(value).__name__} "
                                 f"{value!r}, expected a float, int, bool or str")


@dataclass(frozen=True)
class ConnectionSpec:
    """``dst.dst_var <- src.src_var``."""

    src: str
    src_var: str
    dst: str
    dst_var: str

    def __str__(self) -> str:
        return f"{self.src}.{self.src_var} -> {self.dst}.{self.dst_var}"


@dataclass(frozen=True)
class CoupledSystem:
    """A coupled system and its experiment.

    Attributes
    ----------
    name : str
    components : tuple of ComponentSpec
        In calling order (the order matters for Gauss-Seidel coupling only).
    connections : tuple of ConnectionSpec
    start_time, stop_time, step : float
        The experiment: a fixed communication step.
    description : str
    """

    name: str
    components: Tuple[ComponentSpec, ...]
    connections: Tuple[ConnectionSpec, ...]
    stop_time: float
    step: float
    start_time: float = 0.0
    description: str = ""

    def __post_init__(self):
        names = [c.name for c in self.components]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"system '{self.name}': component names {duplicates} appear more than once, "
                             "expected unique names")
        for k in self.connections:
            for end in (k.src, k.dst):
                if end not in names:
                    raise ValueError(f"connection {k}: unknown component '{end}', expected one of {names}")
        if not (self.step > 0 and self.stop_time > self.start_time):
            raise ValueError(f"system '{self.name}': got step {self.step!r}, start {self.start_time!r}, stop "
                             f"{self.stop_time!r}, expected step > 0 and stop > start")

    def component(self, name: str) -> ComponentSpec:
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(f"system '{self.name}' has no component '{name}'; it has "
                       f"{', '.join(c.name for c in self.components)}")

