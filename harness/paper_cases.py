"""The paper's three FMUs of :func:`harness.build.build_all` (the hand-written PaperPlant,
with ``f_true`` outputs) coupled as in Sec. V: a loop for the FMU tests and the
cross-check. ``rise-cbf paper`` does not use it: it runs the four cases as presets of the
``paper`` scenario (:data:`plants.scenarios.PAPER_PRESETS`) through
:mod:`harness.scenario_jobs`, and the cases here are made from those presets.

Data flow: plant x_k -> tracker (u_nom_k) -> controller (u_k) -> plant (x_{k+1}).
Each case is written as an SSP system (:func:`paper_system`) and run from that file by
either engine. With fmpy's Gauss-Seidel coupling the components step in the order
tracker, controller, plant, so the loop is the paper's Euler loop with no extra delay;
libcosim (Jacobi) delays every sampled output by one step (see :mod:`harness.master`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

from plants.scenarios import PAPER_PRESETS

from .engines import run_spec
from .master import Record
from .system_structure import ComponentSpec, ConnectionSpec, SystemSpec

#: The paper's step and a horizon long enough for the spiral to saturate (r = 5 at 50 s).
PAPER_STEP = 1e-4
PAPER_STOP_TIME = 50.0

STATE_NAMES = ("x[1]", "x[2]")
CONTROLLER_REALS = ("u[1]", "u[2]", "x_hat[1]", "x_hat[2]", "d_hat[1]", "d_hat[2]", "f_hat[1]", "f_hat[2]",
                    "B[1]", "B[2]", "B[3]", "B[4]", "d_ub", "du_norm", "x_tilde_norm", "qp_residual", "slack")
CONTROLLER_INTEGERS = ("qp_status", "n_active", "fault", "qp_events")
#: The online monitor's outputs (issue 10), in controllers built since; recorded when present.
MONITOR_REALS = ("d_residual",)
MONITOR_INTEGERS = ("guarantee", "monitor_trips")


def controller_outputs(fmu) -> tuple:
    """(Real outputs, Integer outputs) to record from a controller FMU (a path or an fmpy
    ModelDescription): :data:`CONTROLLER_REALS` / :data:`CONTROLLER_INTEGERS` plus the
    monitor's outputs the FMU has. (The engines record every output of the model
    description; this is for loops that read the controller by hand.)"""
    from fmpy import read_model_description

    md = fmu if hasattr(fmu, "modelVariables") else read_model_description(str(fmu), validate=False)
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    return (CONTROLLER_REALS + tuple(n for n in MONITOR_REALS if n in outputs),
            CONTROLLER_INTEGERS + tuple(n for n in MONITOR_INTEGERS if n in outputs))


@dataclass(frozen=True)
class PaperCase:
    """One closed loop of Sec. V.

    Attributes
    ----------
    name : str
    mode : str
        The controller's ``mode`` parameter.
    secondary_model : bool
        Whether the controller uses the DNN as its known drift.
    beta : float
    description : str
    controller_parameters : dict
        Further controller parameters (paper values when empty).
    """

    name: str
    mode: str
    secondary_model: bool
    beta: float
    description: str
    controller_parameters: dict = field(default_factory=dict)

    def parameters(self) -> dict:
        p = {"mode": self.mode, "secondary_model": self.secondary_model, "beta": self.beta}
        p.update(self.controller_parameters)
        return p


def _case(preset) -> PaperCase:
    p = dict(preset.controller_parameters)
    return PaperCase(preset.name, p.pop("mode"), bool(p.pop("secondary_model")), float(p.pop("beta")),
                     preset.description, p)


#: The four cases, made from the ``paper`` scenario's presets (one definition of them).
PAPER_CASES = {name: _case(preset) for name, preset in PAPER_PRESETS.items()}


def paper_system(case: PaperCase, fmus: dict, stop_time: float = PAPER_STOP_TIME, step: float = PAPER_STEP,
                 plant_parameters: Optional[dict] = None, tracker_parameters: Optional[dict] = None) -> SystemSpec:
    """The three FMUs of one case coupled as in Sec. V, as a system (written to SSP by the caller)."""
    components = (
        ComponentSpec("tracker", Path(fmus["tracker"]), dict(tracker_parameters or {})),
        ComponentSpec("controller", Path(fmus["controller"]), case.parameters()),
        ComponentSpec("plant", Path(fmus["plant"]), dict(plant_parameters or {}), integrating=True),
    )
    connections = [ConnectionSpec("plant", v, "tracker", v) for v in STATE_NAMES]
    connections += [ConnectionSpec("plant", v, "controller", v) for v in STATE_NAMES]
    connections += [ConnectionSpec("tracker", f"u_nom[{i}]", "controller", f"u_nom[{i}]") for i in (1, 2)]
    connections += [ConnectionSpec("controller", f"u[{i}]", "plant", f"u[{i}]") for i in (1, 2)]
    return SystemSpec(f"paper-{case.name}", components, tuple(connections), stop_time=stop_time, step=step,
                      description=f"Sec. V closed loop, case {case.name}: {case.description}")


def run_paper_case(case: PaperCase, fmus: dict, stop_time: float = PAPER_STOP_TIME, step: float = PAPER_STEP,
                   plant_parameters: Optional[dict] = None, tracker_parameters: Optional[dict] = None,
                   progress: Optional[Callable[[int, int], None]] = None, tool: str = "fmpy",
                   coupling: Optional[str] = None, ssp_path: Optional[Path] = None, noise=None) -> Record:
    """Write the case's system as SSP, read it back and run it with ``tool``.

    Parameters
    ----------
    case : PaperCase
    fmus : dict
        {"plant": path, "tracker": path, "controller": path}.
    stop_time, step : float
    plant_parameters, tracker_parameters : dict, optional
        E.g. {"x0[1]": 0.2, "integrator": "rk4"}, {"gain": 5.0}.
    progress : callable, optional
        ``progress(k, n)`` every few thousand steps.
    tool : str
        'fmpy' or 'libcosim'.
    coupling : str, optional
        'gauss-seidel' (fmpy's default: the paper's loop) or 'jacobi' (libcosim's only).
    ssp_path : Path, optional
        Where to keep the ``.ssp`` (a temporary file when None).
    noise : harness.master.SensorNoise, optional
        Measurement noise on what the plant sends to the tracker and the controller (fmpy only).
    """
    spec = paper_system(case, fmus, stop_time, step, plant_parameters, tracker_parameters)
    return run_spec(spec, tool, coupling, progress, ssp_path, noise=noise)[0]
