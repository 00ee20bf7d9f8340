"""A scenario: a plant model, the controller's system description, and how to run them."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

DESCRIPTIONS_DIR = Path(__file__).resolve().parent / "descriptions"


@dataclass(frozen=True)
class Scenario:
    """Everything ``rise-cbf run NAME`` needs.

    Attributes
    ----------
    name : str
        CLI name, e.g. ``acc``.
    plant_ref : str
        ``"module:ATTRIBUTE"`` of the :class:`~plants.plant_model.PlantModel`.
    description : Path
        The controller's system description file (its ``nominal`` is the scenario's
        nominal controller; scenarios need no tracker FMU).
    stop_time, step : float
        Horizon and communication step, s.
    x0 : tuple, optional
        Initial state (the plant model's default when None).
    plant_parameters, controller_parameters : dict
        Overrides of the FMU parameters.
    summary : str
        One line for listings and reports.
    negative_controls : dict
        {label: controller parameter overrides} that must be flagged (unsafe,
        unconverged or conservative) for this plant; used by the tests and the matrix.
    """

    name: str
    plant_ref: str
    description: Path
    stop_time: float
    step: float
    x0: Optional[tuple] = None
    plant_parameters: dict = field(default_factory=dict)
    controller_parameters: dict = field(default_factory=dict)
    summary: str = ""
    negative_controls: dict = field(default_factory=dict)
