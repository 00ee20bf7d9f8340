"""Memory over a long run: the controller FMU for 10^6 steps, RSS at intervals.

The paper's closed loop (Sec. V, dnn-rise: beta = 1.5, the DNN on) at h = 1e-4: the
controller FMU (built here from ``scenarios/descriptions/paper.py``, FMI 2 or 3) in a
plain master loop with the harness's raw ports, the spiral tracker's nominal input
(``rise_cbf.plants.models.paper_example.nominal_tracker``) and the paper's plant integrated by explicit
Euler in Python (or, with ``--plant-fmu``, the paper's plant FMU: the library's generic
FMI 2 plant of ``rise_cbf.plants.models.paper``, explicit Euler at its start values). 10^6 steps are 100 s
of simulated time; the state reaches the square's edge at ~10 s and the QP is solved
in most steps from then on, so every code path of a normal run (OSQP calls, warm
starts, logging of QP events) is exercised for hundreds of thousands of steps.

The resident set size (``VmRSS`` of ``/proc/self/status``) is printed every
``--every`` steps, with the number of objects the garbage collector tracks; at the end
the growth ratio RSS(end) / RSS(after warm-up) (warm-up: the first ``--warmup``
steps, when imports, OSQP workspaces and caches settle). A flat run has a ratio of
1.00; a leak of one 100-byte object per step would add ~95 MiB. ``--state-every N``
also takes, serializes and frees an FMU state every N steps (fmi2GetFMUstate /
fmi2SerializeFMUstate / fmi2FreeFMUstate), to check that these do not leak.

Usage::

    python bench/bench_memory.py                      # ~3 min on a 2-core machine
    python bench/bench_memory.py --fmi 3 --steps 200000 --state-every 1000

It is a script, not a test (a memory assertion in pytest would be flaky and slow).
The exit status is 1 when the growth ratio exceeds ``--max-ratio`` (default 1.10).
"""
from __future__ import annotations

import argparse
import gc
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

# the script must run from a checkout without installing the project
_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_ROOT))  # the checkout, for bench.checkout
from bench.checkout import use_checkout  # noqa: E402

use_checkout(_ROOT)  # this checkout, installed or not

from rise_cbf.plants.models.paper_example import euler_step, nominal_tracker  # noqa: E402

#: The paper's sample step, s.
STEP = 1e-4
#: Real outputs read every step (what a master records).
OUTPUTS = ("u[1]", "u[2]", "x_hat[1]", "x_hat[2]", "d_hat[1]", "d_hat[2]", "f_hat[1]", "f_hat[2]", "B[1]", "B[2]",
           "B[3]", "B[4]", "d_ub", "du_norm", "x_tilde_norm", "qp_residual", "slack")
INTEGERS = ("qp_status", "n_active", "fault", "qp_events")


def rss_mib() -> float:
    """Current resident set size of this process, MiB (Linux ``/proc``)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("VmRSS: got no such line in /proc/self/status, expected Linux")


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=1_000_000, help="steps of h = 1e-4 s (default 10^6)")
    p.add_argument("--every", type=int, default=50_000, help="print RSS every this many steps (default 50,000)")
    p.add_argument("--warmup", type=int, default=100_000, help="steps before the reference RSS (default 100,000)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version of the controller (default 2)")
    p.add_argument("--plant-fmu", action="store_true", help="co-simulate the paper's plant FMU instead of Python Euler")
    p.add_argument("--state-every", type=int, default=0,
                   help="also get, serialize and free an FMU state every N steps (default: never)")
    p.add_argument("--max-ratio", type=float, default=1.10, help="exit status 1 above this growth ratio")
    p.add_argument("--out", type=Path, default=None, help="write the samples as JSON")
    args = p.parse_args(argv)
    for name in ("steps", "every", "warmup"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')}: got {getattr(args, name)}, expected >= 1")
    if args.warmup >= args.steps:
        p.error(f"--warmup: got {args.warmup}, expected fewer than --steps ({args.steps})")
    return args


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = parse_args(argv)
    from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION, PAPER_PLANT_REF
    from rise_cbf.harness.build.plants import build_plant_fmu
    from rise_cbf.harness.build.controller import build_controller_fmu
    from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance
    from rise_cbf.harness.fmi.fmi2_instance import FmuInstance

    wall0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="bench_memory_"))
    path = build_controller_fmu(PAPER_DESCRIPTION, tmp, n_samples=20, fmi_version=args.fmi)
    cls = FmuInstance if args.fmi == 2 else Fmu3Instance
    c = cls(path, "controller", {"beta": 1.5, "secondary_model": True, "mode": "rise"})
    inp = c.real_port(["x[1]", "x[2]", "u_nom[1]", "u_nom[2]"])
    out = c.real_port(list(OUTPUTS))
    ints = c.integer_port(list(INTEGERS))
    plant = None
    if args.plant_fmu:
        plant = FmuInstance(build_plant_fmu(PAPER_PLANT_REF, tmp, fmi_version=2), "plant")
        plant_u = plant.real_port(["u[1]", "u[2]"])
        plant_x = plant.real_port(["x[1]", "x[2]"])
    x = np.zeros(2)
    samples = []
    solved = 0
    non_optimal = 0
    print(f"controller FMI {args.fmi}, plant {'FMU' if plant else 'Python Euler'}, {args.steps} steps of "
          f"h = {STEP:g} s, state every {args.state_every or 'never'}")
    print(f"{'step':>9} {'t (s)':>8} {'RSS MiB':>9} {'gc objects':>11} {'QP solved':>10} {'wall s':>8}")

    def sample(k):
        gc.collect()
        row = {"step": k, "t": k * STEP, "rss_mib": rss_mib(), "gc_objects": len(gc.get_objects()),
               "qp_solved": solved, "wall_s": time.perf_counter() - wall0}
        samples.append(row)
        print(f"{k:>9} {row['t']:>8.1f} {row['rss_mib']:>9.2f} {row['gc_objects']:>11} {solved:>10} "
              f"{row['wall_s']:>8.1f}", flush=True)

    sample(0)
    for k in range(args.steps):
        t = k * STEP
        inp.values[:2] = x
        inp.values[2:] = nominal_tracker(t, x)
        inp.set(t)
        c.do_step(t, STEP)
        out.get(t)
        status = ints.get(t)
        solved += int(status[1] > 0)
        non_optimal += int(status[0] != 1)
        if plant is None:
            x = euler_step(x, out.values[:2], STEP)
        else:
            plant_u.values[:] = out.values[:2]
            plant_u.set(t)
            plant.do_step(t, STEP)
            x = plant_x.get(t).copy()
        if args.state_every and (k + 1) % args.state_every == 0:
            state = c.get_state()
            c.serialize_state(state)
            c.free_state(state)
        if (k + 1) % args.every == 0 or k + 1 == args.warmup:
            sample(k + 1)
    c.close()
    if plant is not None:
        plant.close()
    shutil.rmtree(tmp, ignore_errors=True)
    reference = next(s for s in samples if s["step"] >= args.warmup)
    end = samples[-1]
    ratio = end["rss_mib"] / reference["rss_mib"]
    slope = (end["rss_mib"] - reference["rss_mib"]) * 1024 * 1024 / max(1, end["step"] - reference["step"])
    print(f"\nRSS after warm-up ({reference['step']} steps): {reference['rss_mib']:.2f} MiB; at the end "
          f"({end['step']} steps): {end['rss_mib']:.2f} MiB; growth ratio {ratio:.4f} "
          f"({slope:+.3f} bytes/step); gc objects {reference['gc_objects']} -> {end['gc_objects']}")
    print(f"QP solved in {solved} of {args.steps} steps, {non_optimal} not optimal; wall "
          f"{time.perf_counter() - wall0:.0f} s ({(time.perf_counter() - wall0) / args.steps * 1e6:.0f} us/step)")
    if args.out is not None:
        args.out.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "samples": samples,
                                        "growth_ratio": ratio, "bytes_per_step": slope}, indent=1))
        print(f"wrote {args.out}")
    return 0 if ratio <= args.max_ratio else 1


if __name__ == "__main__":
    sys.exit(main())
