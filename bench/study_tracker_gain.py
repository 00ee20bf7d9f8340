"""Study of the paper's open choice K (the nominal tracker's gain, K = gain * I): which K
reproduces the paper's four verdicts, for the floored bound and the sampled-data bound.

The paper gives no K. Every run goes through ``rise-cbf paper`` (nothing here re-implements a
run): the four cases for each K with the floored bound (the paper's Sec. V form), and the two
observer cases (``dnn-rise``, ``rise``) with ``--bound sampled`` (the other two cases have no
observer, so the bound form does not change them). The paper's verdicts: ``dnn-rise`` safe
(max B = -0.001), ``rise`` safe, ``dnn-only`` unsafe (max B = 0.26), ``robust`` safe (-0.2).

Usage::

    python bench/study_tracker_gain.py run --out OUT [--gains 0.5,1,2,5] [--stop-time 50] [--workers 2]
    python bench/study_tracker_gain.py table OUT [--json docs/studies/tracker_gain.json]

``run`` writes ``OUT/K<gain>-<bound>/summary.json`` (a run already there is kept);
``table`` prints the sensitivity table as Markdown and writes the figures as JSON.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

GAINS = "0.5,1,2,5"
CASES = ("dnn-rise", "rise", "dnn-only", "robust")
OBSERVER_CASES = ("dnn-rise", "rise")
#: The paper's verdict per case: safe or not.
PAPER_SAFE = {"dnn-rise": True, "rise": True, "dnn-only": False, "robust": True}
PAPER_MAX_B = {"dnn-rise": "-0.001", "rise": "safe", "dnn-only": "0.26", "robust": "-0.2"}


def _folder(out: Path, gain: str, bound: str) -> Path:
    return out / f"K{gain}-{bound}"


def run(out: Path, gains: list, stop_time: float, workers: int) -> int:
    for gain in gains:
        for bound, cases in (("floored", CASES), ("sampled", OBSERVER_CASES)):
            folder = _folder(out, gain, bound)
            if (folder / "summary.json").is_file():
                print(f"K = {gain}, {bound}: kept {folder / 'summary.json'}", file=sys.stderr)
                continue
            cmd = [sys.executable, "-m", "rise_cbf.harness.cli", "paper", "--tracker-gain", gain, "--bound", bound,
                   "--cases", ",".join(cases), "--stop-time", str(stop_time), "--workers", str(workers),
                   "--no-progress", "--force", "--out", str(folder)]
            print("$", " ".join(cmd[2:]), file=sys.stderr)
            code = subprocess.run(cmd).returncode
            if code != 0:
                print(f"K = {gain}, {bound}: rise-cbf paper exited {code}", file=sys.stderr)
                return code
    return 0


def collect(out: Path) -> list:
    """One row per (K, bound, case) found under ``out``."""
    rows = []
    for summary in sorted(out.glob("K*-*/summary.json")):
        gain, _, bound = summary.parent.name[1:].partition("-")
        for s in json.loads(summary.read_text()):
            rows.append({"K": float(gain), "bound": bound, "case": s["case"], "max_barrier": s["max_barrier"],
                         "t_max_barrier": s["t_max_barrier"], "safe": s["safe"], "identified": s["identified"],
                         "dtilde_floor": s["dtilde_floor"], "c1": s["c1"], "c2": s["c2"],
                         "beta": s["beta"], "beta_required": s["beta_required"],
                         "gain_condition_met": s["gain_condition_met"], "stop_time": s["stop_time"],
                         "matches_paper": s["safe"] == PAPER_SAFE[s["case"]]})
    return sorted(rows, key=lambda r: (r["bound"], r["K"], CASES.index(r["case"])))


def reproduces(rows: list, gain: float, bound: str) -> bool:
    """All four paper verdicts at K = gain (the sampled bound borrows the floored runs of
    the cases without an observer, which it does not change)."""
    verdicts = {r["case"]: r["matches_paper"] for r in rows if r["K"] == gain and r["bound"] == "floored"}
    if bound == "sampled":
        verdicts.update({r["case"]: r["matches_paper"] for r in rows if r["K"] == gain and r["bound"] == "sampled"})
    return len(verdicts) == len(CASES) and all(verdicts.values())


def table(rows: list) -> str:
    head = ("| K | bound | " + " | ".join(f"`{c}` max B (paper {PAPER_MAX_B[c]})" for c in CASES)
            + " | paper's four verdicts |")
    lines = [head, "|" + " --- |" * (len(CASES) + 3)]
    for bound in ("floored", "sampled"):
        for gain in sorted({r["K"] for r in rows if r["bound"] == bound}):
            cells = []
            for case in CASES:
                source = bound if case in OBSERVER_CASES else "floored"
                match = [r for r in rows if r["K"] == gain and r["bound"] == source and r["case"] == case]
                if not match:
                    cells.append("-")
                    continue
                r = match[0]
                mark = "safe" if r["safe"] else "**unsafe**"
                ident = f", identified, floor {r['dtilde_floor']:.4f}" if r["identified"] else (
                    f", floor {r['dtilde_floor']:.4f}" if case in OBSERVER_CASES else "")
                cells.append(f"{r['max_barrier']:+.3e} ({mark}{ident})")
            verdict = "yes" if reproduces(rows, gain, bound) else "no"
            lines.append(f"| {gain:g} | {bound} | " + " | ".join(cells) + f" | {verdict} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run rise-cbf paper for every K and bound form")
    r.add_argument("--out", type=Path, required=True, help="folder of the runs")
    r.add_argument("--gains", default=GAINS, help=f"comma-separated K values (default {GAINS})")
    r.add_argument("--stop-time", type=float, default=50.0, help="horizon in s (default 50)")
    r.add_argument("--workers", type=int, default=2, help="processes per rise-cbf paper run (default 2)")
    t = sub.add_parser("table", help="the sensitivity table of the runs in a folder, as Markdown")
    t.add_argument("out", type=Path, help="folder of the runs")
    t.add_argument("--json", type=Path, default=None, help="also write the rows as JSON to this file")
    args = p.parse_args(argv)
    if args.command == "run":
        return run(args.out, [g.strip() for g in args.gains.split(",") if g.strip()], args.stop_time, args.workers)
    rows = collect(args.out)
    if not rows:
        print(f"{args.out}: no K*-*/summary.json", file=sys.stderr)
        return 1
    print(table(rows))
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
