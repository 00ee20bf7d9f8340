"""One pipeline (issue 11, item 1): the paper's four cases are presets of the ``paper``
scenario and ``rise-cbf paper`` runs them through the scenario jobs and evaluator, with the
library's generic plant FMU. The paper figures of that one pipeline are pinned by the
stored reference ``tests/data/paper_2s_old_path.json``, recorded by the paper's former own
path before it was deleted (hand-written PaperPlant FMU with ``f_true`` outputs,
``rise_cbf.harness.evaluate``): the records (CSV, with ``f_true`` named ``d_true``) and every
summary figure must stay the same. The two DNN cases were re-recorded by this pipeline when
the DNN was recalibrated (the reference's ``note_dnn``); the two cases without the DNN are
still the old path's record.

The record was made on another machine, so it is compared under the reproducibility
contract (docs/developers.md#reproducibility-contract, tests/contract.py): the verdicts and
settings exactly, every figure and every CSV column within the tolerance measured by
``bench/study_reproducibility.py`` (``paper2``). The CSVs are stored in
tests/data/paper_2s_record.npz (``pin-paper2`` checked each against the sha256 pinned in
the reference before storing it). A 1 % change of beta and another coupling must fail it."""
import csv
import json
from pathlib import Path

import numpy as np
import pytest

import contract
from rise_cbf.harness.cli import main

DATA = Path(__file__).parent / "data"
REFERENCE = json.loads((DATA / "paper_2s_old_path.json").read_text())
RECORD = np.load(DATA / "paper_2s_record.npz")
TOLERANCES = contract.load_tolerances()
CASES = ("dnn-rise", "rise", "dnn-only", "robust")
#: Summary keys compared within a tolerance or through a verdict; every other key of the
#: reference (settings, counts) must be equal.
MEASURED = set(contract.FIGURE_KEYS) | set(contract.CHATTER_KEYS) | {"qp_max_residual"}


def _csv(path: Path):
    with path.open() as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def record_problems(path: Path, case: str) -> list:
    """How a CSV of ``case`` differs from the stored record beyond the contract."""
    header, data = _csv(path)
    columns = list(RECORD[f"{case}/columns"])
    if header != columns:
        return [f"columns: got {header}, expected {columns}"]
    worst = [TOLERANCES["paper2_csv"][case][c] for c in columns]
    return contract.record_problems(data, RECORD[f"{case}/data"], worst, columns)


def summary_problems(summary: dict, case: str) -> list:
    ref = REFERENCE["cases"][case]["summary"]
    problems = contract.summary_problems(summary, ref, TOLERANCES["paper2_figures"])
    return problems + [f"{k}: got {summary.get(k)!r}, expected {v!r}" for k, v in ref.items()
                       if k not in MEASURED and k not in contract.VERDICT_KEYS and summary.get(k) != v]


@pytest.fixture(scope="module")
def paper_2s(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_2s")
    code = main(["paper", "--stop-time", "2", "--step", "1e-3", "--out", str(out), "--no-progress", "--workers", "2"])
    assert code == 0, f"rise-cbf paper exited {code}"
    return code, out, json.loads((out / "summary.json").read_text())


@pytest.mark.record
def test_paper_gives_the_pinned_record_and_figures(paper_2s):
    code, out, summaries = paper_2s
    assert code == 0
    assert [s["case"] for s in summaries] == list(CASES)
    for s in summaries:
        assert record_problems(out / f"{s['case']}.csv", s["case"]) == [], s["case"]   # the record, every column
        assert summary_problems(s, s["case"]) == [], s["case"]                         # every figure of the old summary
        assert s["plots"] == [f"{s['case']}_trajectory.png", f"{s['case']}_dtilde.png", f"{s['case']}_barrier.png"]
        header = (out / f"{s['case']}.csv").read_text().splitlines()[0]
        assert "plant.d_true[1]" in header and "f_true" not in header           # one ground-truth naming


@pytest.mark.parametrize("change", [["--coupling", "jacobi"], ["--set", "beta=6.06"]], ids=["jacobi", "beta+1%"])
def test_negative_control_another_coupling_or_beta_fails_the_record(tmp_path, change):
    out = tmp_path / "changed"
    assert main(["paper", "--stop-time", "2", "--step", "1e-3", "--cases", "rise", *change,
                 "--out", str(out), "--no-progress", "--workers", "1"]) == 0
    s, = json.loads((out / "summary.json").read_text())
    problems = record_problems(next(out.glob("rise*.csv")), "rise")
    assert problems
    print(change, problems[0])
    assert summary_problems(s, "rise")
