"""Run one scenario through real FMUs: controller (FMI 2 or 3 co-simulation) + plant
(FMI 2 co-simulation, FMI 3 co-simulation, or FMI 3 model exchange integrated by the
harness), and evaluate it with the same verdicts as the paper.

The scenario's nominal law is the description's built-in one, so the loop has two
components: controller (sampled) then plant (integrating). The paper scenario keeps its
tracker FMU (:mod:`harness.paper_cases`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Callable, Optional

import numpy as np

from plants.plant_model import resolve_model
from plants.scenario import Scenario
from rise_cbf_filter.rates import convergence_rate
from rise_cbf_filter.system import load_description

from fmpy import read_model_description

from .build_plants import build_plant_fmu
from .build_system import build_controller_fmu
from .engines import TOOLS, resolve_coupling, run_spec
from .master import Record
from .system_structure import ComponentSpec, ConnectionSpec, SystemSpec
from .verdicts import as_dict, gain_verdict, identification_verdict, qp_health, safety_verdict

FMI_VERSIONS = (2, 3)
INTERFACES = ("cs", "me")
GAIN_NAMES = ("alpha", "k_d", "beta", "d_bar", "d_ub_floor", "k_b", "mode", "bound_form")


class CouplingError(ValueError):
    """The controller FMU and the plant FMU do not fit together (named variables missing)."""


@dataclass(frozen=True)
class RunOptions:
    """How to run a scenario.

    Attributes
    ----------
    fmi : int
        2 or 3 (both FMUs).
    interface : str
        'cs' or 'me' (the plant; 'me' needs fmi 3).
    mode : str, optional
        Controller mode override.
    stop_time, step : float, optional
        Overrides of the scenario's.
    me_solver : str
        'rk4' or 'cvode' for model exchange.
    substeps : int
        RK4 substeps per communication step (plant CS 'rk4' integrator and ME 'rk4').
    controller_parameters : dict, optional
        Further controller overrides (e.g. {"beta": 0.0}).
    tool : str
        'fmpy' or 'libcosim' (FMI 2 co-simulation only).
    coupling : str, optional
        'gauss-seidel' or 'jacobi'; each tool's default when None (see :mod:`harness.engines`).
    """

    fmi: int = 2
    interface: str = "cs"
    mode: Optional[str] = None
    stop_time: Optional[float] = None
    step: Optional[float] = None
    me_solver: str = "rk4"
    substeps: int = 4
    controller_parameters: Optional[dict] = None
    tool: str = "fmpy"
    coupling: Optional[str] = None

    def __post_init__(self):
        if self.tool not in TOOLS:
            raise ValueError(f"tool: got {self.tool!r}, expected one of {', '.join(TOOLS)}")
        if self.tool == "libcosim" and (self.fmi != 2 or self.interface != "cs"):
            raise ValueError(f"tool libcosim: got fmi {self.fmi} interface {self.interface!r}, expected fmi 2 "
                             "interface 'cs' (libcosim loads FMI 1/2 co-simulation FMUs only)")
        resolve_coupling(self.tool, self.coupling)
        if self.fmi not in FMI_VERSIONS:
            raise ValueError(f"fmi: got {self.fmi!r}, expected 2 or 3")
        if self.interface not in INTERFACES:
            raise ValueError(f"interface: got {self.interface!r}, expected 'cs' or 'me'")
        if self.interface == "me" and self.fmi != 3:
            raise ValueError("interface 'me': got fmi 2, expected fmi 3 (the FMI 2 plants are co-simulation only)")


def build_scenario_fmus(scenario: Scenario, fmu_dir: Path, fmi: int) -> dict:
    """Controller and plant FMUs of a scenario for one FMI version (built if missing),
    and the tracker FMU (FMI 2) when the description has no built-in nominal law."""
    fmu_dir = Path(fmu_dir)
    extra = {}
    if load_description(scenario.description).nominal is None:
        from .build import FMU_SOURCES

        extra["tracker"] = FMU_SOURCES["tracker"].build(fmu_dir)
    system = load_description(scenario.description)
    name = f"{system.name}Controller{'' if fmi == 2 else '_fmi3'}.fmu"
    controller = fmu_dir / name
    if not controller.is_file():
        controller = build_controller_fmu(scenario.description, fmu_dir, fmi_version=fmi, n_samples=100)
    plant = build_plant_fmu(scenario.plant_ref, fmu_dir, fmi_version=fmi)
    return {"controller": controller, "plant": plant, **extra}


def check_coupling(controller, plant, state_names, input_names) -> None:
    """Every state the controller reads must be a plant output, and every input the
    plant reads a controller output; raise CouplingError naming what is missing.

    ``controller`` and ``plant`` have ``.name`` and ``.variables`` (a name -> variable
    mapping): FMU instances, or :func:`fmu_variables` of an FMU file.
    """
    missing = []
    for name in state_names:
        if name not in plant.variables:
            missing.append(f"plant output '{name}' (read by the controller)")
        if name not in controller.variables:
            missing.append(f"controller input '{name}'")
    for name in input_names:
        if name not in controller.variables:
            missing.append(f"controller output '{name}' (read by the plant)")
        if name not in plant.variables:
            missing.append(f"plant input '{name}'")
    if missing:
        raise CouplingError(f"controller '{controller.name}' and plant '{plant.name}' do not fit: missing "
                            + "; ".join(missing))


def fmu_variables(path: Path, name: str) -> SimpleNamespace:
    """``.name`` and ``.variables`` of an FMU file, for :func:`check_coupling`."""
    md = read_model_description(str(path), validate=False)
    return SimpleNamespace(name=name, variables={v.name: v for v in md.modelVariables})


def scenario_system(scenario: Scenario, fmus: dict, options: RunOptions) -> SystemSpec:
    """The scenario's closed loop as a system: controller (sampled) then plant
    (integrating), and the tracker first when the description has no nominal law.

    Raises
    ------
    CouplingError
        The FMUs do not fit (checked on their model descriptions before anything runs).
    """
    system = load_description(scenario.description)
    model = resolve_model(scenario.plant_ref)
    ctl_params = dict(scenario.controller_parameters)
    ctl_params.update(options.controller_parameters or {})
    if options.mode:
        ctl_params["mode"] = options.mode
    plant_params = dict(scenario.plant_parameters)
    if scenario.x0 is not None:
        plant_params.update({f"x0[{i + 1}]": float(v) for i, v in enumerate(scenario.x0)})
    if options.interface == "cs":
        plant_params.update(integrator="rk4", substeps=options.substeps)
    check_coupling(fmu_variables(fmus["controller"], "controller"), fmu_variables(fmus["plant"], "plant"),
                   model.state_names, model.input_names)
    components = [
        ComponentSpec("controller", Path(fmus["controller"]), ctl_params),
        ComponentSpec("plant", Path(fmus["plant"]), plant_params, integrating=True, interface=options.interface,
                      me_solver=options.me_solver, substeps=options.substeps),
    ]
    connections = [ConnectionSpec("plant", v, "controller", v) for v in model.state_names]
    connections += [ConnectionSpec("controller", v, "plant", v) for v in model.input_names]
    if system.nominal is None:  # the paper: u_nom from the spiral tracker FMU (FMI 2 in every variant)
        if "tracker" not in fmus:
            raise CouplingError("controller 'controller' has u_nom inputs: got no tracker FMU, expected "
                                "fmus['tracker'] (the description has no built-in nominal law)")
        nominal = [f"u_nom[{i + 1}]" for i in range(system.m)]
        components.insert(0, ComponentSpec("tracker", Path(fmus["tracker"])))
        connections += [ConnectionSpec("plant", v, "tracker", v) for v in model.state_names]
        connections += [ConnectionSpec("tracker", v, "controller", v) for v in nominal]
    stop = options.stop_time or scenario.stop_time
    step = options.step or scenario.step
    return SystemSpec(f"{scenario.name}-{ctl_params.get('mode', 'default')}-fmi{options.fmi}-{options.interface}",
                      tuple(components), tuple(connections), stop_time=stop, step=step,
                      description=f"rise-cbf scenario {scenario.name}")


def run_scenario(scenario: Scenario, fmus: dict, options: RunOptions,
                 progress: Optional[Callable[[int, int], None]] = None, ssp_path: Optional[Path] = None,
                 pool=None) -> tuple:
    """Write the scenario's system as SSP, run it from that file with ``options.tool``
    (reusing the instances of ``pool``, an InstancePool, when given); returns (Record,
    summary dict)."""
    system = load_description(scenario.description)
    model = resolve_model(scenario.plant_ref)
    spec = scenario_system(scenario, fmus, options)
    record, loaded = run_spec(spec, options.tool, options.coupling, progress, ssp_path, pool)
    values = loaded.parameter_values("controller")
    gains = {k: values[k] for k in GAIN_NAMES}
    summary = evaluate_scenario(scenario, system, model, record, gains, spec.step, spec.stop_time)
    summary.update(scenario=scenario.name, fmi=options.fmi, interface=options.interface,
                   me_solver=options.me_solver if options.interface == "me" else None, tool=options.tool,
                   coupling=resolve_coupling(options.tool, options.coupling))
    return record, summary


def scenario_signals(system, model, record: Record, params: dict) -> dict:
    """x, B, d (the plant's ground truth, relative to the description's drift), d_tilde, ||x_tilde||."""
    n = system.n
    x = np.stack([record.column(f"plant.{v}") for v in model.state_names], axis=1)
    b = np.stack([c for name, c in zip(record.columns, record.data.T) if name.startswith("controller.B[")], axis=1)
    d_true = record.columns_like("plant.d_true", n)
    d_hat = record.columns_like("controller.d_hat", n)
    f_hat = record.columns_like("controller.f_hat", n)
    p = system.bound_params(params)
    # the controller's f_hat = drift + secondary model; the plant's d_true is relative to
    # the drift alone, so the residual the observer must identify is d_true - secondary
    drift = np.array([system.known_drift(t, xk, p) - (0 if system.secondary_model is None else
                                                       np.asarray(system.secondary_model(t, xk, p)))
                      for t, xk in zip(record.t, x)]) if system.drift is not None else np.zeros_like(f_hat)
    d = d_true - (f_hat - drift)
    return {"x": x, "b": b, "d": d, "d_tilde": d - d_hat, "x_tilde_norm": record.column("controller.x_tilde_norm")}


def evaluate_scenario(scenario, system, model, record: Record, gains: dict, step: float, stop: float,
                      tolerance: float = 0.01) -> dict:
    """The verdicts of one scenario run as a flat dict (the paper's keys plus conservativeness)."""
    rate = convergence_rate(gains["alpha"], gains["k_d"])
    summary = {"case": scenario.name, "mode": gains["mode"], "secondary_model": system.secondary_model is not None,
               "beta": float(gains["beta"]), "alpha": float(gains["alpha"]), "k_d": float(gains["k_d"]),
               "d_bar": float(gains["d_bar"]), "k_b": float(gains["k_b"]), "step": float(step),
               "stop_time": float(stop), "steps": int(len(record.t)), "completed": record.completed,
               "error": record.error, "wall_s": round(float(record.wall_s), 3),
               "us_per_step": round(1e6 * record.wall_s / max(1, len(record.t)), 2)}
    if len(record.t) < 3:
        return summary
    sig = scenario_signals(system, model, record, {})
    summary.update(as_dict(
        safety_verdict(record.t, sig["b"]),
        identification_verdict(record.t, sig["d_tilde"], sig["x_tilde_norm"], rate, tolerance),
        gain_verdict(record.t, sig["d"], gains["alpha"], gains["k_d"], gains["beta"],
                     observer_runs=gains["mode"] == "rise", spacing=min(0.01, 10 * step)),
        qp_health(record.column("controller.qp_status"), record.column("controller.qp_residual"),
                  record.column("controller.slack")),
    ))
    summary["closest_approach"] = float(-np.max(sig["b"]))
    summary["mean_du_norm"] = float(np.mean(record.column("controller.du_norm")))
    return summary
