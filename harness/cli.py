"""Command line: ``rise-cbf build | paper | run | matrix | ssp | cross-check | sweep | train-model``.

This module parses the arguments; each command runs from its own module
(:data:`COMMANDS`), imported once the command is known, so that ``rise-cbf --help`` and
the argument errors load no engine, no FMI library and no solver.
"""
from __future__ import annotations

import argparse
import importlib
import math
import re
import sys
from pathlib import Path

from rise_cbf.plants.models.paper_example import TRACKER_GAIN
from rise_cbf.plants import numeric_perturbation
from rise_cbf.scenarios.library import PAPER_STEP, PAPER_STOP_TIME

from rise_cbf.harness.commands.user_errors import user_error
from rise_cbf.harness.cross_check.arguments import add_parser as add_cross_check_parser
from rise_cbf.harness.engines.tools import TOOLS
from rise_cbf.harness.runs.arguments import add_loop_arguments, add_own_plant_arguments, integer_at_least
from rise_cbf.harness.ssp.system_structure import COUPLINGS
from rise_cbf.harness.sweep.arguments import add_parser as add_sweep_parser

#: Each subcommand's module, imported when the command runs (one import, at dispatch): its
#: ``main(args)`` runs it (``train-model``'s ``main(argv)`` parses the words after its name).
COMMANDS = {
    "build": "rise_cbf.harness.commands.build",
    "paper": "rise_cbf.harness.commands.paper",
    "run": "rise_cbf.harness.commands.run",
    "matrix": "rise_cbf.harness.commands.matrix",
    "ssp": "rise_cbf.harness.commands.ssp",
    "cross-check": "rise_cbf.harness.cross_check.references",
    "sweep": "rise_cbf.harness.sweep.command",
    "train-model": "rise_cbf.harness.training.secondary_model",
}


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


def _add_engine_arguments(parser, matrix: bool = False) -> None:
    if matrix:
        parser.add_argument("--tools", default="fmpy", help="comma-separated engines: fmpy, libcosim, ecos (default "
                                                           "fmpy); libcosim runs the fmi2-cs variant only, ecos the "
                                                           "fmi2-cs and fmi3-cs variants")
    else:
        parser.add_argument("--tool", choices=TOOLS, default="fmpy",
                            help="co-simulation engine: fmpy (our master; default), libcosim (OSP; FMI 2 "
                                 "co-simulation only) or ecos (FMI 2 and 3 co-simulation)")
    parser.add_argument("--coupling", choices=COUPLINGS, default=None,
                        help="how values pass between FMUs within a step, for fmpy: gauss-seidel (default: the paper's "
                             "loop) or jacobi (libcosim's and ecos' semantics, one-step delay); libcosim and ecos are "
                             "always jacobi")


def _add_backend_argument(parser) -> None:
    parser.add_argument("--backend", choices=("python", "native"), default="python",
                        help="which FMUs to build: python (pythonfmu, default) or native (C, no Python at run time: "
                             "the controller, the library's plant (FMI 2 and 3 co-simulation) and tracker; a plant of "
                             "your own is used as given); all-native FMI 2 runs are stepped in C. Needs gcc and casadi at build "
                             "time (docs/native_controller.md)")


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
    b.add_argument("--platforms", default=None, metavar="LIST",
                   help="with --backend native: the platforms to carry a binary for, comma-separated, of linux64, "
                        "win64, aarch64-linux (default: this machine's alone); the others need their cross compilers "
                        "(FMI 2 has no ARM64 name: the FMI 3 FMU carries it; docs/native_controller.md#platforms)")

    p = sub.add_parser("paper", help="co-simulate the four cases of Sec. V and write verdicts, CSVs and plots")
    p.add_argument("--out", default="results", help="output folder (default: ./results)")
    p.add_argument("--stop-time", type=_positive_float, default=PAPER_STOP_TIME,
                   help=f"horizon in s (default {PAPER_STOP_TIME:g}: the spiral saturates at r = 5)")
    p.add_argument("--step", type=_positive_float, default=PAPER_STEP,
                   help=f"communication step in s (default {PAPER_STEP:g}, the paper's dt)")
    p.add_argument("--cases", default=None, help="comma-separated subset of dnn-rise,rise,dnn-only,robust (the "
                                                 "paper scenario's presets; default: all)")
    p.add_argument("--workers", type=integer_at_least(1), default=None,
                   help="parallel processes (default: one per core)")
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
    r.add_argument("--workers", type=integer_at_least(1), default=1, help="parallel processes (default 1)")
    r.add_argument("--force", action="store_true", help="overwrite the results of another run in --out")
    r.add_argument("--no-progress", action="store_true", help="no progress bar (default: one on stderr)")
    _add_engine_arguments(r)
    _add_backend_argument(r)
    add_loop_arguments(r)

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
    mx.add_argument("--workers", type=integer_at_least(1), default=None,
                    help="parallel processes (default: one per core)")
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

    sp = sub.add_parser("ssp", help="run any SSP system (.ssp archive or folder) with fmpy, libcosim or ecos; writes every "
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

    add_cross_check_parser(sub)  # rise-cbf cross-check (runs rise_cbf.harness.cross_check.references.main)
    add_sweep_parser(sub)  # rise-cbf sweep (runs rise_cbf.harness.sweep.command.main)

    sub.add_parser("train-model", add_help=False,  # main() hands the words after it to its own parser
                   help="retrain the secondary model (needs torch==2.13.0: pip install '.[train]'); writes "
                        "./secondary_model.npz by default, never the shipped model unless --overwrite-shipped; "
                        "options: see rise-cbf train-model --help")
    return parser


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


def command_main(command: str):
    """The ``main`` of ``command``'s module (:data:`COMMANDS`), imported here."""
    return importlib.import_module(COMMANDS[command]).main


def main(argv=None) -> int:
    """``rise-cbf``: exit code 0 on success, 2 for bad input (argparse's, and one line
    ``rise-cbf CMD: error: ...`` for the project's input errors, a file that cannot be an
    ``--out`` folder, or a system description whose code fails), 1 for a failed run, 130
    after Ctrl-C. An exception of any other kind is a bug and keeps its traceback."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = make_parser()
    if argv and argv[0] == "train-model":  # its own parser reads the words after the name
        command, run = "train-model", lambda: int(command_main("train-model")(argv[1:]) or 0)
    else:
        args = parser.parse_args(argv)
        command, run = args.command, lambda: command_main(args.command)(args)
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
        found = user_error(err)
        if found is None:
            raise
        message, code = found
        print(f"rise-cbf {command}: error: {message}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
