"""The command-line options that ``paper``, ``run``, ``matrix`` and ``sweep`` share: the
loop's bound form, sensor noise and ``--set`` (read by :func:`rise_cbf.harness.runs.loop_settings.loop_from_args`),
and your own description and plant (:mod:`rise_cbf.harness.runs.own_plant`).

Standard library only: the command line's parser imports this module, so that
``rise-cbf --help`` loads no engine, no FMI library and no solver.
"""
from __future__ import annotations

import argparse
import math

#: The controller's bound forms (``bound_form``): the paper's two and our sampled-data one.
BOUNDS = ("floored", "theorem", "sampled")


def _nonnegative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a number") from None
    if not math.isfinite(value) or value < 0.0:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a finite number >= 0")
    return value


def integer_at_least(low: int):
    """An argparse type: an integer >= ``low``, else ArgumentTypeError saying what was got."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low:
            raise argparse.ArgumentTypeError(f"got {text!r}, expected an integer >= {low}")
        return value

    return parse


def add_loop_arguments(parser, set_option: bool = True, unset_default: bool = False) -> None:
    """``--bound``, ``--sensor-noise``, ``--noise-seed`` (and ``--set``) on a subcommand;
    ``unset_default``: None defaults (so a sweep's spec file can give them)."""
    parser.add_argument("--bound", choices=BOUNDS, default=None,
                        help="the controller's bound_form: floored (the paper's Sec. V), theorem, or sampled (measured "
                             "from the state increment; the harness sets input_delay from the coupling). Default: "
                             "the case's / scenario's own")
    parser.add_argument("--sensor-noise", type=_nonnegative_float, default=None if unset_default else 0.0,
                        metavar="SIGMA",
                        help="seeded Gaussian noise of standard deviation SIGMA on every state value the plant sends "
                             "(what the controller and tracker measure; fmpy only); safety is judged on the true "
                             "state; sets the controller's noise_bound to 4 SIGMA sqrt(n) unless --set (default 0)")
    parser.add_argument("--noise-seed", type=integer_at_least(0), default=None if unset_default else 0,
                        help="seed of --sensor-noise (default 0)")
    if set_option:
        parser.add_argument("--set", action="append", metavar="NAME=VALUE",
                            help="controller parameter override (repeatable), typed by the FMU: beta=2 is 2.0")


def add_own_plant_arguments(parser, plant_set: bool = True) -> None:
    """``--system``, ``--plant``, ``--nominal``, ``--connect``, ``--plant-set`` (``run``, ``matrix``;
    ``sweep`` without ``--plant-set``: it varies plant parameters as ``plant.NAME``)."""
    parser.add_argument("--system", default=None, metavar="DESC.py",
                        help="your system description (defines describe(resources)); its controller FMU is built")
    parser.add_argument("--plant", default=None, metavar="PLANT.fmu",
                        help="your plant FMU (FMI 2/3, co-simulation or model exchange, any exporter); its "
                             "outputs named like the description's states, its inputs like its inputs, optional "
                             "d_true[i] outputs as ground truth (docs/own_plant.md)")
    parser.add_argument("--nominal", default=None, metavar="NOMINAL.fmu",
                        help="an FMU computing u_nom[i] from the states, for a description without a nominal law")
    parser.add_argument("--connect", default=None, metavar="MAP.toml",
                        help='description name = "plant variable" lines, for plant variables named otherwise')
    if plant_set:
        parser.add_argument("--plant-set", action="append", default=None, metavar="NAME=VALUE",
                            help="set a plant FMU parameter (repeatable; typed by its model description, read back); "
                                 'an FMI 3 array whole, A="0 1 -2 -0.6" or A="[0, 1, -2, -0.6]", or by element, '
                                 "A[3]=-2; structural parameters (n=3) are set in configuration mode")
