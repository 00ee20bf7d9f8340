"""A scenario: a plant model, the controller's system description, and how to run them."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

DESCRIPTIONS_DIR = Path(__file__).resolve().parent / "descriptions"


@dataclass(frozen=True)
class Preset:
    """A named configuration of a scenario (the paper's four cases are presets of ``paper``).

    Attributes
    ----------
    name : str
        CLI name, e.g. ``dnn-rise``.
    description : str
        One line for reports and plot titles.
    controller_parameters : dict
        Controller parameter overrides of the preset (on top of the scenario's).
    plant_parameters : dict
        Plant parameters of a co-simulation plant (e.g. ``{"integrator": "euler"}``: the
        paper's explicit Euler step), on top of the harness's RK4 default.
    reference : dict
        Published figures the results are shown beside (``summary["paper"]``).
    derivative_spacing : float, optional
        Spacing of the central differences behind c1 and c2, s (the evaluator's
        ``min(0.01, 10 h)`` when None).
    """

    name: str
    description: str
    controller_parameters: dict
    plant_parameters: dict = field(default_factory=dict)
    reference: dict = field(default_factory=dict)
    derivative_spacing: Optional[float] = None


@dataclass(frozen=True)
class Scenario:
    """Everything ``rise-cbf run NAME`` needs.

    Attributes
    ----------
    name : str
        CLI name, e.g. ``acc``.
    plant_ref : str or None
        ``"module:ATTRIBUTE"`` of the :class:`~rise_cbf.plants.plant_model.PlantModel` (the library's
        plant FMUs are built from it); None for a user's plant FMU (``plant_fmu``).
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
    presets : dict
        {name: :class:`Preset`}: named configurations (``rise-cbf paper`` runs the
        ``paper`` scenario's).
    plant_fmu : Path, optional
        A plant FMU of the user's, from any exporter (``rise-cbf run --system D --plant P``).
    nominal_fmu : Path, optional
        An FMU computing ``u_nom[i]`` from the state, for a description without a
        built-in nominal law (the paper's spiral tracker when None).
    connect : dict
        {description name: plant variable name} for the states, inputs and ``d_true[i]``
        whose plant variables are named otherwise (by name when empty).
    kind : str
        ``"swarm"``: a run also gets the swarm's verdicts and plot
        (:mod:`rise_cbf.harness.runs.swarm_verdicts`, :mod:`rise_cbf.harness.runs.plot_swarm`); ``""`` otherwise.
    """

    name: str
    plant_ref: Optional[str]
    description: Path
    stop_time: float
    step: float
    x0: Optional[tuple] = None
    plant_parameters: dict = field(default_factory=dict)
    controller_parameters: dict = field(default_factory=dict)
    summary: str = ""
    negative_controls: dict = field(default_factory=dict)
    presets: dict = field(default_factory=dict)
    plant_fmu: Optional[Path] = None
    nominal_fmu: Optional[Path] = None
    connect: dict = field(default_factory=dict)
    kind: str = ""
