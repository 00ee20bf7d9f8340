"""How far the project's figures move when the last bits change the way another machine
changes them: the measurements behind the reproducibility contract
(docs/developers.md#reproducibility-contract) and the tolerances the tests use.

Each variant reruns the same records in a fresh process with one numeric change:

* ``ulp+1``, ``ulp-1``, ...: every library plant's derivative moved by k ulps
  (``RISE_CBF_PERTURB_ULPS``, plants/numeric_perturbation.py), as another libm would;
* ``blas-prescott``: OpenBLAS's Prescott kernel (``OPENBLAS_CORETYPE``) instead of the one
  it picks for this CPU, as another CPU would (the DNN's matrix products change);
* ``native``: the native (C) backend against the Python one (``--backend native``);
* ``base-again``: nothing changed (within one machine the records must be bit-identical).

Parts (what is rerun): ``golden`` (the in-process records of tests/data/paper_forms_golden.npz,
3 s / 1 s), ``paper2`` (``rise-cbf paper --stop-time 2 --step 1e-3``: the pinned record of
tests/test_paper_pipeline.py), ``paper2fine`` (the ``rise`` case for 2 s at h = 1e-4) and
``robot1`` (``rise-cbf run robot --fmi 3`` for 1 s): the native-against-Python loop tests,
``paper50`` (``rise-cbf paper``: 50 s, h = 1e-4) and
``matrix`` (``rise-cbf matrix`` over every scenario with the rise mode and FMI 2 co-simulation,
the paper for 2 s: the cross-section of tests/test_native_matrix.py; the FMI 3 and
model-exchange variants repeat the same arithmetic).

Usage::

    python bench/study_reproducibility.py run --out OUT [--parts golden,paper2,paper50,matrix]
    python bench/study_reproducibility.py table OUT [--json docs/studies/reproducibility.json]
        [--tolerances tests/data/reproducibility_tolerances.json]
    python bench/study_reproducibility.py pin-paper2 OUT/paper2/base tests/data/paper_2s_record.npz

``run`` keeps what is already in OUT; ``table`` compares every variant with ``base``,
prints the Markdown tables of docs/developers.md and writes the measured deviations and
the tolerances derived from them (the rule: :data:`contract.TOLERANCE_FACTOR` times the
largest deviation measured, at least :data:`contract.FLOOR_RELATIVE` of the figure).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the checkout, for bench.checkout
from bench.checkout import use_checkout  # noqa: E402

use_checkout(ROOT)  # this checkout, installed or not
sys.path.insert(0, str(ROOT / "tests"))

import contract  # noqa: E402  (tests/contract.py: the figure classes and the tolerance rule)

#: variant -> (environment changes, extra command-line arguments)
VARIANTS = {
    "base": ({}, []),
    "base-again": ({}, []),
    "ulp+1": ({"RISE_CBF_PERTURB_ULPS": "1"}, []),
    "ulp-1": ({"RISE_CBF_PERTURB_ULPS": "-1"}, []),
    "ulp+2": ({"RISE_CBF_PERTURB_ULPS": "2"}, []),
    "ulp-3": ({"RISE_CBF_PERTURB_ULPS": "-3"}, []),
    "ulp+8": ({"RISE_CBF_PERTURB_ULPS": "8"}, []),
    "blas-prescott": ({"OPENBLAS_CORETYPE": "Prescott"}, []),
    "blas-prescott+ulp+1": ({"OPENBLAS_CORETYPE": "Prescott", "RISE_CBF_PERTURB_ULPS": "1"}, []),
    "native": ({}, ["--backend", "native"]),
}
#: part -> (variants run, command after ``python -m rise_cbf.harness.cli`` or None for the in-process records)
PARTS = {
    "golden": (("base", "base-again", "ulp+1", "ulp-1", "ulp+2", "ulp-3", "ulp+8", "blas-prescott",
                "blas-prescott+ulp+1"), None),
    "paper2": (("base", "base-again", "ulp+1", "ulp-1", "ulp-3", "blas-prescott", "native"),
               ["paper", "--stop-time", "2", "--step", "1e-3", "--workers", "2"]),
    "paper2fine": (("base", "ulp+1", "ulp-1", "ulp-3", "native"),
                   ["paper", "--stop-time", "2", "--step", "1e-4", "--cases", "rise", "--workers", "1"]),
    "robot1": (("base", "ulp+1", "ulp-1", "ulp-3", "native"), ["run", "robot", "--fmi", "3", "--stop-time", "1"]),
    "paper50": (("base", "ulp+1", "ulp-1", "native"), ["paper", "--workers", "2"]),
    "matrix": (("base", "ulp+1", "ulp-1", "native"),
               ["matrix", "--modes", "rise", "--variants", "fmi2-cs", "--paper-stop-time", "2", "--workers", "2"]),
}


#: Parts whose CSVs (a row every 0.01 s) are compared column by column.
CSV_PARTS = ("paper2", "paper2fine", "robot1")


def _env(changes: dict) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("RISE_CBF_PERTURB_ULPS",)}
    env.update(changes)
    return env


def run(out: Path, parts: list) -> int:
    for part in parts:
        variants, command = PARTS[part]
        for variant in variants:
            folder = out / part / variant
            done = folder / "done.json"
            if done.is_file():
                print(f"{part}/{variant}: kept", file=sys.stderr)
                continue
            env_changes, extra = VARIANTS[variant]
            if command is None:
                cmd = [sys.executable, str(Path(__file__).resolve()), "golden-child", str(folder / "records.npz")]
            else:
                cmd = [sys.executable, "-m", "rise_cbf.harness.cli", *command, *extra, "--no-progress", "--force",
                       "--out", str(folder)]
            folder.mkdir(parents=True, exist_ok=True)
            print(f"{part}/{variant}: $ {' '.join(cmd[1:])} {env_changes}", file=sys.stderr)
            start = time.time()
            code = subprocess.run(cmd, env=_env(env_changes), cwd=ROOT).returncode
            if code != 0:
                print(f"{part}/{variant}: exited {code}", file=sys.stderr)
                return code
            done.write_text(json.dumps({"seconds": time.time() - start, "env": env_changes, "args": extra}))
    return 0


def golden_child(path: Path) -> int:
    from golden_records import all_records

    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        np.savez_compressed(path, **all_records(Path(tmp)))
    return 0


# --- comparison -----------------------------------------------------------------------------

def _summaries(folder: Path) -> dict:
    path = folder / "summary.json"
    data = json.loads((path if path.is_file() else folder / "matrix.json").read_text())
    rows = data if isinstance(data, list) else data.get("runs", data)
    return {(r.get("label") or r.get("case")): r for r in rows}


def _csv_columns(path: Path) -> dict:
    with path.open() as f:
        rows = list(csv.reader(f))
    header, body = rows[0], np.array(rows[1:], dtype=float)
    return {name: body[:, i] for i, name in enumerate(header)}


def _deviation(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return float("inf")
    both_nan = np.isnan(a) & np.isnan(b)
    d = np.abs(a - b)
    d[both_nan] = 0.0
    return float(np.max(d)) if d.size else 0.0


def compare_summaries(base: dict, other: dict) -> dict:
    """Per run: verdicts that differ, and the absolute deviation of every figure."""
    result = {}
    for label, ref in base.items():
        got = other.get(label)
        if got is None:
            result[label] = {"missing": True}
            continue
        verdicts = {k: [ref.get(k), got.get(k)] for k in contract.VERDICT_KEYS if ref.get(k) != got.get(k)}
        figures = {}
        for k in contract.FIGURE_KEYS + contract.CHATTER_KEYS:
            a, b = ref.get(k), got.get(k)
            if a is None or b is None:
                figures[k] = 0.0 if a is b else float("inf")
            else:
                figures[k] = abs(float(a) - float(b))
        result[label] = {"verdicts_differ": verdicts, "figures": figures,
                         "values": {k: ref.get(k) for k in contract.FIGURE_KEYS + contract.CHATTER_KEYS}}
    return result


def compare_part(out: Path, part: str) -> dict:
    variants, command = PARTS[part]
    base = out / part / "base"
    found = {}
    for variant in variants[1:]:
        folder = out / part / variant
        if not (folder / "done.json").is_file():
            continue
        if command is None:
            a, b = np.load(base / "records.npz"), np.load(folder / "records.npz")
            found[variant] = {key: {"columns": [_deviation(a[key][:, j], b[key][:, j]) for j in range(a[key].shape[1])],
                                    "bit_identical": bool(np.array_equal(a[key], b[key]))} for key in a.files}
            continue
        entry = {"summaries": compare_summaries(_summaries(base), _summaries(folder))}
        if part in CSV_PARTS:
            entry["csv"] = {}
            for path in sorted(base.glob("*.csv")):
                ca, cb = _csv_columns(path), _csv_columns(folder / path.name)
                entry["csv"][path.stem] = {name: _deviation(ca[name], cb[name]) for name in ca}
                entry["csv"][path.stem]["_bit_identical"] = float(path.read_bytes() == (folder / path.name).read_bytes())
        found[variant] = entry
    return found


def tolerances(measured: dict) -> dict:
    """The tests' tolerances from the measured deviations (the variants that model another
    machine; ``native`` gives the cross-backend ones)."""
    tol = {"rule": {"factor": contract.TOLERANCE_FACTOR, "floor_relative": contract.FLOOR_RELATIVE}}
    machine = [v for v in measured.get("golden", {}) if v not in ("base-again",)]
    golden = {}
    for key in (measured.get("golden", {}).get("ulp+1") or {}):
        cols = np.max([measured["golden"][v][key]["columns"] for v in machine], axis=0)
        golden[key] = [float(c) for c in cols]
    tol["golden"] = golden

    def figure_tol(part, variants):
        worst = {}
        for v in variants:
            for label, entry in measured.get(part, {}).get(v, {}).get("summaries", {}).items():
                for k, d in entry.get("figures", {}).items():
                    worst[k] = max(worst.get(k, 0.0), d)
        return worst

    def csv_tol(part, variants):
        worst = {}
        for v in variants:
            for case, cols in measured.get(part, {}).get(v, {}).get("csv", {}).items():
                slot = worst.setdefault(case, {})
                for name, d in cols.items():
                    if not name.startswith("_"):
                        slot[name] = max(slot.get(name, 0.0), d)
        return worst

    for part in CSV_PARTS:
        machine = [v for v in measured.get(part, {}) if v not in ("base-again", "native")]
        tol[f"{part}_figures"] = figure_tol(part, machine)
        tol[f"{part}_figures_native"] = figure_tol(part, ["native"])
        tol[f"{part}_csv"] = csv_tol(part, machine)
        tol[f"{part}_csv_native"] = csv_tol(part, ["native"])
    tol["paper50_figures"] = figure_tol("paper50", [v for v in measured.get("paper50", {}) if v != "native"])
    tol["paper50_figures_native"] = figure_tol("paper50", ["native"])
    tol["matrix_figures"] = figure_tol("matrix", [v for v in measured.get("matrix", {}) if v != "native"])
    tol["matrix_figures_native"] = figure_tol("matrix", ["native"])
    return tol


def _verdict_rows(measured: dict) -> list:
    rows = []
    for part in ("paper2", "paper2fine", "robot1", "paper50", "matrix"):
        for variant, entry in measured.get(part, {}).items():
            runs = entry.get("summaries", {})
            differ = {label: e["verdicts_differ"] for label, e in runs.items() if e.get("verdicts_differ")}
            rows.append((part, variant, len(runs), differ))
    return rows


def markdown(measured: dict, tol: dict) -> str:
    lines = ["| part | variant | runs | verdicts that differ |", "| --- | --- | --- | --- |"]
    for part, variant, n, differ in _verdict_rows(measured):
        lines.append(f"| {part} | {variant} | {n} | {json.dumps(differ) if differ else 'none'} |")
    lines += ["", "| figure | paper 2 s | paper 2 s, native | rise 2 s, h = 1e-4 | the same, native | paper 50 s "
              "| paper 50 s, native | matrix | matrix, native |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for k in contract.FIGURE_KEYS + contract.CHATTER_KEYS:
        cells = [tol.get(f"{p}", {}).get(k) for p in ("paper2_figures", "paper2_figures_native", "paper2fine_figures",
                                                        "paper2fine_figures_native", "paper50_figures",
                                                        "paper50_figures_native", "matrix_figures",
                                                        "matrix_figures_native")]
        mark = " (chatter)" if k in contract.CHATTER_KEYS else ""
        lines.append(f"| `{k}`{mark} | " + " | ".join("-" if c is None else f"{c:.2g}" for c in cells) + " |")
    lines += ["", "| golden record | largest deviation | column |", "| --- | --- | --- |"]
    for key, cols in tol.get("golden", {}).items():
        j = int(np.argmax(cols))
        lines.append(f"| `{key}` | {max(cols):.2g} | {j} |")
    return "\n".join(lines)


def table(out: Path, json_path, tol_path) -> int:
    measured = {part: compare_part(out, part) for part in PARTS if (out / part / "base" / "done.json").is_file()}
    tol = tolerances(measured)
    machine = {"machine": platform.machine(), "processor": platform.processor(), "python": platform.python_version(),
               "numpy": np.__version__, "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
               "timings_s": {f"{p}/{v}": json.loads((out / p / v / "done.json").read_text())["seconds"]
                             for p in PARTS for v in PARTS[p][0] if (out / p / v / "done.json").is_file()}}
    print(markdown(measured, tol))
    if json_path:
        Path(json_path).write_text(json.dumps({"machine": machine, "measured": measured}, indent=1, default=float) + "\n")
    if tol_path:
        Path(tol_path).write_text(json.dumps({"machine": machine, "measured_worst": tol}, indent=1) + "\n")
    return 0


def pin_paper2(folder: Path, out: Path) -> int:
    """Store the CSVs of a ``paper2`` run as tests/data/paper_2s_record.npz, after checking
    that each is the record pinned by sha256 in tests/data/paper_2s_old_path.json (so the
    stored values are that record, wherever this runs)."""
    import hashlib

    reference = json.loads((ROOT / "tests" / "data" / "paper_2s_old_path.json").read_text())["cases"]
    arrays = {}
    for case, ref in reference.items():
        path = folder / f"{case}.csv"
        sha = hashlib.sha256(path.read_text().encode()).hexdigest()
        if sha != ref["csv_sha256"]:
            print(f"{path}: sha256 {sha}, expected {ref['csv_sha256']}: not the pinned record", file=sys.stderr)
            return 1
        columns = _csv_columns(path)
        arrays[f"{case}/columns"] = np.array(list(columns))
        arrays[f"{case}/data"] = np.stack(list(columns.values()), axis=1)
    np.savez_compressed(out, **arrays)
    print(f"wrote {out} ({len(reference)} cases, each its pinned sha256)", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--parts", default="golden,paper2,paper50,matrix")
    p = sub.add_parser("table")
    p.add_argument("out", type=Path)
    p.add_argument("--json")
    p.add_argument("--tolerances")
    p = sub.add_parser("pin-paper2")
    p.add_argument("folder", type=Path)
    p.add_argument("out", type=Path)
    p = sub.add_parser("golden-child")
    p.add_argument("path", type=Path)
    args = parser.parse_args(argv)
    if args.command == "run":
        parts = [s for s in args.parts.split(",") if s]
        unknown = sorted(set(parts) - set(PARTS))
        if unknown:
            parser.error(f"--parts: got {unknown}, expected some of {sorted(PARTS)}")
        return run(args.out, parts)
    if args.command == "pin-paper2":
        return pin_paper2(args.folder, args.out)
    if args.command == "golden-child":
        return golden_child(args.path)
    return table(args.out, args.json, args.tolerances)


if __name__ == "__main__":
    sys.exit(main())
