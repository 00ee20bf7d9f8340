"""``rise-cbf matrix``: every scenario in every mode, FMI version and interface, or your own
plant in every mode and engine that can load it."""
from __future__ import annotations

import sys
from pathlib import Path

from rise_cbf.scenarios.library import RUNNABLE as SCENARIOS  # with the large ones (the swarm)

from rise_cbf.harness.commands.checks import check_multiple, check_out, check_settings, scenario_names
from rise_cbf.harness.commands.results import print_backend, run_jobs_and_report
from rise_cbf.harness.commands.run import scenario_of
from rise_cbf.harness.commands.user_errors import description_failure
from rise_cbf.harness.engines.tools import FMI_VERSIONS, LOADS, TOOLS, loads, variants_of
from rise_cbf.harness.runs.jobs import Job
from rise_cbf.harness.runs.loop_settings import loop_from_args, parse_settings
from rise_cbf.harness.runs.scenario_run import RunOptions, check_backend


def main(args) -> int:
    """``rise-cbf matrix``: the jobs of every scenario, mode, variant and tool asked for."""
    if args.system is not None or args.plant is not None:
        return _own_plant_matrix(args)
    allowed = list(SCENARIOS)
    try:
        overrides = parse_settings(args.set)
        loop = loop_from_args(args)
        for tool in scenario_names(args.tools, TOOLS):
            loop.check_tool(tool)
        scenarios = scenario_names(args.scenarios, allowed) if args.scenarios else allowed
        modes = scenario_names(args.modes, ("rise", "robust", "model"))
        variants = scenario_names(args.variants, ("fmi2-cs", "fmi3-cs", "fmi3-me"))
        tools = scenario_names(args.tools, TOOLS)
        for tool in tools:
            if not variants_of(tool, variants):
                raise ValueError(f"--tools {tool}: got --variants {args.variants}, expected "
                                 f"{' or '.join(variants_of(tool, ('fmi2-cs', 'fmi3-cs', 'fmi3-me')))} among them "
                                 f"({tool} loads {LOADS[tool]})")
        for name in scenarios:
            stop = args.paper_stop_time if name == "paper" else SCENARIOS[name].stop_time
            check_multiple(stop, args.step or SCENARIOS[name].step, f"scenario {name}: ")
            check_settings(SCENARIOS[name], RunOptions(controller_parameters=overrides, bound=loop.bound,
                                                       sensor_noise=loop.sensor_noise,
                                                       coupling=args.coupling if "fmpy" in tools else None,
                                                       tool="fmpy" if "fmpy" in tools else tools[0]))
        check_out(Path(args.out), args.force)
        check_backend(args.backend)
    except ValueError as err:
        print(f"rise-cbf matrix: {err}", file=sys.stderr)
        return 2
    for tool in tools:
        if tool in LOADS and variants_of(tool, variants) != variants:
            print(f"rise-cbf matrix: {tool} runs the {', '.join(variants_of(tool, variants))} variant"
                  f"{'s' if len(variants_of(tool, variants)) > 1 else ''} only (it loads {LOADS[tool]}); "
                  "fmpy runs every variant")
    jobs = []
    for name in scenarios:
        for mode in modes:
            for variant in variants:
                fmi, interface = int(variant[3]), variant[5:]
                stop = args.paper_stop_time if name == "paper" else None
                for tool in tools:
                    if variant not in variants_of(tool, [variant]):
                        continue
                    jobs.append(Job(name, RunOptions(fmi=fmi, interface=interface, mode=mode, stop_time=stop,
                                                     step=args.step, tool=tool,
                                                     coupling=args.coupling if tool == "fmpy" else None,
                                                     controller_parameters=overrides, bound=loop.bound,
                                                     sensor_noise=loop.sensor_noise, noise_seed=loop.noise_seed,
                                                     backend=args.backend)))
    print_backend(jobs)
    return run_jobs_and_report(jobs, args, "matrix.json", keep_ssp=args.keep_ssp)


def _own_plant_matrix(args) -> int:
    """``matrix --system D --plant P``: the user's loop in every mode, with each engine
    that can load the plant (its FMI version and interface are the plant's)."""
    try:
        scenario, fmi, interface = scenario_of(args)
        overrides = parse_settings(args.set)
        plant_overrides = parse_settings(args.plant_set, option="--plant-set")
        loop = loop_from_args(args)
        modes = scenario_names(args.modes, ("rise", "robust", "model"))
        tools = scenario_names(args.tools, TOOLS)
        for tool in tools:
            if not loads(tool, fmi, interface):
                raise ValueError(f"--tools {tool}: the plant is FMI {fmi} {interface}, expected FMI "
                                 f"{' or '.join(str(v) for v in FMI_VERSIONS[tool])} co-simulation ({tool} loads "
                                 f"{LOADS[tool]})")
            loop.check_tool(tool)
        jobs = [Job(scenario, RunOptions(fmi=fmi, interface=interface, mode=mode, stop_time=args.stop_time,
                                         step=args.step, tool=tool, coupling=args.coupling if tool == "fmpy" else None,
                                         me_solver=args.me_solver, controller_parameters=overrides, bound=loop.bound,
                                         sensor_noise=loop.sensor_noise, noise_seed=loop.noise_seed,
                                         plant_parameters=plant_overrides or None, backend=args.backend))
                for mode in modes for tool in tools]
        check_multiple(args.stop_time or scenario.stop_time, args.step or scenario.step)
        for job in jobs:
            check_settings(scenario, job.options)
        check_out(Path(args.out), args.force)
        check_backend(args.backend)
    except ValueError as err:
        if description_failure(err):  # the description's own code failed: main names it
            raise
        print(f"rise-cbf matrix: {err}", file=sys.stderr)
        return 2
    print_backend(jobs)
    return run_jobs_and_report(jobs, args, "matrix.json", keep_ssp=args.keep_ssp)
