"""The four closed loops of Sec. V, as co-simulations of the three FMUs.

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


PAPER_CASES = {
    "dnn-rise": PaperCase("dnn-rise", "rise", True, 1.5, "DNN + RISE observer bound"),
    "rise": PaperCase("rise", "rise", False, 6.0, "RISE observer alone (f_hat = 0)"),
    "dnn-only": PaperCase("dnn-only", "model", True, 1.5, "DNN alone, no RISE terms"),
    "robust": PaperCase("robust", "robust", False, 6.0, "worst-case bound d_bar, no observer"),
}


def parse_cases(text: Optional[str]) -> list:
    """``"a,b"`` -> [PaperCase, ...]; all four when text is None or empty."""
    if not text:
        return list(PAPER_CASES.values())
    cases = []
    for name in (s.strip() for s in text.split(",")):
        if name not in PAPER_CASES:
            raise ValueError(f"case: got {name!r}, expected one of {', '.join(PAPER_CASES)}")
        cases.append(PAPER_CASES[name])
    return cases


def controller_parameter_values(case: PaperCase) -> dict:
    """Every controller parameter the case runs with (FMU start values plus overrides)."""
    values = {"alpha": 8.0, "k_d": 2.0, "beta": 1.5, "d_bar": 3.0, "d_ub_floor": 0.01, "k_b": 10.0, "c": 1.0,
              "mode": "rise", "bound_form": "floored", "secondary_model": True}
    values.update(case.parameters())
    return values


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
                   coupling: Optional[str] = None, ssp_path: Optional[Path] = None) -> Record:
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
    """
    spec = paper_system(case, fmus, stop_time, step, plant_parameters, tracker_parameters)
    return run_spec(spec, tool, coupling, progress, ssp_path)[0]
