"""The whole matrix (every scenario x mode x FMI variant, the defaults of ``rise-cbf matrix``)
with ``--backend native`` gives the Python FMUs' verdicts (issue 14: "the same verdicts on the
whole matrix").

Slow (about 12 min for the Python matrix and 4 for the native one on 2 cores): CI runs the
fast native-matrix subset (tests/test_backend_native.py::test_matrix_native_subset) and the
cross-section below, which compares both backends on every scenario over one mode.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

import contract
from rise_cbf.harness.cli import main

try:
    import casadi  # noqa: F401

    HAVE_TOOLS = (shutil.which("gcc") or shutil.which("cc")) is not None
except ImportError:
    HAVE_TOOLS = False
needs_tools = pytest.mark.skipif(not HAVE_TOOLS, reason="the native backend needs gcc and casadi")

#: The study's parts whose deviations bound each comparison (tests/contract.py): the
#: cross-section is the study's ``matrix`` part (another machine and the other backend);
#: the whole matrix runs the paper for 20 s, so its bound also takes the 50 s paper's.
CROSS_SECTION = ("matrix_figures", "matrix_figures_native")
WHOLE_MATRIX = CROSS_SECTION + ("paper50_figures", "paper50_figures_native")


def verdict_differences(python_rows: list, native_rows: list, parts=CROSS_SECTION) -> list:
    """[(label, problem)] where the two matrices disagree under the reproducibility contract
    (docs/developers.md#reproducibility-contract): a verdict that differs, a figure beyond
    the tolerance measured for it, a row only one side has. The last ||d_tilde|| sample is a
    chatter figure: compared through ``identified`` only (it moves by up to 14 % at the end
    of a run between backends, 0.0045 against 0.0051 for timevarying)."""
    worst = contract.worst_of(*parts)
    py = {r["label"]: r for r in python_rows}
    nat = {r["label"]: r for r in native_rows}
    out = [(label, f"row only in the {'python' if label in py else 'native'} matrix")
           for label in sorted(set(py) ^ set(nat))]
    for label in sorted(set(py) & set(nat)):
        out += [(label, problem) for problem in contract.summary_problems(nat[label], py[label], worst)]
    return out


def _matrix(out: Path, *args: str) -> list:
    assert main(["matrix", *args, "--out", str(out), "--no-progress"]) == 0
    return json.loads((out / "matrix.json").read_text())


def test_the_comparison_flags_a_changed_verdict():
    """Negative control: a changed verdict, a figure off by twice its tolerance and a missing
    row are all named; a figure within its tolerance is not."""
    row = {"label": "robot_rise_fmi2_cs", "max_barrier": -0.3, "dtilde_floor": 0.01, "c1": 1.0, "c2": None,
           **{k: True for k in contract.VERDICT_KEYS}}
    worst = contract.worst_of(*CROSS_SECTION)
    tol = {k: contract.tolerance(worst.get(k, 0.0), row[k]) for k in ("max_barrier", "dtilde_floor")}
    assert verdict_differences([row], [dict(row, dtilde_floor=0.01 + tol["dtilde_floor"] / 2)]) == []
    other = dict(row, safe=False, max_barrier=-0.3 + 2 * tol["max_barrier"],
                 dtilde_floor=0.01 + 2 * tol["dtilde_floor"], c2=3.0)
    named = {problem.split(":")[0] for _, problem in verdict_differences([row], [other])}
    assert named == {"safe", "max_barrier", "dtilde_floor", "c2"}
    assert verdict_differences([row], []) == [("robot_rise_fmi2_cs", "row only in the python matrix")]


@needs_tools
def test_every_scenario_gives_the_python_verdicts_natively(tmp_path):
    """Cross-section, in CI: three scenarios (the paper over 1 s, the robot, the pendulum) x rise x
    fmi2-cs, end to end through the matrix. Every scenario's native controller is compared with the
    Python one step by step in tests/test_native_controller.py, and the whole matrix runs with -m slow."""
    args = ["--scenarios", "paper,robot,pendulum", "--modes", "rise", "--variants", "fmi2-cs",
            "--paper-stop-time", "1", "--workers", "2"]
    python = _matrix(tmp_path / "python", *args)
    native = _matrix(tmp_path / "native", "--backend", "native", *args)
    assert len(python) == len(native) == 3
    assert all(r["stepping_loop"] == "c" for r in native)
    assert verdict_differences(python, native) == []


@pytest.mark.slow
@needs_tools
def test_the_whole_matrix_gives_the_python_verdicts_natively(tmp_path):
    python = _matrix(tmp_path / "python")
    native = _matrix(tmp_path / "native", "--backend", "native")
    assert len(python) == len(native) == 54
    assert all(r["backend"] == "native" for r in native)
    assert verdict_differences(python, native, WHOLE_MATRIX) == []
