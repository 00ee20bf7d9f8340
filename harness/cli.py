"""Command line: ``rise-cbf build | paper | run | matrix | ssp | train-model``."""
from __future__ import annotations

import argparse
import math
import re
import sys
import time
import traceback
from pathlib import Path

from plants.models.paper_example import TRACKER_GAIN
from plants import numeric_perturbation
from scenarios.library import PAPER_STEP, PAPER_STOP_TIME

from harness.engines.dispatch import TOOLS
from harness.runs.loop_settings import add_loop_arguments
from harness.runs.own_plant import add_own_plant_arguments
from harness.ssp.system_structure import COUPLINGS


#: A negative number as a value: argparse's own pattern (``-1``, ``-.5``) misses exponents
#: (``-1e-4``), ``-1.``, ``-inf`` and ``-nan``, and reads ``--step -1e-4`` as a missing value.
NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*(e[-+]?\d+)?|\.\d+(e[-+]?\d+)?|inf(inity)?|nan)$", re.IGNORECASE)


class CliParser(argparse.ArgumentParser):
    """argparse that takes every negative number (``-1e-4`` too) as an option's value, so
    that the option's own validation can refuse it with a message. Subparsers are of the
    same class (``add_subparsers`` creates them with ``type(parent)``); no option of ours
    looks like a negative number, so none is shadowed."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"got {value!r}, expected a finite number > 0")
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"got {value!r}, expected > 0")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected an integer >= 1") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected an integer >= 1")
    return value


#: Files that mark a folder as holding a run's results (``paper``/``run``: summary.json, ``matrix``).
RESULT_FILES = ("summary.json", "matrix.json")


def _check_out(out: Path, force: bool) -> None:
    """Refuse an ``--out`` folder that holds another run's results, unless ``--force``."""
    found = [name for name in RESULT_FILES if (Path(out) / name).exists()]
    if found and not force:
        raise ValueError(f"--out {out}: got a folder holding another run's results ({', '.join(found)}), expected "
                         "an empty or new folder; pass --force to overwrite them")


def _wrote_line(json_path: Path, summaries, out: Path, t0: float) -> str:
    """``wrote ...``: the JSON and the CSVs and plots the runs actually wrote."""
    csvs = sum(1 for s in summaries if s.get("csv"))
    plots = sum(len(s.get("plots") or ()) for s in summaries)
    files = f"{csvs} CSV{'' if csvs == 1 else 's'} and {plots} PNG plot{'' if plots == 1 else 's'} into {out}" \
        if csvs or plots else "no CSV or plot (no run recorded enough steps)"
    return f"wrote {json_path}, {files} ({time.perf_counter() - t0:.0f} s)"


def _build_native(args) -> int:
    """``build --backend native``: the controller in C, no Python at run time (FMI 2 and 3)."""
    from rise_cbf_filter.system import DescriptionError

    from native_controller.generate import TraceError

    from harness.build.paper_fmus import PAPER_DESCRIPTION
    from harness.build.native_controller import NativeBuildError, build_native_controller

    if not args.system and not args.paper_only:
        print("rise-cbf build --backend native: got neither --system FILE nor --paper-only, expected one (the native "
              "backend builds a controller FMU)", file=sys.stderr)
        return 2
    description = Path(args.system) if args.system else PAPER_DESCRIPTION
    try:
        for fmi in (2, 3):
            print(f"controller fmi{fmi} {build_native_controller(description, Path(args.out), fmi_version=fmi)}")
    except (DescriptionError, NativeBuildError) as err:
        print(f"rise-cbf build: {description}: {err}", file=sys.stderr)
        return 2
    except ImportError as err:  # casadi traces the description at build time
        print(f"rise-cbf build --backend native: {err}; install it with pip install '.[native]'", file=sys.stderr)
        return 2
    except TraceError as err:  # a construct CasADi cannot trace, named
        print(f"rise-cbf build: {description}: {err}", file=sys.stderr)
        return 2
    return 0


def cmd_build(args) -> int:
    from harness.build.paper_fmus import build_all

    if args.backend == "native":
        return _build_native(args)
    if args.system:
        from rise_cbf_filter.system import DescriptionError

        from harness.build.controller import build_controller_fmu

        reports = []
        try:
            path = build_controller_fmu(Path(args.system), Path(args.out), n_samples=args.samples, report=reports)
        except DescriptionError as err:
            print(f"rise-cbf build: {args.system}: {err}", file=sys.stderr)
            return 2
        r = reports[0]
        print(f"validated {args.system}: {r.r} barrier components, {r.n_samples} safe-set samples, Jacobian error "
              f"{r.jacobian_max_error:.2e}, Remark 7 margin {r.feasibility_margin:.4g} (worst at "
              f"[{', '.join(f'{v:.6g}' for v in r.worst_point)}], found by {r.found_by}; "
              f"{r.n_feasibility_points} points searched)")
        print(f"controller {path}")
        return 0
    for role, path in build_all(Path(args.out)).items():
        print(f"paper {role:10s} {path}")
    if args.paper_only:
        return 0
    from scenarios.library import SCENARIOS

    from harness.runs.scenario_run import build_scenario_fmus

    # the library's FMUs in a subfolder (the paper's FMI 2 plant and tracker are built there again)
    library = Path(args.out) / "library"
    for name, scenario in SCENARIOS.items():
        for fmi in (2, 3):
            for role, path in build_scenario_fmus(scenario, library, fmi).items():
                print(f"{name:11s} fmi{fmi} {role:10s} {path}")
    return 0


def cmd_paper(args) -> int:
    """The four cases of Sec. V: presets of the ``paper`` scenario, run through the same
    jobs, evaluator, reports and plots as ``rise-cbf run``."""
    from scenarios.library import SCENARIOS

    from harness.engines.dispatch import resolve_coupling
    from harness.runs.loop_settings import loop_from_args, parse_settings
    from harness.runs.report import verdict_table
    from harness.runs.jobs import Job
    from harness.runs.scenario_run import RunOptions
    from harness.training.training_rates import add_training_rates

    presets = SCENARIOS["paper"].presets
    try:
        try:
            cases = _scenario_names(args.cases, presets) if args.cases else list(presets)
        except ValueError as err:
            raise ValueError(f"case: {err}") from None
        _check_out(Path(args.out), args.force)
        coupling = resolve_coupling(args.tool, args.coupling)
        loop = loop_from_args(args)
        loop.check_tool(args.tool)  # before anything is built
        overrides = parse_settings(args.set)  # typed by the built controller, before any run
        _check_multiple(args.stop_time, args.step)
        jobs = [Job("paper", RunOptions(preset=case, stop_time=args.stop_time, step=args.step, tool=args.tool,
                                        coupling=args.coupling, controller_parameters=overrides, bound=loop.bound,
                                        sensor_noise=loop.sensor_noise, noise_seed=loop.noise_seed,
                                        tracker_parameters={"gain": float(args.tracker_gain)},
                                        tolerance=args.tolerance, backend=args.backend)) for case in cases]
        _check_settings(SCENARIOS["paper"], jobs[0].options)  # --set names and types, before any build
        _check_backend(args)
    except ValueError as err:
        print(f"rise-cbf paper: {err}", file=sys.stderr)
        return 2
    out = Path(args.out)
    print(f"running {', '.join(cases)} for {args.stop_time:g} s at h = {args.step:g} s "
          f"({jobs[0].steps()} steps each) with {args.tool} ({coupling} coupling); FMUs in {out / 'fmus'}, "
          f"SSP systems in {out / 'ssp'}")
    if loop.bound or loop.noisy or overrides:
        print(f"bound: {loop.bound or 'each case its own'}; sensor noise: "
              + (f"sigma {loop.sensor_noise:g}, seed {loop.noise_seed}" if loop.noisy else "none")
              + (f"; --set {', '.join(f'{k}={v}' for k, v in overrides.items())}" if overrides else ""))
    _print_backend(jobs)
    # the paper's c1, c2 come from the training data: reported beside the closed-loop ones
    return _run_jobs_and_report(jobs, args, "summary.json", keep_ssp=True, table=verdict_table,
                                csv_interval=args.csv_interval, augment=add_training_rates)


def _scenario_names(text, allowed):
    names = [s.strip() for s in text.split(",") if s.strip()]
    for name in names:
        if name not in allowed:
            raise ValueError(f"got {name!r}, expected one of {', '.join(allowed)}")
    return names


def _matrix_table(summaries) -> str:
    columns = ("label", "tool", "bound", "safe", "max_barrier", "closest_approach", "mean_du_norm", "identified",
               "dtilde_floor", "worst_envelope_ratio", "gain_condition_met", "beta_required", "qp_failures")
    header = ["run", "tool", "bound", "safe", "max B", "closest", "mean|u-u_nom|", "ident.", "floor", "env.ratio",
              "(7) met", "beta req", "QP fails"]
    formats = {"max_barrier": "+.3e", "closest_approach": ".3e"}  # margins of ~1e-3 need the digits
    #: without ground truth, the measured figures (harness.runs.verdicts.MeasuredIdentification)
    measured = {"dtilde_floor": "d_residual_floor", "worst_envelope_ratio": "xtilde_worst_ratio"}
    rows = []
    for s in summaries:
        cells = []
        for key in columns:
            v = s.get(measured[key] if s.get("identification_basis") == "measured" and key in measured else key)
            if isinstance(v, bool):
                cells.append("yes" if v else "NO")
            elif isinstance(v, float):
                cells.append(format(v, formats.get(key, ".4g")))
            elif v is None:
                cells.append("n/a")
            else:
                cells.append(str(v))
        rows.append(cells)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    line = lambda cells: "  ".join(c.rjust(w) for c, w in zip(cells, widths))  # noqa: E731
    out = [line(header), line(["-" * w for w in widths])] + [line(r) for r in rows]
    out += [f"{s['label']}: stopped: {s['error']}" for s in summaries if s.get("error")]
    out += [f"{s['label']}: against {s['engine_reference']['label']} ({s['engine_reference']['coupling']}): verdicts "
            f"{'agree' if s['verdicts_agree'] else 'DIFFER'}, largest gap in plant outputs and B "
            f"{s.get('engine_gap', float('nan')):.3g}" for s in summaries if s.get("engine_reference")]
    return "\n".join(out)


def _run_jobs_and_report(jobs, args, json_name, keep_ssp: bool, table=None, csv_interval: float = 0.01,
                         augment=None) -> int:
    """Run the jobs (:func:`harness.runs.jobs.run_jobs`), write ``json_name``, print
    ``table(summaries)`` (the matrix table by default) and what was written; for a
    ``run`` or ``paper`` whose runs all failed before recording, only their errors.
    ``augment(summaries)`` adds figures that are not a run's own before they are written."""
    import json

    from harness.runs.loop_settings import SettingError
    from harness.runs.plant_binding import CouplingError
    from harness.runs.jobs import run_jobs

    out = Path(args.out)
    t0 = time.perf_counter()
    try:
        summaries = run_jobs(jobs, out, workers=args.workers, csv_interval=csv_interval,
                             show_progress=not args.no_progress, keep_ssp=keep_ssp)
    except (SettingError, CouplingError) as err:  # raised after the build, before any run
        print(f"rise-cbf {args.command}: {err}", file=sys.stderr)
        return 2
    if args.command in ("run", "paper") and not any(s.get("csv") for s in summaries):
        # the runs failed before they recorded anything: their errors, and no results to write
        for s in summaries:
            print(f"rise-cbf {args.command}: {s['label']}: {s.get('error') or 'recorded fewer than 3 steps'}",
                  file=sys.stderr)
        return _exit_code(summaries) or 1
    if augment is not None:
        augment(summaries)
    with open(out / json_name, "w") as fh:
        json.dump(summaries, fh, indent=2)
        fh.write("\n")
    print((table or _matrix_table)(summaries))
    print(_wrote_line(out / json_name, summaries, out, t0))
    return _exit_code(summaries)


def _exit_code(summaries) -> int:
    """0 all completed, 130 interrupted by the user (what a shell reports for SIGINT), 1 otherwise."""
    from harness.runs.processes import was_interrupted

    if was_interrupted(summaries):
        return 130
    return 0 if all(s.get("completed") for s in summaries) else 1


def cmd_run(args) -> int:
    """One scenario of the library, or the user's own description and plant FMU
    (``--system D --plant P``), through the jobs of :mod:`harness.runs.jobs`."""
    from harness.runs.loop_settings import loop_from_args, parse_settings
    from harness.runs.jobs import Job
    from harness.runs.scenario_run import RunOptions

    try:
        scenario, fmi, interface = _run_scenario_of(args)
        # --set values stay text here: they are typed by the controller's parameters
        overrides = parse_settings(args.set)
        plant_overrides = parse_settings(args.plant_set, option="--plant-set")
        loop = loop_from_args(args)
        options = RunOptions(fmi=fmi, interface=interface, mode=args.mode, stop_time=args.stop_time,
                             step=args.step, me_solver=args.me_solver, controller_parameters=overrides,
                             tool=args.tool, coupling=args.coupling, bound=loop.bound, sensor_noise=loop.sensor_noise,
                             noise_seed=loop.noise_seed, plant_parameters=plant_overrides or None,
                             backend=args.backend)
        _check_multiple(args.stop_time or scenario.stop_time, args.step or scenario.step)
        _check_settings(scenario, options)
        _check_out(Path(args.out), args.force)
        _check_backend(args)
    except ValueError as err:  # DescriptionError, CouplingError and SettingError are ValueErrors
        if _description_failure(err):  # the description's own code failed: main names it
            raise
        print(f"rise-cbf run: {err}", file=sys.stderr)
        return 2
    job = Job(args.scenario if args.system is None else scenario, options)
    if args.system is not None:
        print(f"running {scenario.name} ({scenario.summary}) for {options.stop_time or scenario.stop_time:g} s at "
              f"h = {options.step or scenario.step:g} s: plant FMI {fmi} {interface}, controller built from "
              f"{Path(args.system).name} into {Path(args.out) / 'fmus'}")
    _print_backend([job])
    return _run_jobs_and_report([job], args, "summary.json", keep_ssp=True)


def _run_scenario_of(args) -> tuple:
    """(Scenario, fmi, interface) of ``rise-cbf run``: a library scenario's name, or
    ``--system`` with ``--plant``."""
    from scenarios.library import SCENARIOS

    named = getattr(args, "scenario", None)
    own = args.system is not None or args.plant is not None
    if own and named is not None:
        raise ValueError(f"got the scenario {named!r} and --system/--plant, expected one of them")
    if not own:
        if args.scenario is None:
            raise ValueError(f"expected a scenario ({', '.join(SCENARIOS)}) or --system DESC.py --plant PLANT.fmu")
        if args.scenario not in SCENARIOS:
            raise ValueError(f"scenario: got {args.scenario!r}, expected one of {', '.join(SCENARIOS)} "
                             "(or --system DESC.py --plant PLANT.fmu for your own)")
        for option in ("nominal", "connect"):
            if getattr(args, option) is not None:
                raise ValueError(f"--{option}: got it with the library scenario {args.scenario!r}, expected it "
                                 "with --system and --plant")
        fmi, interface = args.fmi or 2, args.interface or "cs"
        if interface == "me" and fmi != 3:
            raise ValueError(f"--interface me: got --fmi {fmi}, expected --fmi 3 (the library's FMI 2 plant FMUs are "
                             "co-simulation only; an FMI 2 model-exchange plant of your own runs with --plant)")
        return SCENARIOS[args.scenario], fmi, interface
    if args.system is None or args.plant is None:
        raise ValueError("--system and --plant: got one of them, expected both (your description and your plant FMU)")
    from harness.runs.own_plant import own_plant_scenario
    from harness.runs.plant_binding import read_connect_map

    connect = read_connect_map(Path(args.connect)) if args.connect is not None else None
    own_plant = own_plant_scenario(Path(args.system), Path(args.plant), Path(args.nominal) if args.nominal else None,
                                   connect, args.stop_time, args.step, getattr(args, "interface", None))
    if getattr(args, "fmi", None) is not None and args.fmi != own_plant.fmi:
        raise ValueError(f"--fmi {args.fmi}: the plant FMU is FMI {own_plant.fmi}, expected the same version "
                         "(the controller is built for the plant's)")
    return own_plant.scenario, own_plant.fmi, own_plant.interface


def _check_settings(scenario, options) -> None:
    """``--set`` names, types and the derived settings, against the parameters the
    controller FMU built from the scenario's description will have: before any build."""
    from rise_cbf_filter.system import load_description

    from harness.build.controller import controller_parameter_table
    from harness.engines.dispatch import resolve_coupling
    from harness.runs.loop_settings import controller_parameters

    types, starts = controller_parameter_table(scenario.description)
    controller_parameters(dict(scenario.controller_parameters), options.controller_parameters or {}, options.loop,
                          types, starts, resolve_coupling(options.tool, options.coupling),
                          load_description(scenario.description).n,
                          f"the controller of {Path(scenario.description).name}")


def _check_multiple(stop: float, step: float, what: str = "") -> None:
    """The horizon must be a whole number (>= 3) of steps."""
    n = stop / step
    if abs(n - round(n)) > 1e-6 or round(n) < 3:
        raise ValueError(f"{what}--stop-time {stop:g} must be a multiple (>= 3) of --step {step:g}")


def cmd_matrix(args) -> int:
    from scenarios.library import SCENARIOS

    from harness.runs.loop_settings import loop_from_args, parse_settings
    from harness.runs.jobs import Job
    from harness.runs.scenario_run import RunOptions

    if args.system is not None or args.plant is not None:
        return _matrix_of_own_plant(args)
    allowed = list(SCENARIOS)
    try:
        overrides = parse_settings(args.set)
        loop = loop_from_args(args)
        if loop.noisy and "libcosim" in _scenario_names(args.tools, TOOLS):
            loop.check_tool("libcosim")
        scenarios = _scenario_names(args.scenarios, allowed) if args.scenarios else allowed
        modes = _scenario_names(args.modes, ("rise", "robust", "model"))
        variants = _scenario_names(args.variants, ("fmi2-cs", "fmi3-cs", "fmi3-me"))
        tools = _scenario_names(args.tools, TOOLS)
        if "libcosim" in tools and "fmi2-cs" not in variants:
            raise ValueError(f"--tools libcosim: got --variants {args.variants}, expected fmi2-cs among them "
                             "(libcosim loads FMI 1/2 co-simulation FMUs only)")
        for name in scenarios:
            stop = args.paper_stop_time if name == "paper" else SCENARIOS[name].stop_time
            _check_multiple(stop, args.step or SCENARIOS[name].step, f"scenario {name}: ")
            _check_settings(SCENARIOS[name], RunOptions(controller_parameters=overrides, bound=loop.bound,
                                                        sensor_noise=loop.sensor_noise,
                                                        coupling=args.coupling if "fmpy" in tools else None,
                                                        tool="fmpy" if "fmpy" in tools else "libcosim"))
        _check_out(Path(args.out), args.force)
        _check_backend(args)
    except ValueError as err:
        print(f"rise-cbf matrix: {err}", file=sys.stderr)
        return 2
    if "libcosim" in tools and len(variants) > 1:
        print("rise-cbf matrix: libcosim runs the fmi2-cs variant only (it loads FMI 1/2 co-simulation FMUs); "
              "fmpy runs every variant")
    jobs = []
    for name in scenarios:
        for mode in modes:
            for variant in variants:
                fmi, interface = int(variant[3]), variant[5:]
                stop = args.paper_stop_time if name == "paper" else None
                for tool in tools:
                    if tool == "libcosim" and variant != "fmi2-cs":
                        continue
                    jobs.append(Job(name, RunOptions(fmi=fmi, interface=interface, mode=mode, stop_time=stop,
                                                     step=args.step, tool=tool,
                                                     coupling=args.coupling if tool == "fmpy" else None,
                                                     controller_parameters=overrides, bound=loop.bound,
                                                     sensor_noise=loop.sensor_noise, noise_seed=loop.noise_seed,
                                                     backend=args.backend)))
    _print_backend(jobs)
    return _run_jobs_and_report(jobs, args, "matrix.json", keep_ssp=args.keep_ssp)


def _matrix_of_own_plant(args) -> int:
    """``matrix --system D --plant P``: the user's loop in every mode, with each engine
    that can load the plant (its FMI version and interface are the plant's)."""
    from harness.runs.loop_settings import loop_from_args, parse_settings
    from harness.runs.jobs import Job
    from harness.runs.scenario_run import RunOptions

    try:
        scenario, fmi, interface = _run_scenario_of(args)
        overrides = parse_settings(args.set)
        plant_overrides = parse_settings(args.plant_set, option="--plant-set")
        loop = loop_from_args(args)
        modes = _scenario_names(args.modes, ("rise", "robust", "model"))
        tools = _scenario_names(args.tools, TOOLS)
        if "libcosim" in tools and (fmi, interface) != (2, "cs"):
            raise ValueError(f"--tools libcosim: the plant is FMI {fmi} {interface}, expected FMI 2 co-simulation "
                             "(libcosim loads FMI 1/2 co-simulation FMUs only)")
        if loop.noisy and "libcosim" in tools:
            loop.check_tool("libcosim")
        jobs = [Job(scenario, RunOptions(fmi=fmi, interface=interface, mode=mode, stop_time=args.stop_time,
                                         step=args.step, tool=tool, coupling=args.coupling if tool == "fmpy" else None,
                                         me_solver=args.me_solver, controller_parameters=overrides, bound=loop.bound,
                                         sensor_noise=loop.sensor_noise, noise_seed=loop.noise_seed,
                                         plant_parameters=plant_overrides or None, backend=args.backend))
                for mode in modes for tool in tools]
        _check_multiple(args.stop_time or scenario.stop_time, args.step or scenario.step)
        for job in jobs:
            _check_settings(scenario, job.options)
        _check_out(Path(args.out), args.force)
        _check_backend(args)
    except ValueError as err:
        if _description_failure(err):  # the description's own code failed: main names it
            raise
        print(f"rise-cbf matrix: {err}", file=sys.stderr)
        return 2
    _print_backend(jobs)
    return _run_jobs_and_report(jobs, args, "matrix.json", keep_ssp=args.keep_ssp)


def _naming(file, err) -> str:
    """``FILE: message``, without a second FILE when the message starts with it already."""
    text = str(err)
    return text if text.startswith(f"{file}:") else f"{file}: {text}"


def cmd_ssp(args) -> int:
    """Run any SSP; when it holds one of our controller FMUs, the verdicts, plots and
    summary.json of ``rise-cbf run`` too (:mod:`harness.runs.ssp_verdicts`)."""
    import json

    from harness.engines.dispatch import resolve_coupling, run_system
    from harness.engines.libcosim_engine import LibcosimError
    from harness.fmi.parameters import ParameterMismatch
    from harness.runs.plant_binding import CouplingError
    from harness.runs.report import verdict_table, write_record_csv, write_run_reports
    from harness.ssp.reader import SspError, read_ssp, remove_unpacked
    from harness.runs.ssp_verdicts import ssp_verdicts

    out = Path(args.out)
    try:
        _check_out(out, args.force)
        coupling = resolve_coupling(args.tool, args.coupling)
        system = read_ssp(Path(args.file), stop_time=args.stop_time, step=args.step)
    except (SspError, ValueError) as err:
        print(f"rise-cbf ssp: {_naming(args.file, err)}", file=sys.stderr)
        return 2
    try:
        record = run_system(system, args.tool, coupling)
        try:
            found = ssp_verdicts(record, system, coupling, tolerance=args.tolerance)
        except CouplingError as err:
            print(f"rise-cbf ssp: no verdicts: {err}", file=sys.stderr)
            found = None
    except (SspError, LibcosimError, ParameterMismatch, ValueError) as err:
        print(f"rise-cbf ssp: {_naming(args.file, err)}", file=sys.stderr)
        return 2
    finally:
        remove_unpacked(system)
    out.mkdir(parents=True, exist_ok=True)
    name = system.spec.name
    steps = len(record.t)
    print(f"{name}: {len(system.spec.components)} components, {len(system.spec.connections)} connections, "
          f"{steps} steps of {system.spec.step:g} s with {args.tool} ({coupling} coupling) in {record.wall_s:.2f} s ({1e6 * record.wall_s / max(1, steps):.0f} us/step)")
    if found is None or found[1] is None:
        csv_path = write_record_csv(record, out / f"{name}.csv")
        print(f"wrote {csv_path}" + ("" if found is None else " (too few steps for verdicts)"))
    else:
        summary, signals, loop_record, loop = found
        write_run_reports(loop_record, summary, signals, loop.system.state_names, out, name)
        with open(out / "summary.json", "w") as fh:
            json.dump([summary], fh, indent=2)
            fh.write("\n")
        print(verdict_table([summary]))
        print(f"wrote {out / 'summary.json'}, {out / summary['csv']} and {len(summary['plots'])} PNG plots "
              f"(controller '{loop.controller}', plant '{loop.plant}', identification from "
              f"{summary.get('identification_basis')})")
    if not record.completed:
        print(f"rise-cbf ssp: stopped early: {record.error}", file=sys.stderr)
        return 1
    return 0


def cmd_train_model(args, rest) -> int:
    from harness.training.secondary_model import main as train_main

    return int(train_main(rest) or 0)


def _add_engine_arguments(parser, matrix: bool = False) -> None:
    if matrix:
        parser.add_argument("--tools", default="fmpy", help="comma-separated engines: fmpy, libcosim (default fmpy); "
                                                           "libcosim runs the fmi2-cs variant only")
    else:
        parser.add_argument("--tool", choices=TOOLS, default="fmpy",
                            help="co-simulation engine: fmpy (our master; default) or libcosim (OSP; FMI 2 "
                                 "co-simulation only)")
    parser.add_argument("--coupling", choices=COUPLINGS, default=None,
                        help="how values pass between FMUs within a step, for fmpy: gauss-seidel (default: the paper's "
                             "loop) or jacobi (libcosim's semantics, one-step delay); libcosim is always jacobi")


def _add_backend_argument(parser) -> None:
    parser.add_argument("--backend", choices=("python", "native"), default="python",
                        help="which FMUs to build: python (pythonfmu, default) or native (C, no Python at run time: "
                             "the controller, the library's plant (FMI 2 and 3 co-simulation) and tracker; a plant of "
                             "your own is used as given); all-native FMI 2 runs are stepped in C. Needs gcc and casadi at build "
                             "time (docs/native_controller.md)")


def _print_backend(jobs) -> None:
    """The header line(s) of a native run: what each component is, which stepping loop runs."""
    from harness.runs.scenario_run import backend_plan, plan_text

    lines = []
    for job in jobs:
        if job.options.backend == "python":
            continue
        text = plan_text(backend_plan(job.definition, job.options), job.options)
        label = f"{job.name} fmi{job.options.fmi}-{job.options.interface} {job.options.tool}: "
        if (label, text) not in lines:
            lines.append((label, text))
    if len({t for _, t in lines}) == 1:
        print(lines[0][1])
    else:
        for label, text in lines:
            print(label + text)


def _check_backend(args) -> None:
    """The native backend's build tools, before anything is built (NativeBuildError: what to install)."""
    from harness.runs.scenario_run import check_backend

    check_backend(args.backend)


def make_parser() -> argparse.ArgumentParser:
    parser = CliParser(prog="rise-cbf", description=(
        "RISE disturbance observer + CBF-QP safety filter as FMUs: build them, reproduce the paper's Sec. V."))
    sub = parser.add_subparsers(dest="command", required=True)

    b = sub.add_parser("build", help="build every FMU (the paper's, and the library's FMI 2 and FMI 3 ones into "
                                     "OUT/library), or a controller FMU from a system description")
    b.add_argument("--out", default="fmus", help="output folder (default: ./fmus)")
    b.add_argument("--system", default=None, metavar="FILE.py",
                   help="a system description (defines describe(resources)); builds only its <name>Controller.fmu "
                        "after validating it")
    b.add_argument("--paper-only", action="store_true",
                   help="only the paper's controller, plant and tracker (default: every FMU of the library too)")
    b.add_argument("--samples", type=int, default=300,
                   help="safe-set samples for the validation (Jacobian and Remark 7 checks; default 300)")
    b.add_argument("--backend", choices=("python", "native"), default="python",
                   help="python (pythonfmu, default) or native: the controller in C, no Python at run time, FMI 2 "
                        "and 3 (needs gcc and casadi at build time: pip install '.[native]'; docs/native_controller.md)")
    b.set_defaults(func=cmd_build)

    p = sub.add_parser("paper", help="co-simulate the four cases of Sec. V and write verdicts, CSVs and plots")
    p.add_argument("--out", default="results", help="output folder (default: ./results)")
    p.add_argument("--stop-time", type=_positive_float, default=PAPER_STOP_TIME,
                   help=f"horizon in s (default {PAPER_STOP_TIME:g}: the spiral saturates at r = 5)")
    p.add_argument("--step", type=_positive_float, default=PAPER_STEP,
                   help=f"communication step in s (default {PAPER_STEP:g}, the paper's dt)")
    p.add_argument("--cases", default=None, help="comma-separated subset of dnn-rise,rise,dnn-only,robust (the "
                                                 "paper scenario's presets; default: all)")
    p.add_argument("--workers", type=_positive_int, default=None, help="parallel processes (default: one per core)")
    p.add_argument("--force", action="store_true", help="overwrite the results of another run in --out")
    p.add_argument("--csv-interval", type=_positive_float, default=0.01, help="time between CSV rows in s (default 0.01)")
    p.add_argument("--tolerance", type=_positive_float, default=0.01,
                   help="||d_tilde|| level for the settle time (default 0.01, as in Sec. V-C)")
    p.add_argument("--tracker-gain", type=_positive_float, default=TRACKER_GAIN,
                   help=f"nominal tracker gain K = gain * I in 1/s (default {TRACKER_GAIN:g}; the paper gives no K)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (default: one on stderr)")
    _add_engine_arguments(p)
    _add_backend_argument(p)
    add_loop_arguments(p)
    p.set_defaults(func=cmd_paper)

    r = sub.add_parser("run", help="co-simulate one scenario of the plant library, or your own description with "
                                   "your own plant FMU (--system DESC.py --plant PLANT.fmu)")
    r.add_argument("scenario", nargs="?", default=None,
                   help="paper, acc, robot, timevarying, linear or pendulum (omit with --system/--plant)")
    add_own_plant_arguments(r)
    r.add_argument("--fmi", type=int, choices=(2, 3), default=None,
                   help="FMI version of both FMUs (default 2; with --plant: the plant's)")
    r.add_argument("--interface", choices=("cs", "me"), default=None,
                   help="plant interface: co-simulation (default), or model exchange integrated by the harness "
                        "(FMI 3); with --plant: co-simulation when the plant has it")
    r.add_argument("--mode", choices=("rise", "robust", "model"), default=None,
                   help="controller mode, which chi_i the QP uses: rise (the observer's bound), robust (the worst "
                        "case d_bar, no observer) or model (chi = 0, no observer); default: the scenario's")
    r.add_argument("--me-solver", choices=("rk4", "cvode"), default="rk4",
                   help="integrator of a model-exchange plant (--interface me): rk4 (default) or cvode")
    r.add_argument("--stop-time", type=_positive_float, default=None,
                   help="horizon in s (default: the scenario's; with --plant: its DefaultExperiment)")
    r.add_argument("--step", type=_positive_float, default=None,
                   help="communication step in s (default: the scenario's; with --plant: its DefaultExperiment)")
    r.add_argument("--out", default="results", help="output folder (default: ./results)")
    r.add_argument("--workers", type=_positive_int, default=1, help="parallel processes (default 1)")
    r.add_argument("--force", action="store_true", help="overwrite the results of another run in --out")
    r.add_argument("--no-progress", action="store_true", help="no progress bar (default: one on stderr)")
    _add_engine_arguments(r)
    _add_backend_argument(r)
    add_loop_arguments(r)
    r.set_defaults(func=cmd_run)

    mx = sub.add_parser("matrix", help="every scenario in every mode, FMI version and interface; matrix.json")
    mx.add_argument("--scenarios", default=None, help="comma-separated subset (default: all)")
    mx.add_argument("--paper-stop-time", type=_positive_float, default=20.0,
                    help="horizon of the paper scenario in the matrix (default 20 s; rise-cbf paper runs 50 s)")
    mx.add_argument("--step", type=_positive_float, default=None,
                    help="communication step of every run, s (default: each scenario's)")
    mx.add_argument("--modes", default="rise,robust,model",
                    help="comma-separated controller modes: rise, robust, model (default: all three)")
    mx.add_argument("--variants", default="fmi2-cs,fmi3-cs,fmi3-me",
                    help="comma-separated FMI version and plant interface of the runs: fmi2-cs, fmi3-cs, fmi3-me "
                         "(model exchange; default: all three); ignored with --plant (the plant's own)")
    mx.add_argument("--out", default="matrix", help="output folder (default: ./matrix)")
    mx.add_argument("--workers", type=_positive_int, default=None, help="parallel processes (default: one per core)")
    mx.add_argument("--force", action="store_true", help="overwrite the results of another run in --out")
    mx.add_argument("--no-progress", action="store_true", help="no progress bar (default: one on stderr)")
    mx.add_argument("--keep-ssp", action="store_true",
                    help="keep every run's .ssp system in OUT/ssp (1.5-2.5 MB each; default: not kept)")
    add_own_plant_arguments(mx)
    mx.add_argument("--stop-time", type=_positive_float, default=None,
                    help="horizon of your own plant's runs, s (--plant; default: its DefaultExperiment)")
    mx.add_argument("--me-solver", choices=("rk4", "cvode"), default="rk4",
                    help="integrator of a model-exchange plant (--plant): rk4 (default) or cvode")
    _add_engine_arguments(mx, matrix=True)
    _add_backend_argument(mx)
    add_loop_arguments(mx)
    mx.set_defaults(func=cmd_matrix)

    sp = sub.add_parser("ssp", help="run any SSP system (.ssp archive or folder) with fmpy or libcosim; writes every "
                                    "output to OUT/<system>.csv, and the verdicts, plots and summary.json when it "
                                    "holds one of our controller FMUs")
    sp.add_argument("file", help="the .ssp archive, or a folder holding SystemStructure.ssd")
    sp.add_argument("--stop-time", type=_positive_float, default=None,
                    help="override of the SSD's stop time, s (default: the SSD's)")
    sp.add_argument("--step", type=_positive_float, default=None,
                    help="communication step, s (needed when the SSD has no OSP FixedStepAlgorithm annotation)")
    sp.add_argument("--tolerance", type=_positive_float, default=0.01,
                    help="||d_tilde|| level for the identification verdict (default 0.01)")
    sp.add_argument("--out", default="results", help="output folder (default: ./results)")
    sp.add_argument("--force", action="store_true", help="overwrite the results of another run in --out")
    _add_engine_arguments(sp)
    sp.set_defaults(func=cmd_ssp)

    from harness.cross_check.references import add_parser as add_cross_check_parser

    add_cross_check_parser(sub)  # rise-cbf cross-check (arguments and main in harness/cross_check/references.py)

    from harness.sweep.run import add_parser as add_sweep_parser

    add_sweep_parser(sub)  # rise-cbf sweep (arguments and main in harness/sweep/run.py)

    t = sub.add_parser("train-model", add_help=False,
                       help="retrain the secondary model (needs torch==2.13.0: pip install '.[train]'); writes "
                            "./secondary_model.npz by default, never the shipped model unless --overwrite-shipped; "
                            "options: see rise-cbf train-model --help")
    t.set_defaults(func=None)
    return parser


#: The project's exceptions that report a user's mistake or a failed run, not a bug:
#: (module, class, exit code); 2 for bad input (as argparse), 1 for a run that failed.
#: Looked up in ``sys.modules`` only: a class whose module was never imported was not raised.
USER_ERRORS = (
    ("rise_cbf_filter.system", "DescriptionError", 2),
    ("rise_cbf_filter.config", "ConfigError", 2),
    ("fmi_units", "UnitError", 2),
    ("casadi_trace", "TraceError", 2),
    ("harness.build.native_toolchain", "NativeBuildError", 2),
    ("harness.runs.loop_settings", "SettingError", 2),
    ("harness.runs.plant_binding", "CouplingError", 2),
    ("harness.ssp.reader", "SspError", 2),
    ("harness.fmi.archive", "UnsafeArchiveError", 2),
    ("harness.sweep.spec", "SpecError", 2),
    ("harness.sweep.security", "SchedulerSecurityError", 2),
    ("harness.cross_check.references", "CrossCheckError", 2),
    ("harness.fmi.errors", "FmuCallError", 1),
    ("harness.fmi.parameters", "ParameterMismatch", 1),
    ("harness.engines.libcosim_engine", "LibcosimError", 1),
    ("harness.sweep.run", "ClusterError", 1),
)

#: Module names ``rise_cbf_filter.system.load_description`` gives the description files it imports.
DESCRIPTION_MODULE_PREFIX = "rise_cbf_description_"


def _description_failure(err: BaseException) -> str | None:
    """What went wrong, when ``err`` was raised by the code of a system description file
    (``describe()`` or the module's top level; any exception type: that is the user's
    code, not ours), or the file does not compile; None otherwise."""
    frames = list(traceback.walk_tb(err.__traceback__))
    inside = [(frame, line) for frame, line in frames
              if str(frame.f_globals.get("__name__", "")).startswith(DESCRIPTION_MODULE_PREFIX)]
    if inside:
        frame, line = inside[-1]  # the innermost line of the description
        text = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
        return (f"the system description {frame.f_code.co_filename} failed: {text} (line {line}, in "
                f"{frame.f_code.co_name})")
    if isinstance(err, SyntaxError) and any(frame.f_code.co_name == "load_description" for frame, _ in frames):
        return f"the system description {err.filename} does not compile: {err.msg} (line {err.lineno})"
    return None


def _user_error(err: Exception) -> tuple[str, int] | None:
    """(message, exit code) of an exception that is the user's mistake or a failed run; None
    for anything else, which is a bug and keeps its traceback."""
    found = _description_failure(err)
    if found is not None:
        return found, 2
    for module, name, code in USER_ERRORS:
        cls = getattr(sys.modules.get(module), name, None)
        if isinstance(cls, type) and isinstance(err, cls):
            return str(err), code
    if isinstance(err, OSError) and err.filename is not None:  # a file the run could not read or write
        names = f"{err.filename}" + (f" -> {err.filename2}" if err.filename2 is not None else "")
        return f"{names}: {err.strerror or err}", 1
    return None


def _check_paths(args) -> None:
    """Options naming files and folders, before anything runs: an ``--out`` that cannot be a
    folder (it is a file, or lies under one), a folder given for a file, a description that
    is not a ``.py`` file. Raises ValueError (a usage error)."""
    for dest in ("out", "build_dir"):
        value = getattr(args, dest, None)
        if value is None:
            continue
        option, path = "--" + dest.replace("_", "-"), Path(value)
        if path.exists() and not path.is_dir():
            raise ValueError(f"{option} {value}: got a file, expected a folder (new or existing)")
        for parent in path.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise ValueError(f"{option} {value}: {parent} is a file, expected a folder (the output folder "
                                     "cannot be created under a file)")
                break
    for dest in ("system", "plant", "nominal", "connect"):
        value = getattr(args, dest, None)
        if value is not None and Path(value).is_dir():
            raise ValueError(f"--{dest} {value}: got a folder, expected a file")
    system = getattr(args, "system", None)
    if system is not None and Path(system).is_file() and Path(system).suffix != ".py":
        raise ValueError(f"--system {system}: got a {Path(system).suffix or 'suffix-less'} file, expected a "
                         "Python system description (.py) defining describe(resources)")


def main(argv=None) -> int:
    """``rise-cbf``: exit code 0 on success, 2 for bad input (argparse's, and one line
    ``rise-cbf CMD: error: ...`` for the project's input errors, a file that cannot be an
    ``--out`` folder, or a system description whose code fails), 1 for a failed run, 130
    after Ctrl-C. An exception of any other kind is a bug and keeps its traceback."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = make_parser()
    if argv and argv[0] == "train-model":
        command, run = "train-model", lambda: cmd_train_model(None, argv[1:])
    else:
        args = parser.parse_args(argv)
        command, run = args.command, lambda: args.func(args)
        try:
            _check_paths(args)
        except ValueError as err:
            print(f"rise-cbf {command}: error: {err}", file=sys.stderr)
            return 2
    if numeric_perturbation.ULPS:   # never silently: the tests' hook is on
        print(f"rise-cbf {command}: warning: {numeric_perturbation.ENV_VAR}={numeric_perturbation.ULPS}: every library "
              f"plant's derivative is moved by {numeric_perturbation.ULPS} ulp(s) (the tests' portability mode); "
              "unset it for the plants' own results", file=sys.stderr)
    try:
        return run()
    except Exception as err:
        found = _user_error(err)
        if found is None:
            raise
        message, code = found
        print(f"rise-cbf {command}: error: {message}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
