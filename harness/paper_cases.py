"""The four closed loops of Sec. V, as co-simulations of the three FMUs.

Data flow: plant x_k -> tracker (u_nom_k) -> controller (u_k) -> plant (x_{k+1}).
The components are stepped in the order tracker, controller, plant, so the loop is the
paper's Euler loop with no extra delay (see :mod:`harness.master`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

from .fmu_instance import FmuInstance
from .master import Component, Connection, CoSimulation, Record

#: The paper's step and a horizon long enough for the spiral to saturate (r = 5 at 50 s).
PAPER_STEP = 1e-4
PAPER_STOP_TIME = 50.0

STATE_NAMES = ("x[1]", "x[2]")
CONTROLLER_REALS = ("u[1]", "u[2]", "x_hat[1]", "x_hat[2]", "d_hat[1]", "d_hat[2]", "f_hat[1]", "f_hat[2]",
                    "B[1]", "B[2]", "B[3]", "B[4]", "d_ub", "du_norm", "x_tilde_norm", "qp_residual", "slack")
CONTROLLER_INTEGERS = ("qp_status", "n_active")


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


def run_paper_case(case: PaperCase, fmus: dict, stop_time: float = PAPER_STOP_TIME, step: float = PAPER_STEP,
                   plant_parameters: Optional[dict] = None, tracker_parameters: Optional[dict] = None,
                   progress: Optional[Callable[[int, int], None]] = None) -> Record:
    """Instantiate the three FMUs, couple them and run one case.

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
    """
    instances = []
    try:
        plant = FmuInstance(Path(fmus["plant"]), "plant", plant_parameters, stop_time=stop_time)
        instances.append(plant)
        tracker = FmuInstance(Path(fmus["tracker"]), "tracker", tracker_parameters, stop_time=stop_time)
        instances.append(tracker)
        controller = FmuInstance(Path(fmus["controller"]), "controller", case.parameters(), stop_time=stop_time)
        instances.append(controller)
        # calling order = data flow within a step: u_k = kappa*(x_k) reaches the plant in step k
        components = [
            Component(tracker, ("u_nom[1]", "u_nom[2]", "xd[1]", "xd[2]")),
            Component(controller, CONTROLLER_REALS, CONTROLLER_INTEGERS),
            Component(plant, STATE_NAMES + ("f_true[1]", "f_true[2]"), integrating=True),
        ]
        connections = [Connection("plant", v, "tracker", v) for v in STATE_NAMES]
        connections += [Connection("plant", v, "controller", v) for v in STATE_NAMES]
        connections += [Connection("tracker", f"u_nom[{i}]", "controller", f"u_nom[{i}]") for i in (1, 2)]
        connections += [Connection("controller", f"u[{i}]", "plant", f"u[{i}]") for i in (1, 2)]
        record = CoSimulation(components, connections).run(stop_time, step, progress=progress)
        record.logs = {inst.name: list(inst.log.lines) for inst in instances}  # before close() drops them
        return record
    finally:
        for inst in instances:
            inst.close()
