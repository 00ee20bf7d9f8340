"""``rise-cbf sweep``: check the arguments and the specification, then run the sweep
(:func:`rise_cbf.harness.sweep.run.run_sweep`, which imports dask only then)."""
from __future__ import annotations

import sys
from pathlib import Path

from rise_cbf.harness.build.native_controller import NativeBuildError
from rise_cbf.harness.runs.own_plant import own_plant_scenario
from rise_cbf.harness.runs.plant_binding import read_connect_map
from rise_cbf.harness.runs.processes import was_interrupted
from rise_cbf.harness.runs.scenario_run import RunOptions, backend_plan, check_backend, plan_text
from rise_cbf.harness.sweep.report import failure_summary
from rise_cbf.harness.sweep.security import SchedulerSecurityError, scheduler_security
from rise_cbf.harness.sweep.spec import SpecError, SweepSpec, build_spec, read_spec_file


def spec_from_args(args) -> SweepSpec:
    """The :class:`SweepSpec` of parsed ``rise-cbf sweep`` arguments (spec file first)."""
    data = read_spec_file(Path(args.spec)) if args.spec else None
    own, fmi, interfaces = None, args.fmi, args.interfaces
    if args.system is not None or args.plant is not None:
        if args.system is None or args.plant is None:
            raise SpecError("--system and --plant: got one of them, expected both")
        if args.fmi is not None or args.interfaces is not None:
            raise SpecError("--fmi, --interfaces: got them with --plant, expected none (the plant's own are used)")
        try:
            found = own_plant_scenario(Path(args.system), Path(args.plant),
                                       Path(args.nominal) if args.nominal else None,
                                       read_connect_map(Path(args.connect)) if args.connect else None,
                                       args.stop_time, args.step)
        except ValueError as err:  # DescriptionError, CouplingError
            raise SpecError(str(err)) from None
        own, fmi, interfaces = found.scenario, str(found.fmi), found.interface
    return build_spec(data, args.vary, own=own, kind="random" if args.random else None, scenarios=args.scenarios,
                      modes=args.modes, tools=args.tools, fmi=fmi, interfaces=interfaces,
                      samples=args.samples, seed=args.seed, stop_time=args.stop_time, step=args.step,
                      bound=args.bound, sensor_noise=args.sensor_noise, noise_seed=args.noise_seed,
                      backend=args.backend)


def main(args) -> int:
    """``rise-cbf sweep``: 0 when every point completed, 1 when some failed, 2 for a bad spec."""
    try:
        if args.workers is not None and args.workers < 1:
            raise SpecError(f"--workers: got {args.workers}, expected an integer >= 1")
        # before anything is built: a remote scheduler over plain TCP runs anyone's code
        security = None
        if args.scheduler:
            security = scheduler_security(args.scheduler, args.tls_ca_file, args.tls_cert, args.tls_key,
                                          args.allow_insecure_remote)
        elif args.tls_ca_file or args.tls_cert or args.tls_key or args.allow_insecure_remote:
            raise SpecError("--tls-ca-file, --tls-cert, --tls-key, --allow-insecure-remote: got them without "
                            "--scheduler, expected them only with a --scheduler address")
        spec = spec_from_args(args)
        n = len(spec.points())
        check_backend(spec.backend)  # the native backend's gcc and casadi, before anything is built
    except (SpecError, SchedulerSecurityError, NativeBuildError) as err:
        print(f"rise-cbf sweep: {err}", file=sys.stderr)
        return 2
    _, skipped = spec.combinations()
    for (tool, fmi, interface), reason in {c[1:]: r for c, r in skipped}.items():
        print(f"rise-cbf sweep: skipping {tool} with fmi{fmi} {interface}: {reason}")
    print(f"{n} point{'s' if n != 1 else ''}: building the FMUs into {Path(args.out) / 'fmus'} and checking the "
          "parameters against them")
    if spec.backend != "python":  # what each component is, per scenario and variant (the run's header)
        seen = set()
        for point in spec.points():
            noise = float(point.get("sensor_noise") or 0.0)
            key = (point["scenario"], point["fmi"], point["interface"], point["tool"], noise > 0)
            if key in seen:
                continue
            seen.add(key)
            options = RunOptions(fmi=point["fmi"], interface=point["interface"], tool=point["tool"],
                                 backend=spec.backend, sensor_noise=noise)
            print(f"{point['scenario']} fmi{point['fmi']}-{point['interface']} {point['tool']}: "
                  + plan_text(backend_plan(spec.scenario(point["scenario"]), options), options))
    # dask.distributed costs about 0.5 s to import (measured): only once the spec is accepted
    from rise_cbf.harness.sweep.run import ClusterError, run_sweep

    try:
        result = run_sweep(spec, Path(args.out), scheduler=args.scheduler, workers=args.workers,
                           show_progress=not args.no_progress, log=print, security=security,
                           allow_insecure_remote=args.allow_insecure_remote)
    except (SpecError, ClusterError) as err:
        print(f"rise-cbf sweep: {err}", file=sys.stderr)
        return 2
    t = result["timings"]
    done = sum(1 for r in result["rows"] if r.get("completed"))
    rss = result["cluster"].get("worker_peak_rss_mib") or {}
    print(f"{done} of {t['points']} points completed in {t['run_s']:.1f} s on {result['cluster']['workers']} "
          f"workers ({t['points_per_s']} points/s; build {t['build_s']:.1f} s, cluster {t['cluster_s']:.1f} s"
          + (f"; peak RSS per worker {max(rss.values()):.0f} MiB" if rss else "") + ")")
    if result["cluster"].get("warning"):
        print(f"rise-cbf sweep: warning: {result['cluster']['warning']}", file=sys.stderr)
    files = result["files"]
    print(f"wrote {Path(args.out) / files['csv']}" + (f", {files['parquet']}" if files["parquet"] else
                                                      " (no Parquet: needs pandas and pyarrow)")
          + f", {files['json']} and {len(files['plots'])} plots into {args.out}")
    summary = failure_summary(result["rows"], spec.axis_names())
    if summary:
        print(summary)
    if was_interrupted(result["rows"]):
        return 130
    return 0 if done == t["points"] else 1
