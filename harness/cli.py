"""Command line: ``rise-cbf build | paper | train-model``."""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from plants.paper_system import TRACKER_GAIN

from .paper_cases import PAPER_CASES, PAPER_STEP, PAPER_STOP_TIME


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a number") from None
    if not value > 0.0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a finite number > 0")
    return value


def cmd_build(args) -> int:
    from .build import build_all

    if args.system:
        from rise_cbf_filter.system import DescriptionError

        from .build_system import build_controller_fmu

        reports = []
        try:
            path = build_controller_fmu(Path(args.system), Path(args.out), n_samples=args.samples, report=reports)
        except DescriptionError as err:
            print(f"rise-cbf build: {args.system}: {err}", file=sys.stderr)
            return 2
        r = reports[0]
        print(f"validated {args.system}: {r.r} barrier components, {r.n_samples} safe-set samples, Jacobian error "
              f"{r.jacobian_max_error:.2e}, Remark 7 margin {r.feasibility_margin:.4g} (worst at {r.worst_point})")
        print(f"controller {path}")
        return 0
    for role, path in build_all(Path(args.out)).items():
        print(f"{role:10s} {path}")
    return 0


def cmd_paper(args) -> int:
    from .build import build_all
    from .paper_cases import parse_cases
    from .report import verdict_table, write_summary
    from .runner import run_cases

    try:
        cases = parse_cases(args.cases)
    except ValueError as err:
        print(f"rise-cbf paper: {err}", file=sys.stderr)
        return 2
    n = args.stop_time / args.step
    if abs(n - round(n)) > 1e-6 or round(n) < 3:
        print(f"rise-cbf paper: --stop-time {args.stop_time} must be a multiple (>= 3) of --step {args.step}",
              file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    fmus = build_all(out / "fmus")
    print(f"built {len(fmus)} FMUs into {out / 'fmus'}; running {', '.join(c.name for c in cases)} "
          f"for {args.stop_time:g} s at h = {args.step:g} s ({int(round(n))} steps each)")
    summaries = run_cases(cases, fmus, args.stop_time, args.step, out, workers=args.workers,
                          csv_interval=args.csv_interval, tolerance=args.tolerance,
                          show_progress=not args.no_progress, tracker_gain=args.tracker_gain)
    write_summary(summaries, out / "summary.json")
    print(verdict_table(summaries))
    print(f"wrote {out / 'summary.json'}, one CSV and two PNG plots per case into {out} "
          f"({time.perf_counter() - t0:.0f} s)")
    return 0 if all(s.get("completed") for s in summaries) else 1


def cmd_train_model(args, rest) -> int:
    from .train_secondary_model import main as train_main

    return int(train_main(rest) or 0)


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rise-cbf", description=(
        "RISE disturbance observer + CBF-QP safety filter as FMUs: build them, reproduce the paper's Sec. V."))
    sub = parser.add_subparsers(dest="command", required=True)

    b = sub.add_parser("build", help="build the paper's FMUs, or a controller FMU from a system description")
    b.add_argument("--out", default="fmus", help="output folder (default: ./fmus)")
    b.add_argument("--system", default=None, metavar="FILE.py",
                   help="a system description (defines describe(resources)); builds only its <name>Controller.fmu "
                        "after validating it")
    b.add_argument("--samples", type=int, default=300,
                   help="safe-set samples for the validation (Jacobian and Remark 7 checks; default 300)")
    b.set_defaults(func=cmd_build)

    p = sub.add_parser("paper", help="co-simulate the four cases of Sec. V and write verdicts, CSVs and plots")
    p.add_argument("--out", default="results", help="output folder (default: ./results)")
    p.add_argument("--stop-time", type=_positive_float, default=PAPER_STOP_TIME,
                   help=f"horizon in s (default {PAPER_STOP_TIME:g}: the spiral saturates at r = 5)")
    p.add_argument("--step", type=_positive_float, default=PAPER_STEP,
                   help=f"communication step in s (default {PAPER_STEP:g}, the paper's dt)")
    p.add_argument("--cases", default=None, help=f"comma-separated subset of {','.join(PAPER_CASES)} (default: all)")
    p.add_argument("--workers", type=int, default=None, help="parallel processes (default: one per core)")
    p.add_argument("--csv-interval", type=_positive_float, default=0.01, help="time between CSV rows in s (default 0.01)")
    p.add_argument("--tolerance", type=_positive_float, default=0.01,
                   help="||d_tilde|| level for the settle time (default 0.01, as in Sec. V-C)")
    p.add_argument("--tracker-gain", type=_positive_float, default=TRACKER_GAIN,
                   help=f"nominal tracker gain K = gain * I in 1/s (default {TRACKER_GAIN:g}; the paper gives no K)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_paper)

    t = sub.add_parser("train-model", add_help=False,
                       help="retrain the secondary model (needs torch==2.13.0: pip install '.[train]'); "
                            "options: see rise-cbf train-model --help")
    t.set_defaults(func=None)
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = make_parser()
    if argv and argv[0] == "train-model":
        return cmd_train_model(None, argv[1:])
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
