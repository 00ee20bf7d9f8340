"""``rise-cbf run``: one scenario of the library, or your own description and plant FMU."""
from __future__ import annotations

import sys
from pathlib import Path

from rise_cbf.scenarios.library import RUNNABLE as SCENARIOS  # with the large ones (the swarm)

from rise_cbf.harness.commands.checks import check_multiple, check_out, check_settings
from rise_cbf.harness.commands.results import print_backend, run_jobs_and_report
from rise_cbf.harness.commands.user_errors import description_failure
from rise_cbf.harness.runs.jobs import Job
from rise_cbf.harness.runs.loop_settings import loop_from_args, parse_settings
from rise_cbf.harness.runs.own_plant import own_plant_scenario
from rise_cbf.harness.runs.plant_binding import read_connect_map
from rise_cbf.harness.runs.scenario_run import RunOptions, check_backend


def main(args) -> int:
    """One scenario of the library, or the user's own description and plant FMU
    (``--system D --plant P``), through the jobs of :mod:`rise_cbf.harness.runs.jobs`."""
    try:
        scenario, fmi, interface = scenario_of(args)
        # --set values stay text here: they are typed by the controller's parameters
        overrides = parse_settings(args.set)
        plant_overrides = parse_settings(args.plant_set, option="--plant-set")
        loop = loop_from_args(args)
        options = RunOptions(fmi=fmi, interface=interface, mode=args.mode, stop_time=args.stop_time,
                             step=args.step, me_solver=args.me_solver, controller_parameters=overrides,
                             tool=args.tool, coupling=args.coupling, bound=loop.bound, sensor_noise=loop.sensor_noise,
                             noise_seed=loop.noise_seed, plant_parameters=plant_overrides or None,
                             backend=args.backend)
        check_multiple(args.stop_time or scenario.stop_time, args.step or scenario.step)
        check_settings(scenario, options)
        check_out(Path(args.out), args.force)
        check_backend(args.backend)
    except ValueError as err:  # DescriptionError, CouplingError and SettingError are ValueErrors
        if description_failure(err):  # the description's own code failed: main names it
            raise
        print(f"rise-cbf run: {err}", file=sys.stderr)
        return 2
    job = Job(args.scenario if args.system is None else scenario, options)
    if args.system is not None:
        print(f"running {scenario.name} ({scenario.summary}) for {options.stop_time or scenario.stop_time:g} s at "
              f"h = {options.step or scenario.step:g} s: plant FMI {fmi} {interface}, controller built from "
              f"{Path(args.system).name} into {Path(args.out) / 'fmus'}")
    print_backend([job])
    return run_jobs_and_report([job], args, "summary.json", keep_ssp=True)


def scenario_of(args) -> tuple:
    """(Scenario, fmi, interface) of ``rise-cbf run``: a library scenario's name, or
    ``--system`` with ``--plant``."""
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
    connect = read_connect_map(Path(args.connect)) if args.connect is not None else None
    plant_set = getattr(args, "plant_set", None)
    own_plant = own_plant_scenario(Path(args.system), Path(args.plant), Path(args.nominal) if args.nominal else None,
                                   connect, args.stop_time, args.step, getattr(args, "interface", None),
                                   plant_parameters=parse_settings(plant_set, option="--plant-set") if plant_set
                                   else None)
    if getattr(args, "fmi", None) is not None and args.fmi != own_plant.fmi:
        raise ValueError(f"--fmi {args.fmi}: the plant FMU is FMI {own_plant.fmi}, expected the same version "
                         "(the controller is built for the plant's)")
    return own_plant.scenario, own_plant.fmi, own_plant.interface
