"""``rise-cbf paper``: the four cases of Sec. V."""
from __future__ import annotations

import sys
from pathlib import Path

from rise_cbf.scenarios.library import SCENARIOS

from rise_cbf.harness.commands.checks import check_multiple, check_out, check_settings, scenario_names
from rise_cbf.harness.commands.results import print_backend, run_jobs_and_report
from rise_cbf.harness.engines.tools import resolve_coupling
from rise_cbf.harness.runs.jobs import Job
from rise_cbf.harness.runs.loop_settings import loop_from_args, parse_settings
from rise_cbf.harness.runs.report import verdict_table
from rise_cbf.harness.runs.scenario_run import RunOptions, check_backend
from rise_cbf.harness.training.training_rates import add_training_rates


def main(args) -> int:
    """The four cases of Sec. V: presets of the ``paper`` scenario, run through the same
    jobs, evaluator, reports and plots as ``rise-cbf run``."""
    presets = SCENARIOS["paper"].presets
    try:
        try:
            cases = scenario_names(args.cases, presets) if args.cases else list(presets)
        except ValueError as err:
            raise ValueError(f"case: {err}") from None
        check_out(Path(args.out), args.force)
        coupling = resolve_coupling(args.tool, args.coupling)
        loop = loop_from_args(args)
        loop.check_tool(args.tool)  # before anything is built
        overrides = parse_settings(args.set)  # typed by the built controller, before any run
        check_multiple(args.stop_time, args.step)
        jobs = [Job("paper", RunOptions(preset=case, stop_time=args.stop_time, step=args.step, tool=args.tool,
                                        coupling=args.coupling, controller_parameters=overrides, bound=loop.bound,
                                        sensor_noise=loop.sensor_noise, noise_seed=loop.noise_seed,
                                        tracker_parameters={"gain": float(args.tracker_gain)},
                                        tolerance=args.tolerance, backend=args.backend)) for case in cases]
        check_settings(SCENARIOS["paper"], jobs[0].options)  # --set names and types, before any build
        check_backend(args.backend)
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
    print_backend(jobs)
    # the paper's c1, c2 come from the training data: reported beside the closed-loop ones
    return run_jobs_and_report(jobs, args, "summary.json", keep_ssp=True, table=verdict_table,
                               csv_interval=args.csv_interval, augment=add_training_rates)
