"""The arguments of ``rise-cbf cross-check`` (:func:`rise_cbf.harness.cross_check.references.main` runs it).

Standard library only: the command line's parser imports this module without loading
the builders and engines the command needs.
"""
from __future__ import annotations

import argparse


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``cross-check`` on the CLI's subparsers (``rise-cbf cross-check --out DIR``; it runs
    :func:`rise_cbf.harness.cross_check.references.main`)."""
    p = subparsers.add_parser(
        "cross-check", help="write reference results of every FMU in the fmi-cross-check layout "
                            "(<Model>.fmu, _in.csv, _ref.csv, _ref.opt, ReadMe.txt) for checking other tools")
    p.add_argument("--out", default="cross-check", help="root of the layout (default: ./cross-check)")
    p.add_argument("--build-dir", default=None, help="build the FMUs here and keep them (default: a temporary folder)")
    p.add_argument("--scenarios", default=None, help="comma-separated scenarios (default: all)")
    p.add_argument("--no-paper", action="store_true", help="leave out the paper's FMUs (Python and native)")
    p.add_argument("--no-native", action="store_true",
                   help="leave out the native (C) builds of the paper's FMUs (default: included when casadi and a "
                        "C compiler are available)")
    return p
