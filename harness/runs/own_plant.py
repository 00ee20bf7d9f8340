"""A user's system description and plant FMU as a scenario (``rise-cbf run --system D --plant P``).

Everything is checked on the files before anything is built or run: the description
loads, the plant FMU is FMI 2 or 3 with an interface the harness drives (co-simulation,
or model exchange integrated by the harness), its variables fit the description
(by name or through ``--connect``: :mod:`rise_cbf.harness.runs.plant_binding`), a description without
a built-in nominal law has a nominal FMU, and the experiment (stop time and step) is
known: given, or the plant's ``DefaultExperiment``. With the ``--plant-set`` values, the
plant parameters are typed and, for an FMI 3 plant, its array sizes computed from its
structural parameters, so an array of the wrong size or an element beyond an array is
refused here too.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Optional

from fmpy import read_model_description

from rise_cbf.scenarios.scenario import Scenario
from rise_cbf.rise_cbf_filter.system import load_description

from rise_cbf.harness.fmi.arrays import flat_variables, structural_parameters
from rise_cbf.harness.runs.loop_settings import plant_settings
from rise_cbf.harness.runs.plant_binding import CouplingError, PlantBinding, resolve_binding
from rise_cbf.harness.runs.scenario_run import nominal_connections


@dataclass(frozen=True)
class OwnPlant:
    """What :func:`own_plant_scenario` found.

    Attributes
    ----------
    scenario : Scenario
        ``plant_fmu`` set; named after the description's system.
    fmi : int
        The plant's FMI version (the controller is built for the same one).
    interface : str
        'cs' or 'me'.
    binding : PlantBinding
    """

    scenario: Scenario
    fmi: int
    interface: str
    binding: PlantBinding


def _experiment(md, stop_time: Optional[float], step: Optional[float], plant: str) -> tuple:
    default = md.defaultExperiment
    stop = stop_time if stop_time is not None else getattr(default, "stopTime", None)
    h = step if step is not None else getattr(default, "stepSize", None)
    stop = float(stop) if stop not in (None, "") else None
    h = float(h) if h not in (None, "") else None
    if stop is None or h is None:
        raise ValueError(f"{plant}: got stop time {stop!r} and step {h!r}, expected both: give --stop-time and "
                         "--step (the plant's model description has no DefaultExperiment stopTime/stepSize)")
    return stop, h


def own_plant_scenario(description: Path, plant_fmu: Path, nominal_fmu: Optional[Path] = None,
                       connect: Optional[Mapping[str, str]] = None, stop_time: Optional[float] = None,
                       step: Optional[float] = None, interface: Optional[str] = None,
                       plant_parameters: Optional[Mapping] = None) -> OwnPlant:
    """A :class:`~rise_cbf.scenarios.scenario.Scenario` for a user's description and plant FMU.

    Parameters
    ----------
    description : Path
        The system description file (``describe(resources)``).
    plant_fmu : Path
        Any FMI 2 or 3 plant FMU, co-simulation or model exchange.
    nominal_fmu : Path, optional
        Computes ``u_nom[i]`` from the state; needed when the description has no
        built-in nominal law.
    connect : mapping, optional
        ``{description name: plant variable}`` (:func:`rise_cbf.harness.runs.plant_binding.read_connect_map`).
    stop_time, step : float, optional
        The experiment; the plant's DefaultExperiment when None.
    interface : str, optional
        'cs' or 'me'; co-simulation when the plant has it, else model exchange.
    plant_parameters : mapping, optional
        The ``--plant-set`` values ({name: text}), checked against the plant (names, types,
        array sizes); its structural parameters size its arrays.

    Raises
    ------
    ValueError
        A missing file, an FMU that is not FMI 2/3 or offers no usable interface, an
        unknown experiment; :class:`CouplingError` (a ValueError) for variables that do
        not fit; :class:`rise_cbf.rise_cbf_filter.system.DescriptionError` for the description.
    """
    description, plant_fmu = Path(description), Path(plant_fmu)
    for option, path in (("--system", description), ("--plant", plant_fmu), ("--nominal", nominal_fmu)):
        if path is not None and not Path(path).is_file():
            raise ValueError(f"{option} {path}: no such file")
    system = load_description(description)
    name = plant_fmu.name
    try:
        md = read_model_description(str(plant_fmu), validate=False)
    except Exception as err:  # noqa: BLE001 - fmpy raises several types for a broken FMU
        raise ValueError(f"--plant {plant_fmu}: not a readable FMU: {err}") from None
    if not md.fmiVersion.startswith(("2", "3")):
        raise ValueError(f"--plant {name}: got FMI {md.fmiVersion}, expected FMI 2 or 3")
    fmi = int(md.fmiVersion[0])
    offers = [i for i, part in (("cs", md.coSimulation), ("me", md.modelExchange)) if part is not None]
    chosen = interface or ("cs" if "cs" in offers else "me")
    if chosen not in offers:
        raise ValueError(f"--interface {chosen}: {name} offers {', '.join(offers) or 'no interface'}, expected "
                         f"one of them")
    settings = plant_settings(plant_parameters, md, name) if plant_parameters else {}
    structural = {k: v for k, v in settings.items() if k in structural_parameters(md)}
    binding = resolve_binding(system.state_names, system.input_names, flat_variables(md, structural), connect,
                              plant=f"plant FMU {name}")
    if system.nominal is None and nominal_fmu is None:
        raise CouplingError(f"--system {description.name}: the description has no built-in nominal law, expected "
                            f"--nominal FMU (an FMU whose outputs u_nom[1..{system.m}] are the nominal input, "
                            f"its inputs named like the states {', '.join(system.state_names)})")
    if system.nominal is not None and nominal_fmu is not None:
        raise ValueError(f"--nominal {Path(nominal_fmu).name}: the description has a built-in nominal law, "
                         "expected no --nominal FMU")
    if nominal_fmu is not None:
        nominal_connections(system, binding, Path(nominal_fmu))  # raises CouplingError naming what is missing
    stop, h = _experiment(md, stop_time, step, f"--plant {name}")
    scenario = Scenario(name=system.name, plant_ref=None, description=description.resolve(), stop_time=stop,
                        step=h, summary=f"{system.name}: description {description.name}, plant FMU {name}",
                        plant_fmu=plant_fmu.resolve(),
                        nominal_fmu=None if nominal_fmu is None else Path(nominal_fmu).resolve(),
                        connect=dict(connect or {}))
    return OwnPlant(scenario, fmi, chosen, binding)
