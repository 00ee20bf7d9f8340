"""The arguments of ``rise-cbf sweep`` (:func:`rise_cbf.harness.sweep.command.main` runs it).

Standard library only (and the run options' own argument helpers): the command line's
parser imports this module, and dask is imported only when a sweep runs.
"""
from __future__ import annotations

import argparse

from rise_cbf.harness.runs.arguments import add_loop_arguments, add_own_plant_arguments


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``rise-cbf sweep`` on the CLI's subparsers (it runs :func:`rise_cbf.harness.sweep.command.main`)."""
    p = subparsers.add_parser(
        "sweep", help="run a grid or random sample over gains, initial states, scenarios, engines and the step on "
                      "dask.distributed (a LocalCluster, or --scheduler ADDRESS); sweep.csv, sweep.json, plots",
        description="Cross scenarios x modes x tools x FMI versions with the points of the --vary axes and run "
                    "each point as one co-simulation on a dask cluster. Axes: step, stop_time, x0 (x0=0.2,0.1 is one "
                    "vector; x0=a,b;c,d two), x0[i], plant.NAME, or any controller parameter (beta, alpha, k_d, "
                    "d_bar, ...); SCENARIO.NAME scopes an axis to one scenario. Values: a,b,c | lin:A:B:N | "
                    "log:A:B:N (grid); A:B | log:A:B (ranges, with --random).")
    p.add_argument("--spec", default=None, metavar="FILE", help="a JSON or TOML specification (read as data, never "
                                                                "executed); the options below override it")
    p.add_argument("--scenarios", default=None, help="comma-separated scenarios (paper, acc, robot, timevarying, "
                                                     "linear, pendulum)")
    p.add_argument("--modes", default=None, help="comma-separated controller modes: rise, robust, model (default rise)")
    p.add_argument("--tools", default=None, help="comma-separated engines: fmpy, libcosim, ecos (default fmpy; "
                                                 "libcosim runs FMI 2 co-simulation only, ecos FMI 2 and 3 "
                                                 "co-simulation, other combinations are skipped)")
    p.add_argument("--fmi", default=None, help="comma-separated FMI versions: 2, 3 (default 2)")
    p.add_argument("--interfaces", default=None, help="comma-separated plant interfaces: cs, me (me: FMI 3 only; "
                                                      "default cs)")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=VALUES",
                   help="a varied parameter (repeatable), e.g. beta=0,0.5,1  step=1e-3,2e-3  beta=log:0.1:10:9  "
                        "robot.x0=-3,1.5;-3,1  alpha=log:4:32 (with --random)")
    add_own_plant_arguments(p, plant_set=False)  # your own description and plant instead of --scenarios
    p.add_argument("--random", action="store_true", help="draw --samples points instead of the grid")
    p.add_argument("--samples", type=int, default=None, help="draws of a random sweep")
    p.add_argument("--seed", type=int, default=None, help="seed of a random sweep (default 0)")
    p.add_argument("--stop-time", type=float, default=None, help="horizon of every point, s (default: each "
                                                                  "scenario's)")
    p.add_argument("--step", type=float, default=None, help="communication step of every point, s (default: each "
                                                            "scenario's)")
    add_loop_arguments(p, set_option=False, unset_default=True)  # --bound, --sensor-noise, --noise-seed
    p.add_argument("--backend", choices=("python", "native"), default=None,
                   help="which FMUs the client builds: python (pythonfmu; default) or native (C: the controller, and "
                        "the library's plant (FMI 2 and 3 co-simulation) and tracker; all-native FMI 2 points are "
                        "stepped in C); needs "
                        "gcc and casadi on the client (a worker without gcc steps in Python)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing dask scheduler: tls://host:8786 with the --tls-* options (or tcp:// to this "
                        "machine; tcp:// elsewhere needs --allow-insecure-remote); it and its workers need this "
                        "package installed, not a shared disk. Default: a LocalCluster")
    add_security_arguments(p)
    p.add_argument("--workers", type=int, default=None, help="LocalCluster worker processes (default: one per core)")
    p.add_argument("--out", default="sweep", help="output folder (default: ./sweep)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def add_security_arguments(parser) -> None:
    """``--tls-ca-file``, ``--tls-cert``, ``--tls-key`` and ``--allow-insecure-remote``."""
    parser.add_argument("--tls-ca-file", default=None, metavar="PEM",
                        help="with --scheduler tls://...: the CA that signed the scheduler's certificate")
    parser.add_argument("--tls-cert", default=None, metavar="PEM", help="with --scheduler tls://...: this client's "
                                                                         "certificate")
    parser.add_argument("--tls-key", default=None, metavar="PEM", help="with --scheduler tls://...: this client's "
                                                                        "private key")
    parser.add_argument("--allow-insecure-remote", action="store_true",
                        help="accept --scheduler tcp:// to a non-loopback address (anyone who reaches it can run "
                             "code on the workers); default: refused")
