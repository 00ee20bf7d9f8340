"""2000 instantiate/free cycles of one FMU in one process: time and memory stay flat.

pythonfmu and pythonfmu3 prepend the FMU's resources folder to ``sys.path`` at every
instantiation; before the fix it grew by one entry per cycle (6 -> 2005 entries after
2000) and every failed import (osqp's optional CUDA/MKL backends, at every solver
construction) scanned all of it, so one cycle went from 25 ms to 130 ms. This script
measures plain fmpy cycles (``FMU2Slave`` / ``FMU3Slave``: instantiate, set up,
initialize, one step, terminate, free) of a freshly built controller FMU, extracted
once, and checks the targets of issue 12: the median time of the last 100 cycles is
within 1.5x of the first 100 (the very first, which imports the FMU's code, excluded),
``sys.path`` does not grow, and the resident memory after the last cycle is within
10 % of that after the first 100. (pythonfmu 0.7 itself keeps about 1.8 KiB per FMI 2
instantiation of our controller: the class lookup of its C++ layer leaks the list of
the class's MRO and the repr of each entry; a bare pythonfmu FMU keeps 7 KiB a cycle
and grows ``sys.path``. FMI 3, pythonfmu3, keeps nothing measurable.)

Usage::

    python bench/bench_instantiate.py [--cycles 2000] [--fmi 2|3] [--fmu PATH] [--json OUT]

Exit code 0 when every target is met, 1 otherwise.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(_ROOT))  # the checkout, for bench.checkout
from bench.checkout import use_checkout  # noqa: E402

use_checkout(_ROOT)  # this checkout, installed or not


def rss_mib() -> float:
    """Resident set size of this process, MiB (Linux /proc)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def build(fmi: int, out: Path) -> Path:
    from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION
    from rise_cbf.harness.build.controller import build_controller_fmu

    return build_controller_fmu(PAPER_DESCRIPTION, out, validate=False, fmi_version=fmi)


def cycles(fmu: Path, n: int, step: bool = True) -> dict:
    """Run ``n`` cycles (``step``: with one doStep); per-cycle seconds, RSS after cycles 100
    and n, sys.path lengths."""
    from fmpy import extract, read_model_description

    md = read_model_description(str(fmu), validate=False)
    fmi3 = md.fmiVersion.startswith("3")
    if fmi3:
        from fmpy.fmi3 import FMU3Slave as Slave
    else:
        from fmpy.fmi2 import FMU2Slave as Slave
    unzipdir = extract(str(fmu))
    identifier = md.coSimulation.modelIdentifier
    times, path_before, rss = [], len(sys.path), {}
    for k in range(n):
        t0 = time.perf_counter()
        slave = Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=identifier, instanceName=f"i{k}")
        slave.instantiate()
        if fmi3:
            slave.enterInitializationMode(startTime=0.0)
        else:
            slave.setupExperiment(startTime=0.0)
            slave.enterInitializationMode()
        slave.exitInitializationMode()
        if step:
            slave.doStep(0.0, 1e-4)
        slave.terminate()
        slave.freeInstance()
        times.append(time.perf_counter() - t0)
        if k + 1 in (100, n):
            rss[k + 1] = rss_mib()
    return {"times": times, "rss": rss, "sys_path": (path_before, len(sys.path))}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=2000)
    parser.add_argument("--fmi", type=int, choices=(2, 3), default=2)
    parser.add_argument("--fmu", type=Path, help="an FMU to cycle (default: build the paper controller)")
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--no-step", action="store_true", help="cycles without the doStep (for an old build)")
    args = parser.parse_args(argv)
    if args.cycles < 300:
        parser.error(f"--cycles: got {args.cycles}, expected at least 300")
    with tempfile.TemporaryDirectory(prefix="bench_instantiate_") as tmp:
        fmu = args.fmu or build(args.fmi, Path(tmp))
        result = cycles(fmu, args.cycles, step=not args.no_step)
    times = result["times"]
    first, last = statistics.median(times[1:101]), statistics.median(times[-100:])
    rss100, rss_end = result["rss"][100], result["rss"][args.cycles]
    figures = {
        "fmu": Path(fmu).name, "cycles": args.cycles, "first_cycle_ms": 1e3 * times[0],
        "median_first_100_ms": 1e3 * first, "median_last_100_ms": 1e3 * last, "time_ratio": last / first,
        "rss_after_100_mib": rss100, "rss_after_last_mib": rss_end, "rss_ratio": rss_end / rss100,
        "rss_growth_kib_per_cycle": 1024.0 * (rss_end - rss100) / (args.cycles - 100),
        "sys_path_before": result["sys_path"][0], "sys_path_after": result["sys_path"][1],
    }
    ok = figures["time_ratio"] <= 1.5 and figures["rss_ratio"] <= 1.10 and \
        figures["sys_path_after"] == figures["sys_path_before"]
    figures["targets_met"] = ok
    for key, value in figures.items():
        print(f"{key:28s} {value:.3f}" if isinstance(value, float) else f"{key:28s} {value}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
