"""``rise-cbf ssp``: run any SSP system with fmpy, libcosim or ecos, and the verdicts when it
holds one of our controller FMUs."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from rise_cbf.harness.commands.checks import check_out
from rise_cbf.harness.engines.dispatch import run_system
from rise_cbf.harness.engines.ecos_engine import EcosError
from rise_cbf.harness.engines.libcosim_engine import LibcosimError
from rise_cbf.harness.engines.tools import resolve_coupling
from rise_cbf.harness.fmi.parameters import ParameterMismatch
from rise_cbf.harness.runs.plant_binding import CouplingError
from rise_cbf.harness.runs.report import verdict_table, write_record_csv, write_run_reports
from rise_cbf.harness.runs.ssp_verdicts import ssp_verdicts
from rise_cbf.harness.ssp.reader import SspError, read_ssp, remove_unpacked


def _naming(file, err) -> str:
    """``FILE: message``, without a second FILE when the message starts with it already."""
    text = str(err)
    return text if text.startswith(f"{file}:") else f"{file}: {text}"


def main(args) -> int:
    """Run any SSP; when it holds one of our controller FMUs, the verdicts, plots and
    summary.json of ``rise-cbf run`` too (:mod:`rise_cbf.harness.runs.ssp_verdicts`)."""
    out = Path(args.out)
    try:
        check_out(out, args.force)
        coupling = resolve_coupling(args.tool, args.coupling)
        system = read_ssp(Path(args.file), stop_time=args.stop_time, step=args.step)
    except (SspError, ValueError) as err:
        print(f"rise-cbf ssp: {_naming(args.file, err)}", file=sys.stderr)
        return 2
    try:
        record = run_system(system, args.tool, coupling)
        try:
            found = ssp_verdicts(record, system, coupling, tolerance=args.tolerance)
        except CouplingError as err:
            print(f"rise-cbf ssp: no verdicts: {err}", file=sys.stderr)
            found = None
    except (SspError, LibcosimError, EcosError, ParameterMismatch, ValueError) as err:
        print(f"rise-cbf ssp: {_naming(args.file, err)}", file=sys.stderr)
        return 2
    finally:
        remove_unpacked(system)
    out.mkdir(parents=True, exist_ok=True)
    name = system.spec.name
    steps = len(record.t)
    print(f"{name}: {len(system.spec.components)} components, {len(system.spec.connections)} connections, "
          f"{steps} steps of {system.spec.step:g} s with {args.tool} ({coupling} coupling) in {record.wall_s:.2f} s ({1e6 * record.wall_s / max(1, steps):.0f} us/step)")
    if found is None or found[1] is None:
        csv_path = write_record_csv(record, out / f"{name}.csv")
        print(f"wrote {csv_path}" + ("" if found is None else " (too few steps for verdicts)"))
    else:
        summary, signals, loop_record, loop = found
        write_run_reports(loop_record, summary, signals, loop.system.state_names, out, name)
        with open(out / "summary.json", "w") as fh:
            json.dump([summary], fh, indent=2)
            fh.write("\n")
        print(verdict_table([summary]))
        print(f"wrote {out / 'summary.json'}, {out / summary['csv']} and {len(summary['plots'])} PNG plots "
              f"(controller '{loop.controller}', plant '{loop.plant}', identification from "
              f"{summary.get('identification_basis')})")
    if not record.completed:
        print(f"rise-cbf ssp: stopped early: {record.error}", file=sys.stderr)
        return 1
    return 0
