"""Run one scenario through real FMUs: controller (FMI 2 or 3 co-simulation) + plant
(FMI 2 co-simulation, FMI 3 co-simulation, or FMI 3 model exchange integrated by the
harness), and evaluate it with the same verdicts as the paper.

The scenario's nominal law is the description's built-in one, so the loop has two
components: controller (sampled) then plant (integrating). The paper scenario's
description has none: its nominal comes from the spiral tracker FMU, which steps first.
A run may name one of the scenario's presets (``RunOptions.preset``; ``rise-cbf paper``
runs the paper's four cases so).
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Callable, Mapping, Optional

import numpy as np

from rise_cbf.scenarios.scenario import Scenario
from rise_cbf.native_controller.generate import TraceError
from rise_cbf.rise_cbf_filter.rates import convergence_rate
from rise_cbf.rise_cbf_filter.system import load_description
from rise_cbf.rise_cbf_filter.variables import names, nominal_name

from fmpy import read_model_description

from rise_cbf.harness.build.plants import build_plant_fmu
from rise_cbf.harness.build.controller import build_controller_fmu
from rise_cbf.harness.build.native_controller import NativeBuildError, build_native_controller, c_compiler
from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker
from rise_cbf.harness.build.paper_fmus import FMU_SOURCES
from rise_cbf.harness.engines.dispatch import run_spec
from rise_cbf.harness.engines.tools import EXTERNAL, TOOLS, resolve_coupling, variant_refusal
from rise_cbf.harness.fmi.arrays import flat_variables, structural_parameters
from rise_cbf.harness.runs.loop_settings import LoopSettings, controller_parameters, fmu_parameters, monitor_summary, \
    plant_settings, settings_summary, true_barrier
from rise_cbf.harness.engines.master import Record
from rise_cbf.harness.runs.plant_binding import CouplingError, PlantBinding, ground_truth_names, resolve_binding
from rise_cbf.harness.runs.swarm_verdicts import swarm_summary
from rise_cbf.plants.plant_model import resolve_model
from rise_cbf.harness.ssp.system_structure import ComponentSpec, ConnectionSpec, CoupledSystem
from rise_cbf.harness.runs.verdicts import as_dict, gain_verdict, identification_verdict, increment_estimate, measured_identification, \
    qp_health, safety_verdict

FMI_VERSIONS = (2, 3)
INTERFACES = ("cs", "me")
#: Which FMUs a run builds (:func:`build_scenario_fmus`): pythonfmu FMUs, or native (C) ones.
BACKENDS = ("python", "native")
#: The controller parameters the verdicts read (the paper's gains, the mode and the bound form).
GAIN_NAMES = names(group=("gain", "form"))


@dataclass(frozen=True)
class RunOptions:
    """How to run a scenario.

    Attributes
    ----------
    fmi : int
        2 or 3 (both FMUs).
    interface : str
        'cs' or 'me' (the plant; the library's plants offer 'me' in FMI 3 only, a user's
        plant FMU in either version).
    mode : str, optional
        Controller mode override.
    stop_time, step : float, optional
        Overrides of the scenario's.
    me_solver : str
        'rk4' or 'cvode' for model exchange.
    substeps : int
        RK4 substeps per communication step (plant CS 'rk4' integrator and ME 'rk4').
    controller_parameters : dict, optional
        Further controller overrides (e.g. {"beta": 0.0}, or ``--set`` texts {"beta": "2"}),
        typed by the controller FMU's model description.
    tool : str
        'fmpy', 'libcosim' (FMI 2 co-simulation only) or 'ecos' (FMI 2 or 3 co-simulation).
    coupling : str, optional
        'gauss-seidel' or 'jacobi'; each tool's default when None (see :mod:`rise_cbf.harness.engines.dispatch`).
    bound : str, optional
        The controller's ``bound_form`` ('floored', 'theorem', 'sampled'); the scenario's when None.
    sensor_noise : float
        Standard deviation of the Gaussian noise on what the plant sends (0: none; fmpy only).
    noise_seed : int
    preset : str, optional
        One of the scenario's presets (:class:`rise_cbf.scenarios.scenario.Preset`), e.g. the paper's 'rise'.
    tracker_parameters : dict, optional
        Parameters of the tracker FMU (scenarios without a built-in nominal law), e.g. {"gain": 5.0}.
    tolerance : float
        ||d_tilde|| level for the settle time and the identification verdict.
    plant_parameters : dict, optional
        Plant parameter overrides (a user's plant: ``--plant-set``), typed by its model description.
    backend : str
        'python' (pythonfmu FMUs) or 'native': which FMUs :func:`build_scenario_fmus` builds
        (the C controller, and the C plant and tracker where the library has them:
        :func:`backend_plan`); nothing else changes. A run whose FMUs are all native FMI 2
        co-simulation FMUs, coupled Gauss-Seidel without sensor noise, is stepped in C
        (:mod:`rise_cbf.harness.engines.fmpy_engine`).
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
    bound: Optional[str] = None
    sensor_noise: float = 0.0
    noise_seed: int = 0
    preset: Optional[str] = None
    tracker_parameters: Optional[dict] = None
    tolerance: float = 0.01
    plant_parameters: Optional[dict] = None
    backend: str = "python"

    @property
    def loop(self) -> LoopSettings:
        """The bound and noise options (:class:`rise_cbf.harness.runs.loop_settings.LoopSettings`)."""
        return LoopSettings(self.bound, self.sensor_noise, self.noise_seed)

    def __post_init__(self):
        if self.tool not in TOOLS:
            raise ValueError(f"tool: got {self.tool!r}, expected one of {', '.join(TOOLS)}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend: got {self.backend!r}, expected one of {', '.join(BACKENDS)}")
        refusal = variant_refusal(self.tool, self.fmi, self.interface)
        if refusal is not None:
            raise ValueError(refusal)
        resolve_coupling(self.tool, self.coupling)
        if self.fmi not in FMI_VERSIONS:
            raise ValueError(f"fmi: got {self.fmi!r}, expected 2 or 3")
        if self.interface not in INTERFACES:
            raise ValueError(f"interface: got {self.interface!r}, expected 'cs' or 'me'")
        self.loop.check_tool(self.tool)
        if not (isinstance(self.tolerance, (int, float)) and self.tolerance > 0):
            raise ValueError(f"tolerance: got {self.tolerance!r}, expected a number > 0")


def scenario_preset(scenario: Scenario, name: Optional[str]):
    """The scenario's :class:`rise_cbf.scenarios.scenario.Preset` called ``name`` (None for None)."""
    if name is None:
        return None
    if name not in scenario.presets:
        raise ValueError(f"preset: got {name!r}, expected one of {', '.join(scenario.presets) or '(none)'} "
                         f"(the presets of scenario {scenario.name})")
    return scenario.presets[name]


def check_backend(backend: str) -> None:
    """What the native backend needs at build time, before anything is built: a C compiler
    and CasADi. Raises :class:`rise_cbf.harness.build.native_controller.NativeBuildError` saying what to
    install (or ValueError for an unknown backend); nothing for 'python'."""
    if backend not in BACKENDS:
        raise ValueError(f"backend: got {backend!r}, expected one of {', '.join(BACKENDS)}")
    if backend == "python":
        return
    c_compiler()
    try:
        import casadi  # noqa: F401  (optional dependency: the native backend's, at build time only)
    except ImportError:
        raise NativeBuildError("casadi not found: the native backend traces the description with CasADi at build "
                               "time: pip install '.[native]' (casadi 3.8.2) or use --backend python") from None


#: What a component's FMU is, as :func:`backend_plan` and :func:`component_kinds` say it.
NATIVE, PYTHON = "native (C)", "python (pythonfmu)"


def _native_plant_serves(fmi: int, interface: str) -> bool:
    """The library's native plants: co-simulation, FMI 2 and 3 (an FMI 2 plant is always CS)."""
    return fmi == 2 or interface == "cs"


def backend_plan(scenario: Scenario, options: "RunOptions", system=None) -> dict:
    """{role: what its FMU will be} for a run of ``scenario`` with ``options``: with the native
    backend the controller is always native (FMI 2 or 3), the library's plant native for
    co-simulation in FMI 2 and FMI 3 (the native plants are co-simulation only: model exchange,
    ``interface='me'``, keeps the Python FMI 3 plant), the tracker native (an FMI 2 FMU, also in
    FMI 3 runs); a user's plant or nominal FMU is used as given ('yours'). A plant model CasADi
    cannot trace falls back to the Python plant at build time (:func:`build_scenario_fmus`),
    which the run's ``components`` then shows."""
    system = load_description(scenario.description) if system is None else system
    native = options.backend == "native"
    plan = {"controller": NATIVE if native else PYTHON}
    if scenario.plant_fmu is not None:
        plan["plant"] = "yours"
    else:
        plan["plant"] = NATIVE if native and _native_plant_serves(options.fmi, options.interface) else PYTHON
    if system.nominal is None:
        plan["tracker"] = "yours" if scenario.nominal_fmu is not None else (NATIVE if native else PYTHON)
    return plan


def plan_text(plan: dict, options: "RunOptions") -> str:
    """One line: the backend, what each component is and which stepping loop will run."""
    parts = ", ".join(f"{role} {what}" for role, what in plan.items())
    coupling = resolve_coupling(options.tool, options.coupling)
    if options.tool != "fmpy":
        loop = f"stepped by {options.tool}"
    elif all(v == NATIVE for v in plan.values()) and coupling == "gauss-seidel" and not options.sensor_noise > 0 \
            and options.fmi == 2:
        loop = "stepping loop in C (all native, Gauss-Seidel)"
    elif any(v == PYTHON for v in plan.values()):
        loop = "stepping loop in Python (a Python component)"
    elif options.fmi != 2:  # rise_cbf.harness.engines.c_loop steps FMI 2 co-simulation instances only
        loop = "stepping loop in Python (FMI 3: the C loop steps FMI 2 co-simulation FMUs only)"
    elif coupling == "jacobi" or options.sensor_noise > 0:
        loop = f"stepping loop in Python ({'Jacobi coupling' if coupling == 'jacobi' else 'sensor noise'})"
    else:
        loop = "stepping loop in C if your FMUs are native FMI 2 co-simulation ones, else in Python"
    return f"backend {options.backend}: {parts}; {loop}"


def component_kinds(fmus: dict, scenario: Optional[Scenario] = None) -> dict:
    """{role: 'native (C)' or 'python (pythonfmu)'} of the FMU files a run uses (read from
    each archive: a pythonfmu FMU names its slave module in ``resources/slavemodule.txt``);
    a user's own plant or nominal FMU is marked 'yours, ...'."""
    out = {}
    for role, path in fmus.items():
        try:
            with zipfile.ZipFile(path) as z:
                python = "resources/slavemodule.txt" in z.namelist()
        except (OSError, zipfile.BadZipFile):  # a folder or unreadable: say nothing wrong
            python = None
        kind = "unknown" if python is None else (PYTHON if python else NATIVE)
        own = scenario is not None and ((role == "plant" and scenario.plant_fmu is not None) or
                                        (role == "tracker" and scenario.nominal_fmu is not None))
        out[role] = f"yours, {kind}" if own else kind
    return out


def build_scenario_fmus(scenario: Scenario, fmu_dir: Path, fmi: int, system=None, backend: str = "python",
                        interface: str = "cs") -> dict:
    """Controller and plant FMUs of a scenario for one FMI version (built if missing),
    and the tracker FMU (FMI 2) when the description has no built-in nominal law. A
    user's plant (``scenario.plant_fmu``) and nominal FMU (``scenario.nominal_fmu``) are
    used as they are. ``system``: the scenario's description, when the caller has loaded it.

    ``backend`` 'native': the controller is built by
    :func:`rise_cbf.harness.build.native_controller.build_native_controller` from the same description
    (``<name>Controller_native[_fmi3].fmu``, built if missing), the library's plant by
    :func:`rise_cbf.harness.build.native_plants.build_native_plant` in the run's FMI version
    (``<name>_native.fmu``, FMI 3 ``<name>Fmi3_native.fmu``; co-simulation only, so the
    ``interface='me'`` of an FMI 3 run, which the caller says with ``interface``, keeps the
    Python plant; a plant model CasADi cannot trace: the Python plant too, which the run's
    ``components`` then shows), the tracker by ``build_native_tracker`` (FMI 2, also in FMI 3
    runs) (:func:`backend_plan`)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend: got {backend!r}, expected one of {', '.join(BACKENDS)}")
    fmu_dir = Path(fmu_dir)
    system = load_description(scenario.description) if system is None else system
    native = backend == "native"
    if native:
        check_backend(backend)
    extra = {}
    if system.nominal is None:
        if scenario.nominal_fmu is not None:
            extra["tracker"] = Path(scenario.nominal_fmu)
        elif native:
            extra["tracker"] = build_native_tracker(fmu_dir)
        else:
            extra["tracker"] = FMU_SOURCES["tracker"].build(fmu_dir)
    if native:
        controller = fmu_dir / f"{system.name}Controller_native{'' if fmi == 2 else '_fmi3'}.fmu"
        if not controller.is_file():
            try:
                controller = build_native_controller(scenario.description, fmu_dir, fmi_version=fmi)
            except TraceError as err:
                raise TraceError(f"{err} (--backend native translates the description into C; --backend python "
                                 "runs it as written)") from None
    else:
        controller = fmu_dir / f"{system.name}Controller{'' if fmi == 2 else '_fmi3'}.fmu"
        if not controller.is_file():
            controller = build_controller_fmu(scenario.description, fmu_dir, fmi_version=fmi, n_samples=100)
    if scenario.plant_fmu is not None:
        plant = Path(scenario.plant_fmu)
    elif native and _native_plant_serves(fmi, interface):
        try:
            plant = build_native_plant(scenario.plant_ref, fmu_dir, fmi_version=fmi)
        except TraceError:  # a plant model CasADi cannot trace: the Python plant (components says so)
            plant = build_plant_fmu(scenario.plant_ref, fmu_dir, fmi_version=fmi)
    else:
        plant = build_plant_fmu(scenario.plant_ref, fmu_dir, fmi_version=fmi)
    return {"controller": controller, "plant": plant, **extra}


def check_controller(controller, state_names, input_names) -> None:
    """The controller FMU reads every state and writes every input of the description;
    raise CouplingError naming what is missing (a controller built from another description).

    ``controller`` has ``.name`` and ``.variables`` (a name -> variable mapping): an FMU
    instance, or :func:`fmu_variables` of an FMU file.
    """
    missing = [f"controller input '{name}'" for name in state_names if name not in controller.variables]
    missing += [f"controller output '{name}'" for name in input_names if name not in controller.variables]
    if missing:
        raise CouplingError(f"controller '{controller.name}' does not fit the description: missing "
                            + "; ".join(missing))


def fmu_variables(path: Path, name: str) -> SimpleNamespace:
    """``.name`` and ``.variables`` of an FMU file, for :func:`check_controller` and
    :func:`rise_cbf.harness.runs.plant_binding.resolve_binding`."""
    md = read_model_description(str(path), validate=False)
    return SimpleNamespace(name=name, variables={v.name: v for v in md.modelVariables})


def scenario_binding(scenario: Scenario, system, plant_fmu: Path,
                     plant_parameters: Optional[Mapping] = None) -> PlantBinding:
    """How the scenario's plant FMU stands for the description (by name, or by
    ``scenario.connect``; FMI 3 array elements at the sizes ``plant_parameters``, the
    ``--plant-set`` values, give them); CouplingError naming each mismatch and its candidates."""
    md = read_model_description(str(plant_fmu), validate=False)
    settings = plant_settings(plant_parameters, md, Path(plant_fmu).name) if plant_parameters else {}
    structural = {k: v for k, v in settings.items() if k in structural_parameters(md)}
    return resolve_binding(system.state_names, system.input_names, flat_variables(md, structural),
                           scenario.connect, plant=f"plant FMU {Path(plant_fmu).name}")


def nominal_connections(system, binding: PlantBinding, nominal_fmu: Path) -> list:
    """The connections of a nominal FMU: its inputs named like the description's states
    from the plant, its ``u_nom[i]`` outputs to the controller; CouplingError when it has
    no ``u_nom[i]`` or reads something else."""
    nominal = fmu_variables(nominal_fmu, Path(nominal_fmu).name)
    wanted = [f"u_nom[{i + 1}]" for i in range(system.m)]
    problems = [f"output '{v}'" for v in wanted
                if v not in nominal.variables or nominal.variables[v].causality != "output"]
    state_of = dict(zip(system.state_names, binding.states))
    inputs = [k for k, v in nominal.variables.items() if v.causality == "input"]
    problems += [f"input '{v}' is not a state of the description ({', '.join(system.state_names)})"
                 for v in inputs if v not in state_of]
    if problems:
        raise CouplingError(f"nominal FMU {nominal.name} does not fit the description: " + "; ".join(problems))
    connections = [ConnectionSpec("plant", state_of[v], "tracker", v) for v in inputs]
    return connections + [ConnectionSpec("tracker", v, "controller", v) for v in wanted]


def coupled_system(scenario: Scenario, fmus: dict, options: RunOptions, system=None,
                   binding: Optional[PlantBinding] = None) -> CoupledSystem:
    """The scenario's closed loop as a system: controller (sampled) then plant
    (integrating), and the tracker first when the description has no nominal law.
    ``system`` and ``binding``: the loaded description and the plant's binding, when the
    caller has them (a description is loaded once per run).

    Raises
    ------
    CouplingError
        The FMUs do not fit (checked on their model descriptions before anything runs).
    """
    if options.interface == "me" and read_model_description(str(fmus["plant"]), validate=False).modelExchange is None:
        raise ValueError(f"interface 'me': the plant FMU {Path(fmus['plant']).name} has no model exchange, expected "
                         "one that offers it (the library's FMI 2 plants are co-simulation only: --fmi 3)")
    system = load_description(scenario.description) if system is None else system
    preset = scenario_preset(scenario, options.preset)
    binding = (scenario_binding(scenario, system, fmus["plant"], options.plant_parameters) if binding is None
               else binding)
    types, starts = fmu_parameters(fmus["controller"])
    base = dict(scenario.controller_parameters)
    base.update(preset.controller_parameters if preset is not None else {})
    ctl_params = controller_parameters(base, options.controller_parameters or {},
                                       options.loop, types, starts, resolve_coupling(options.tool, options.coupling),
                                       system.n, Path(fmus["controller"]).name)
    if options.mode:
        ctl_params["mode"] = options.mode
    plant_params = dict(scenario.plant_parameters)
    if scenario.x0 is not None:
        plant_params.update({f"x0[{i + 1}]": float(v) for i, v in enumerate(scenario.x0)})
    if options.interface == "cs" and scenario.plant_fmu is None:  # the library's plants: RK4 substeps
        plant_params.update(integrator="rk4", substeps=options.substeps)
    if options.interface == "cs":
        plant_params.update(preset.plant_parameters if preset is not None else {})
    if options.plant_parameters:
        plant_params.update(plant_settings(options.plant_parameters,
                                           read_model_description(str(fmus["plant"]), validate=False),
                                           Path(fmus["plant"]).name))
    check_controller(fmu_variables(fmus["controller"], "controller"), system.state_names, system.input_names)
    components = [
        ComponentSpec("controller", Path(fmus["controller"]), ctl_params),
        ComponentSpec("plant", Path(fmus["plant"]), plant_params, integrating=True, interface=options.interface,
                      me_solver=options.me_solver, substeps=options.substeps),
    ]
    connections = [ConnectionSpec("plant", p, "controller", v) for v, p in zip(system.state_names, binding.states)]
    connections += [ConnectionSpec("controller", v, "plant", p) for v, p in zip(system.input_names, binding.inputs)]
    if system.nominal is None:  # u_nom from a nominal FMU (the paper's spiral tracker)
        if "tracker" not in fmus:
            raise CouplingError("controller 'controller' has u_nom inputs: got no nominal FMU, expected "
                                "fmus['tracker'] (the description has no built-in nominal law)")
        components.insert(0, ComponentSpec("tracker", Path(fmus["tracker"]), dict(options.tracker_parameters or {})))
        connections += nominal_connections(system, binding, fmus["tracker"])
    stop = options.stop_time or scenario.stop_time
    step = options.step or scenario.step
    name = f"{scenario.name}-{ctl_params.get('mode', 'default')}-fmi{options.fmi}-{options.interface}"
    what = f"rise-cbf scenario {scenario.name}"
    if preset is not None:
        name, what = f"{scenario.name}-{preset.name}", f"{what}, preset {preset.name}: {preset.description}"
    return CoupledSystem(name, tuple(components), tuple(connections), stop_time=stop, step=step, description=what)


def run_scenario(scenario: Scenario, fmus: dict, options: RunOptions,
                 progress: Optional[Callable[[int, int], None]] = None, ssp_path: Optional[Path] = None,
                 pool=None, system=None, binding: Optional[PlantBinding] = None) -> tuple:
    """Write the scenario's system as SSP, run it from that file with ``options.tool``
    (reusing the instances of ``pool``, an InstancePool, when given); returns (Record,
    summary dict). ``system``, ``binding``: as for :func:`coupled_system`."""
    system = load_description(scenario.description) if system is None else system
    preset = scenario_preset(scenario, options.preset)
    binding = (scenario_binding(scenario, system, fmus["plant"], options.plant_parameters) if binding is None
               else binding)
    spec = coupled_system(scenario, fmus, options, system=system, binding=binding)
    record, loaded = run_spec(spec, options.tool, options.coupling, progress, ssp_path, pool,
                              noise=options.loop.noise())
    values = loaded.parameter_values("controller")
    read_back = record.parameters_read.get("controller", {})
    values.update(read_back)  # what the FMU ran with (a binding that did not arrive stops the run)
    gains = {k: values[k] for k in GAIN_NAMES}
    params = {k: values[k] for k in system.params if k in values}
    coupling = resolve_coupling(options.tool, options.coupling)
    summary = evaluate_scenario(scenario, system, binding, record, gains, spec.step, spec.stop_time,
                                tolerance=options.tolerance, params=params,
                                derivative_spacing=preset.derivative_spacing if preset is not None else None,
                                coupling=coupling)
    if preset is not None:
        summary.update(case=preset.name, preset=preset.name, description=preset.description,
                       paper=dict(preset.reference))
    if any(c.name == "tracker" for c in spec.components):
        tracker = loaded.parameter_values("tracker")
        summary["tracker_gain"] = float(tracker["gain"]) if "gain" in tracker else None
    summary.update(scenario=scenario.name, fmi=options.fmi, interface=options.interface,
                   me_solver=options.me_solver if options.interface == "me" else None, tool=options.tool,
                   coupling=coupling, backend=options.backend, components=component_kinds(fmus, scenario),
                   stepping_loop=options.tool if options.tool in EXTERNAL else record.stepping_loop)
    if summary["stepping_loop"] == "python" and record.stepping_loop_reason:
        summary["stepping_loop_reason"] = record.stepping_loop_reason
    if scenario.plant_fmu is not None:
        summary.update(plant_fmu=str(scenario.plant_fmu), description_file=str(scenario.description),
                       nominal_fmu=None if scenario.nominal_fmu is None else str(scenario.nominal_fmu),
                       connections={"states": dict(zip(system.state_names, binding.states)),
                                    "inputs": dict(zip(system.input_names, binding.inputs)),
                                    "ground_truth": None if binding.ground_truth is None else
                                    dict(zip(ground_truth_names(system.n), binding.ground_truth))})
    summary.update(settings_summary(options.loop, values, spec.step))
    summary["description_parameters"] = params
    summary["parameters_read_back"] = dict(read_back)
    plant_read = record.parameters_read.get("plant", {})
    if plant_read:
        summary["plant_parameters_read_back"] = dict(plant_read)
    return record, summary


def _binding_of(system, plant) -> PlantBinding:
    """A PlantBinding, or the library's by-name binding of a PlantModel (``.state_names``)."""
    if isinstance(plant, PlantBinding):
        return plant
    return PlantBinding.identity(plant.state_names, getattr(plant, "input_names", system.input_names))


def _nominal_of(system, record: Record, x: np.ndarray, p: dict) -> Optional[np.ndarray]:
    """u_nom (N, m) as the loop had it: the controller's ``<input>_nom`` outputs (a
    built-in nominal law) or the nominal FMU's outputs of those names (the tracker);
    recomputed from the description's nominal law on the recorded states when neither
    was recorded; None without any."""
    columns = []
    for v in system.input_names:
        found = next((c for c in (f"controller.{nominal_name(v)}", f"tracker.{nominal_name(v)}")
                      if c in record.columns), None)
        if found is None:
            break
        columns.append(record.column(found))
    if len(columns) == system.m:
        return np.stack(columns, axis=1)
    if system.nominal is None or len(x) == 0:
        return None
    return np.array([np.asarray(system.nominal(t, xk, p), dtype=float).ravel() for t, xk in zip(record.t, x)])


def _initial_input(system, record: Record) -> np.ndarray:
    """The controller's u as the engine read it after initialization (what a Jacobi step hands
    the plant for the first step)."""
    if record.initial is None:
        raise ValueError("a Jacobi record: got no outputs after initialization (Record.initial), expected the "
                         "engine's reading of them (the input the plant held over the first step)")
    return np.array([record.initial[record.columns.index(f"controller.{v}")] for v in system.input_names])


def scenario_signals(system, plant, record: Record, params: dict, coupling: str = "gauss-seidel") -> dict:
    """What the verdicts and reports read from a record.

    ``plant``: the :class:`rise_cbf.harness.runs.plant_binding.PlantBinding` (or a library
    PlantModel, bound by name). Keys: x; B (the description's barrier at the plant's
    recorded state: ``b``, ``b_true``); the controller's ``B[i]`` outputs
    (``b_measured``: at the state it used); ``ground_truth`` (whether the plant gave
    ``d_true``); d and d_tilde; ||x_tilde||; ``d_estimate`` (d from the recorded
    increments, :func:`rise_cbf.harness.runs.verdicts.increment_estimate`) and ``d_residual``
    (d_estimate - d_hat); ``u`` (the controller's safe input, (N, m)) and ``u_nom``
    (the nominal input, (N, m), or None: see :func:`_nominal_of`).

    With ground truth, d is the plant's d_true relative to the controller's known part
    (the description's drift, plus its secondary model when that is on); without it, d
    and d_tilde are the increment estimates (their CSV columns say so: ``ground_truth``).
    """
    binding = _binding_of(system, plant)
    n = system.n
    x = np.stack([record.column(f"plant.{v}") for v in binding.states], axis=1)
    b_measured = np.stack([c for name, c in zip(record.columns, record.data.T) if name.startswith("controller.B[")],
                          axis=1)
    b = true_barrier(record, system, binding.states, params)
    d_hat = record.columns_like("controller.d_hat", n)
    f_hat = record.columns_like("controller.f_hat", n)
    u = np.stack([record.column(f"controller.{v}") for v in system.input_names], axis=1)
    p = system.bound_params(params)
    estimate = increment_estimate(record.t, x, u, f_hat, [system.gain(t, xk, p) for t, xk in zip(record.t, x)],
                                  u_before=_initial_input(system, record) if coupling == "jacobi" else None)
    out = {"x": x, "b": b, "b_true": b, "b_measured": b_measured, "d_estimate": estimate,
           "d_residual": estimate - d_hat, "x_tilde_norm": record.column("controller.x_tilde_norm"),
           "ground_truth": binding.ground_truth is not None, "u": u, "u_nom": _nominal_of(system, record, x, p)}
    if binding.ground_truth is None:
        out.update(d=estimate, d_tilde=estimate - d_hat)
        return out
    d_true = np.stack([record.column(f"plant.{v}") for v in binding.ground_truth], axis=1)
    # the controller's f_hat = drift + secondary model; the plant's d_true is relative to
    # the drift alone, so the residual the observer must identify is d_true - secondary
    drift = np.array([system.known_drift(t, xk, p) - (0 if system.secondary_model is None else
                                                       np.asarray(system.secondary_model(t, xk, p)))
                      for t, xk in zip(record.t, x)]) if system.drift is not None else np.zeros_like(f_hat)
    d = d_true - (f_hat - drift)
    out.update(d=d, d_tilde=d - d_hat)
    return out


def evaluate_scenario(scenario, system, plant, record: Record, gains: dict, step: float, stop: float,
                      tolerance: float = 0.01, params: Optional[dict] = None,
                      derivative_spacing: Optional[float] = None, coupling: str = "gauss-seidel") -> dict:
    """The verdicts of one scenario run as a flat dict (the paper's keys plus conservativeness).

    Safety is judged on the description's barrier at the plant's recorded state, with the
    description's ``params`` of the run (its defaults when None). With ground truth
    (the plant's ``d_true``), identification is Theorem 1's envelope on ||d_tilde|| and
    c1, c2 come from d; without it (``identification_basis`` 'measured'),
    identification is Remark 6's envelope on ||x_tilde|| with the bound d_bar +
    ||d_hat(0)|| on ||d_tilde(0)||, and the residual of d_hat against the increment
    estimate settling below the tolerance, and c1, c2 are estimated from that estimate
    of d (``c1_c2_source``; d_hat itself carries the sign term's chatter). c1 and c2 use central differences over ``derivative_spacing`` s
    (``min(0.01, 10 step)`` when None). ``secondary_model`` is whether the description
    has one and, when it has a ``secondary_model`` parameter (the paper's), whether that is on."""
    rate = convergence_rate(gains["alpha"], gains["k_d"])
    secondary = system.secondary_model is not None and bool((params or {}).get("secondary_model", True))
    summary = {"case": scenario.name, "mode": gains["mode"], "secondary_model": secondary,
               "beta": float(gains["beta"]), "alpha": float(gains["alpha"]), "k_d": float(gains["k_d"]),
               "d_bar": float(gains["d_bar"]), "k_b": float(gains["k_b"]),
               "d_ub_floor": float(gains["d_ub_floor"]), "step": float(step),
               "stop_time": float(stop), "steps": int(len(record.t)), "completed": record.completed,
               "error": record.error, "wall_s": round(float(record.wall_s), 3),
               "us_per_step": round(1e6 * record.wall_s / max(1, len(record.t)), 2)}
    if len(record.t) < 3:
        return summary
    sig = scenario_signals(system, plant, record, params or {}, coupling)
    spacing = min(0.01, 10 * step) if derivative_spacing is None else derivative_spacing
    observer_runs = gains["mode"] == "rise"
    d_hat = record.columns_like("controller.d_hat", system.n)
    measured = measured_identification(record.t, sig["d_residual"], d_hat, sig["x_tilde_norm"], rate,
                                       float(gains["d_bar"]), tolerance)
    if sig["ground_truth"]:
        identification = identification_verdict(record.t, sig["d_tilde"], sig["x_tilde_norm"], rate, tolerance)
        gains_check = gain_verdict(record.t, sig["d"], gains["alpha"], gains["k_d"], gains["beta"],
                                   observer_runs=observer_runs, spacing=spacing)
    else:  # c1, c2 from the increment estimate: d_hat carries the sign term's chatter
        identification = measured  # (robot, 5 s: c2 154 from d_hat, 0.33 from d_true and from d_estimate)
        gains_check = gain_verdict(record.t, sig["d_estimate"], gains["alpha"], gains["k_d"], gains["beta"],
                                   observer_runs=observer_runs, spacing=spacing)
    summary.update(as_dict(
        safety_verdict(record.t, sig["b"]), identification, gains_check,
        qp_health(record.column("controller.qp_status"), record.column("controller.qp_residual"),
                  record.column("controller.slack")),
    ))
    summary["identification_basis"] = "ground truth" if sig["ground_truth"] else "measured"
    summary["c1_c2_source"] = ("d from the plant's d_true" if sig["ground_truth"] else
                               "estimate: d from the recorded state increments (no ground truth)")
    summary["measured_identification"] = as_dict(measured)
    summary["closest_approach"] = float(-np.max(sig["b"]))
    summary["max_barrier_measured"] = float(np.max(sig["b_measured"]))
    summary.update(monitor_summary(record))
    summary["mean_du_norm"] = float(np.mean(record.column("controller.du_norm")))
    summary["controller_warnings"] = int(record.warnings.get("controller", 0))
    if getattr(scenario, "kind", "") == "swarm" and scenario.plant_ref is not None:
        p = system.bound_params(params or {})
        summary.update(swarm_summary(system, resolve_model(scenario.plant_ref), record.t, sig["x"], p, stop, step,
                                     float(p["radius"]), scenario.plant_parameters))
    return summary
