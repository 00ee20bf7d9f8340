"""Instructions per controller step, counted by valgrind's callgrind: a cost that does not
depend on what else the machine is doing.

``SafetyFilter.step_values`` of the paper's filter (DNN + RISE, beta 1.5) is run in a child
Python under callgrind for N1 and for N2 steps near a corner of the safe square (QP active),
and the difference of the two totals over N2 - N1 is the cost of one step (start-up and
imports cancel). With ``--baseline DIR`` the same is counted for another checkout of the
project (for example ``git worktree add /tmp/base <commit>``), in the same run, and the ratio
is printed: how a change of the hot path moves its cost. Both runs use the DNN of version 0.1
(``tests/data/secondary_model_v0_1.npz``), so the inputs are the same.

With ``--native`` it counts the native (C) controller's step instead: the paper's native
controller FMU is built from each checkout (in a child Python that imports that checkout) and
driven by ``bench_native.py``'s C host (set the inputs, doStep, get u; the QP active), under
callgrind, for N1 and N2 steps.

Usage::

    python bench/bench_step_instructions.py [--native] [--baseline DIR] [--steps 200,1200] [--out FILE.json]
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WEIGHTS = ROOT / "tests" / "data" / "secondary_model_v0_1.npz"

#: What both children run first: import the checkout argv[1] (``load("scenarios.library")``),
#: in the one-package layout (``rise_cbf``, issue 19) or in the older one (top-level names).
LOADER = r'''
import importlib, sys
from pathlib import Path
tree = sys.argv[1]
if (Path(tree) / "fmu_src" / "__init__.py").is_file():
    sys.path.insert(0, tree + "/bench")
    from checkout import use_checkout
    use_checkout(tree)
    PREFIX = "rise_cbf."
else:
    sys.path[:0] = [tree + "/fmu_src", tree]
    PREFIX = ""


def load(name):
    module = importlib.import_module(PREFIX + name)
    assert module.__file__.startswith(tree), module.__file__
    return module
'''

#: The child: imports the checkout given as argv[1], runs argv[2] steps. Works with checkouts
#: from before the layout of issue 13 (``step_lists``, ``plants.paper_system``) too.
CHILD = LOADER + r'''
import numpy as np
steps, weights = int(sys.argv[2]), sys.argv[3]
try:
    build_paper_filter = load("scenarios.paper_filter").build_paper_filter
    example = load("plants.models.paper_example")
except ImportError:
    build_paper_filter = load("rise_cbf_filter").build_paper_filter
    example = load("plants.paper_system")
f_k, nominal_tracker = example.f_k, example.nominal_tracker
filt = build_paper_filter(load("rise_cbf_filter").FilterConfig(beta=1.5), weights_path=weights)
step = getattr(filt, "step_values", None) or filt.step_lists
x, h = np.array([0.9, -0.95]), 1e-4
for k in range(steps):
    t = k * h
    u_nom = 20.0 * nominal_tracker(t, x, 5.0)   # pushes across the boundary: the QP is active
    x = x + h * (f_k(x) + step(t, x, u_nom, h)[0])
'''


#: The child that builds the paper's native controller FMU of the checkout argv[1] into argv[2].
NATIVE_BUILD = LOADER + r'''
out = Path(sys.argv[2])
build = load("harness.build.native_controller").build_native_controller
print(build(load("harness.build.paper_fmus").PAPER_DESCRIPTION, out))
'''


def callgrind_total(command: list, what: str) -> int:
    """callgrind's instruction total for running ``command``."""
    with tempfile.TemporaryDirectory(prefix="rise_cbf_cg_") as tmp:
        out = Path(tmp) / "callgrind.out"
        proc = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", *command],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"{what}: the child failed:\n{proc.stderr[-2000:]}")
        match = re.search(r"Collected : (\d+)", proc.stderr)
        if match is None:
            raise RuntimeError(f"{what}: callgrind printed no total:\n{proc.stderr[-2000:]}")
        return int(match.group(1))


def python_counter(tree: Path, tmp: Path):
    """``steps -> instructions`` of the checkout's ``SafetyFilter.step_values``."""
    script = tmp / "child.py"
    script.write_text(CHILD)
    return lambda steps: callgrind_total([sys.executable, str(script), str(tree), str(steps), str(WEIGHTS)],
                                         str(tree))


def native_counter(tree: Path, tmp: Path):
    """``steps -> instructions`` of the checkout's native controller driven by a C host."""
    sys.path.insert(0, str(ROOT))
    from bench.bench_native import build_c_host

    (tmp / "build.py").write_text(NATIVE_BUILD)
    proc = subprocess.run([sys.executable, str(tmp / "build.py"), str(tree), str(tmp / "fmu")],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{tree}: building the native controller failed:\n{proc.stderr[-2000:]}")
    command = build_c_host(Path(proc.stdout.strip().splitlines()[-1]), tmp)
    return lambda steps: callgrind_total([*command, str(steps)], str(tree))


def per_step(tree: Path, steps: tuple, native: bool = False) -> float:
    with tempfile.TemporaryDirectory(prefix="rise_cbf_cg_tree_") as tmp:
        count = (native_counter if native else python_counter)(tree, Path(tmp))
        low, high = (count(n) for n in steps)
    return (high - low) / (steps[1] - steps[0])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", type=Path, default=None, help="another checkout to count in the same run")
    p.add_argument("--steps", default="200,1200", help="the two step counts N1,N2 (default 200,1200)")
    p.add_argument("--out", type=Path, default=None, help="write the figures as JSON to this file")
    p.add_argument("--native", action="store_true", help="count the native (C) controller's step, from a C host")
    args = p.parse_args(argv)
    if shutil.which("valgrind") is None:
        print("bench_step_instructions: valgrind not found (apt-get install valgrind)", file=sys.stderr)
        return 2
    n1, n2 = (int(v) for v in args.steps.split(","))
    if not 0 < n1 < n2:
        print(f"--steps: got {args.steps!r}, expected N1,N2 with 0 < N1 < N2", file=sys.stderr)
        return 2
    result = {"steps": [n1, n2], "native": args.native, "this": per_step(ROOT, (n1, n2), args.native)}
    print(f"this checkout: {result['this']:,.0f} instructions per step")
    if args.baseline is not None:
        result["baseline"] = per_step(args.baseline.resolve(), (n1, n2), args.native)
        result["ratio"] = result["this"] / result["baseline"]
        print(f"baseline {args.baseline}: {result['baseline']:,.0f} instructions per step; "
              f"ratio {result['ratio']:.4f}")
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
