"""``rise-cbf build``: every FMU (the paper's, and the library's FMI 2 and FMI 3 ones), a
controller FMU from a system description, or the native (C) controller."""
from __future__ import annotations

import sys
from pathlib import Path

from rise_cbf.native_controller.generate import TraceError
from rise_cbf.rise_cbf_filter.system import DescriptionError
from rise_cbf.scenarios.library import SCENARIOS

from rise_cbf.harness.build.controller import build_controller_fmu
from rise_cbf.harness.build.native_controller import NativeBuildError, build_native_controller
from rise_cbf.harness.build.native_platforms import PLATFORMS, parse_platforms
from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION, build_all
from rise_cbf.harness.runs.scenario_run import build_scenario_fmus


def _build_native(args) -> int:
    """``build --backend native``: the controller in C, no Python at run time (FMI 2 and 3)."""
    if not args.system and not args.paper_only:
        print("rise-cbf build --backend native: got neither --system FILE nor --paper-only, expected one (the native "
              "backend builds a controller FMU)", file=sys.stderr)
        return 2
    description = Path(args.system) if args.system else PAPER_DESCRIPTION
    platforms = getattr(args, "platforms", None)
    try:
        names = parse_platforms(platforms)
        for fmi in (2, 3):
            path = build_native_controller(description, Path(args.out), fmi_version=fmi, platforms=platforms)
            left_out = [n for n in names if not PLATFORMS[n].folder(fmi)]
            note = f" (no FMI {fmi} name for {', '.join(left_out)}: the FMI 3 FMU carries it)" if left_out else ""
            print(f"controller fmi{fmi} {path}: {', '.join(n for n in names if n not in left_out)}{note}")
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


def main(args) -> int:
    """``rise-cbf build``: the paper's FMUs and the library's (or only the paper's), a controller
    FMU from ``--system``, or with ``--backend native`` the controller in C (``--platforms``: the
    platforms it carries a binary for)."""
    if args.backend == "native":
        return _build_native(args)
    if getattr(args, "platforms", None):
        print(f"rise-cbf build: --platforms {args.platforms}: got --backend python, expected --backend native (a "
              "Python FMU runs wherever its Python does)", file=sys.stderr)
        return 2
    if args.system:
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
    # the library's FMUs in a subfolder (the paper's FMI 2 plant and tracker are built there again)
    library = Path(args.out) / "library"
    for name, scenario in SCENARIOS.items():
        for fmi in (2, 3):
            for role, path in build_scenario_fmus(scenario, library, fmi).items():
                print(f"{name:11s} fmi{fmi} {role:10s} {path}")
    return 0
