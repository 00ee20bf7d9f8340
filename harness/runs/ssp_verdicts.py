"""Verdicts for any SSP system that holds one of our controller FMUs (``rise-cbf ssp``).

The controller is found by what it is, not by its name in the SSD: an FMU that carries
the description it was built from (``resources/system_description.py``) and has the
controller's outputs (``d_hat[i]``, ``qp_status``). Its description is loaded from the
FMU itself, so the verdicts use the barrier, drift and gains the FMU runs with. The
plant is the component the controller's state inputs are connected from; its
``d_true[i]`` outputs, when it has them, are the ground truth, else the verdicts use
what is measurable (:func:`rise_cbf.harness.runs.scenario_run.evaluate_scenario`).
"""
from __future__ import annotations

import tempfile
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace
from typing import Optional

from rise_cbf.rise_cbf_fmu.controller_core import DESCRIPTION_FILE
from rise_cbf.rise_cbf_filter.system import load_description

from rise_cbf.harness.engines.master import Record
from rise_cbf.harness.runs.plant_binding import CouplingError, PlantBinding, ground_truth_names
from rise_cbf.harness.runs.scenario_run import GAIN_NAMES, evaluate_scenario, scenario_signals
from rise_cbf.harness.ssp.reader import SspSystem

#: Outputs every controller FMU of this project has.
CONTROLLER_MARKS = ("qp_status", "d_hat[1]", "x_tilde_norm")


@dataclass(frozen=True)
class ControllerLoop:
    """Where the controller and its plant are in a loaded SSP system.

    Attributes
    ----------
    controller, plant : str
        Component names.
    system : rise_cbf.rise_cbf_filter.system.SystemDescription
        Loaded from the controller FMU.
    binding : PlantBinding
        The plant outputs feeding the controller's states, the plant inputs it feeds,
        and the plant's ``d_true[i]`` when it has them.
    """

    controller: str
    plant: str
    system: object
    binding: PlantBinding


def _is_controller(md) -> bool:
    names = {v.name for v in md.modelVariables if v.causality == "output"}
    return all(mark in names for mark in CONTROLLER_MARKS)


def _load_bundled_description(fmu: Path, folder: Path):
    """The description inside a controller FMU, unpacked into ``folder`` (with its data files)."""
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        member = f"resources/{DESCRIPTION_FILE}"
        if member not in names:
            return None
        for name in names:  # the description and its data files sit in resources/, not in packages
            if name.startswith("resources/") and name.count("/") == 1 and not name.endswith((".pyc", "/")):
                (folder / name.split("/", 1)[1]).write_bytes(zf.read(name))
    return load_description(folder / DESCRIPTION_FILE, folder)


def find_controller_loop(loaded: SspSystem) -> Optional[ControllerLoop]:
    """The controller FMU of ``loaded`` and the plant it reads (None without a controller).

    Raises
    ------
    CouplingError
        Several controllers, or states that do not all come from one plant component.
    """
    controllers = [c.name for c in loaded.spec.components if _is_controller(loaded.descriptions[c.name])]
    if not controllers:
        return None
    if len(controllers) > 1:
        raise CouplingError(f"got the controller FMUs {', '.join(controllers)}, expected one (verdicts are per "
                            "controller and plant)")
    name = controllers[0]
    with tempfile.TemporaryDirectory(prefix="rise-cbf-ssp-description-") as tmp:
        system = _load_bundled_description(Path(loaded.spec.component(name).fmu), Path(tmp))
    if system is None:
        return None
    sources = {k.dst_var: (k.src, k.src_var) for k in loaded.spec.connections if k.dst == name}
    missing = [v for v in system.state_names if v not in sources]
    if missing:
        raise CouplingError(f"controller '{name}': its state inputs {', '.join(missing)} are not connected, "
                            "expected every state fed by the plant")
    plants = sorted({sources[v][0] for v in system.state_names})
    if len(plants) != 1:
        raise CouplingError(f"controller '{name}': got its states from {', '.join(plants)}, expected one plant "
                            "component")
    plant = plants[0]
    sinks = {(k.src_var): k.dst_var for k in loaded.spec.connections if k.src == name and k.dst == plant}
    outputs = {k for k, v in loaded.variables_of(plant).items() if v.causality == "output"}  # FMI 3 arrays by element
    truth = ground_truth_names(system.n)
    binding = PlantBinding(tuple(sources[v][1] for v in system.state_names),
                           tuple(sinks.get(u, u) for u in system.input_names),
                           truth if all(t in outputs for t in truth) else None)
    return ControllerLoop(name, plant, system, binding)


def _as_loop_record(record: Record, loop: ControllerLoop) -> Record:
    """The record with the controller's columns named ``controller.*`` and the plant's
    ``plant.*`` (the evaluator's names)."""
    def rename(column: str) -> str:
        head, _, rest = column.partition(".")
        return {loop.controller: "controller", loop.plant: "plant"}.get(head, head) + "." + rest

    return replace(record, columns=[rename(c) for c in record.columns])


def ssp_verdicts(record: Record, loaded: SspSystem, coupling: str, tolerance: float = 0.01) -> Optional[tuple]:
    """(summary, signals, loop record, loop) of an SSP run, or None when the system holds
    no controller FMU of ours.

    The summary has the keys of ``rise-cbf run``'s (:func:`rise_cbf.harness.runs.scenario_run.evaluate_scenario`),
    with the gains and description parameters the controller ran with (its bindings,
    read back)."""
    loop = find_controller_loop(loaded)
    if loop is None:
        return None
    values = loaded.parameter_values(loop.controller)
    values.update(record.parameters_read.get(loop.controller, {}))
    missing = [k for k in GAIN_NAMES if k not in values]
    if missing:
        raise CouplingError(f"controller '{loop.controller}': no value for {', '.join(missing)} (not a controller "
                            "FMU of this version)")
    gains = {k: values[k] for k in GAIN_NAMES}
    params = {k: values[k] for k in loop.system.params if k in values}
    spec = loaded.spec
    renamed = _as_loop_record(record, loop)
    summary = evaluate_scenario(SimpleNamespace(name=spec.name), loop.system, loop.binding, renamed, gains,
                                spec.step, spec.stop_time, tolerance=tolerance, params=params, coupling=coupling)
    summary.update(scenario=spec.name, label=spec.name, controller_component=loop.controller,
                   plant_component=loop.plant, coupling=coupling, description_parameters=params,
                   parameters_read_back=dict(record.parameters_read.get(loop.controller, {})),
                   bound=values.get("bound_form"))
    signals = scenario_signals(loop.system, loop.binding, renamed, params, coupling) if len(record.t) >= 3 else None
    return summary, signals, renamed, loop
