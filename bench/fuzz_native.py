"""The libFuzzer targets of every native FMU run for a minute each (issue 20; CI runs them a few
seconds, tests/test_native_fuzz.py): executions, edges and features covered, and findings, from
the committed seed corpus (tests/data/fuzz_corpus/<kind>/). With ``--update-corpus`` the corpus
the run grew is minimized (libFuzzer's -merge=1) and its CORPUS_FILES largest files replace the
committed one. A crash file is
copied to tests/data/fuzz_regressions/ (a folder per kind), where the tests rerun it. Usage::

    python bench/fuzz_native.py [--seconds 60] [--update-corpus]
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from rise_cbf.harness.build.native_controller import build_native_controller
from rise_cbf.harness.build.native_fuzz import build_target, run_target
from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker
from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION, PAPER_PLANT_REF

ROOT = Path(__file__).resolve().parent.parent
HOST = ROOT / "tests" / "native_fuzz_host.c"
CORPUS = ROOT / "tests" / "data" / "fuzz_corpus"
REGRESSIONS = ROOT / "tests" / "data" / "fuzz_regressions"
#: The committed seed corpus of a kind: the largest files of the minimized corpus (a small corpus).
CORPUS_FILES = 40
KINDS = {"controller-fmi2": lambda out: build_native_controller(PAPER_DESCRIPTION, out),
         "controller-fmi3": lambda out: build_native_controller(PAPER_DESCRIPTION, out, fmi_version=3),
         "plant-fmi2": lambda out: build_native_plant(PAPER_PLANT_REF, out),
         "plant-fmi3": lambda out: build_native_plant(PAPER_PLANT_REF, out, fmi_version=3),
         "tracker-fmi2": build_native_tracker}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=60, help="the budget of each target (default 60)")
    parser.add_argument("--update-corpus", action="store_true", help="merge the grown corpus into the committed one")
    args = parser.parse_args(argv)
    if args.seconds < 1:
        parser.error(f"--seconds: got {args.seconds}, expected an integer >= 1")
    findings = 0
    with tempfile.TemporaryDirectory() as tmp:
        for kind, build in KINDS.items():
            folder = Path(tmp) / kind
            exe = build_target(build(folder / "fmu"), folder, HOST)
            corpus = folder / "corpus"
            seeds = CORPUS / kind
            shutil.copytree(seeds, corpus) if seeds.is_dir() else corpus.mkdir()
            run = run_target(exe, corpus, args.seconds, folder / "crashes")
            print(f"{kind}: {run.executions} executions in {args.seconds} s, cov {run.edges} edges, ft {run.features} "
                  f"features, {len(run.crashes)} findings (exit {run.returncode})", flush=True)
            for crash in run.crashes:
                findings += 1
                (REGRESSIONS / kind).mkdir(parents=True, exist_ok=True)
                shutil.copy2(crash, REGRESSIONS / kind / Path(crash).name)
                print(f"  finding: {Path(crash).name}\n{run.log[-3000:]}")
            if args.update_corpus:
                merged = folder / "merged"
                merged.mkdir()
                subprocess.run([str(exe), "-merge=1", str(merged), str(corpus)], capture_output=True, check=True)
                shutil.rmtree(seeds, ignore_errors=True)
                seeds.mkdir(parents=True)
                for path in sorted(merged.iterdir(), key=lambda q: (-q.stat().st_size, q.name))[:CORPUS_FILES]:
                    shutil.copy2(path, seeds / path.name)
                print(f"  corpus: {len(list(seeds.iterdir()))} files")
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main())
