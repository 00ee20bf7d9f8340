"""A plain SSP 1.0 file (no annotation of ours, no OSP step annotation) runs with the
documented standard semantics and gives the annotated file's record; ``rise-cbf ssp``
gives the verdicts of ``rise-cbf run`` for a system holding our controller."""
from __future__ import annotations

import json
import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from rise_cbf.harness.cli import main
from rise_cbf.harness.engines.dispatch import run_ssp
from rise_cbf.harness.fmi.output_timing import TOOL, fmu_outputs_are_sampled
from rise_cbf.harness.runs.scenario_run import RunOptions, coupled_system
from rise_cbf.harness.ssp.reader import SspError
from rise_cbf.harness.ssp.writer import NS, SSD_NAME, write_ssp
from rise_cbf.scenarios.library import SCENARIOS

STEP, STOP = 1e-3, 0.2


def _plain(annotated: Path, plain: Path, strip_fmu_timing: bool = False) -> Path:
    """``annotated`` without any ssd:Annotations (components and experiment): what a user
    writes by hand. With ``strip_fmu_timing``, the FMUs' output-timing declaration goes too."""
    with zipfile.ZipFile(annotated) as src, zipfile.ZipFile(plain, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == SSD_NAME:
                root = ET.fromstring(data)
                for parent in root.iter():
                    for child in list(parent):
                        if child.tag == f"{{{NS['ssd']}}}Annotations":
                            parent.remove(child)
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
                assert b"Annotation" not in data
            elif strip_fmu_timing and item.filename.endswith(".fmu"):
                data = _without_timing(data, Path(plain).parent / Path(item.filename).name)
            dst.writestr(item, data)
    return plain


def _without_timing(fmu_bytes: bytes, scratch: Path) -> bytes:
    scratch.write_bytes(fmu_bytes)
    out = scratch.with_suffix(".stripped")
    with zipfile.ZipFile(scratch) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(f'name="{TOOL}"'.encode(), b'name="someone.else"')
            dst.writestr(item, data)
    return out.read_bytes()


@pytest.fixture(scope="module")
def ssps(paper_scenario_fmus, tmp_path_factory):
    root = tmp_path_factory.mktemp("plain_ssp")
    spec = coupled_system(SCENARIOS["paper"], paper_scenario_fmus, RunOptions(preset="rise", stop_time=STOP, step=STEP))
    annotated = write_ssp(spec, root / "annotated.ssp")
    return {"annotated": annotated, "plain": _plain(annotated, root / "plain.ssp"),
            "undeclared": _plain(annotated, root / "undeclared.ssp", strip_fmu_timing=True), "root": root}


def test_our_sampled_fmus_declare_it_and_the_plant_does_not(paper_scenario_fmus):
    assert fmu_outputs_are_sampled(paper_scenario_fmus["controller"])
    assert fmu_outputs_are_sampled(paper_scenario_fmus["tracker"])
    assert not fmu_outputs_are_sampled(paper_scenario_fmus["plant"])


@pytest.mark.parametrize("tool, coupling", [("fmpy", "gauss-seidel"), ("fmpy", "jacobi"), ("libcosim", "jacobi")])
def test_a_plain_ssp_gives_the_annotated_record(ssps, tool, coupling):
    a, _ = run_ssp(ssps["annotated"], tool, coupling)
    p, _ = run_ssp(ssps["plain"], tool, coupling, step=STEP)
    assert a.completed and p.completed
    assert a.columns == p.columns and np.array_equal(a.data, p.data)
    # row 0 is the state after initialization, and the controller's outputs of step 0 (not start values)
    b0 = [a.data[0, a.columns.index(f"controller.B[{i}]")] for i in (1, 2, 3, 4)]
    assert max(b0) < 0.0 and a.data[0, a.columns.index("plant.x[1]")] == 0.0


def test_negative_control_without_the_fmus_declaration_the_controller_reads_one_row_late(ssps):
    a, _ = run_ssp(ssps["annotated"])
    u, _ = run_ssp(ssps["undeclared"], step=STEP)
    col = a.columns.index("controller.u[1]")
    assert not np.array_equal(a.data[:, col], u.data[:, col])
    assert np.array_equal(u.data[1:, col], a.data[:-1, col])  # FMI's rule: outputs after doStep at t + h
    # row 0 holds the outputs after initialization: the controller's step-0 values (not zeros)
    b1 = a.columns.index("controller.B[1]")
    assert u.data[0, b1] == a.data[0, b1] < 0.0
    # Gauss-Seidel still passes u_k to the plant in the same step: the states are the same
    x = a.columns.index("plant.x[1]")
    assert np.array_equal(a.data[:, x], u.data[:, x])


def test_a_plain_ssp_without_a_step_says_so(ssps):
    with pytest.raises(SspError, match=r"expected both: .*--step"):
        run_ssp(ssps["plain"])


def test_rise_cbf_ssp_gives_the_verdicts_of_run(ssps, capsys):
    out = ssps["root"] / "verdicts"
    assert main(["ssp", str(ssps["plain"]), "--step", str(STEP), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "identification from ground truth" in printed
    s = json.loads((out / "summary.json").read_text())[0]
    assert s["controller_component"] == "controller" and s["plant_component"] == "plant"
    assert s["safe"] is True and s["steps"] == int(round(STOP / STEP))
    assert (out / s["csv"]).is_file() and all((out / p).is_file() for p in s["plots"])
    # the same figures as the run pipeline on the same system
    from rise_cbf.harness.runs.scenario_run import run_scenario

    _, run = run_scenario(SCENARIOS["paper"], {k: str(v) for k, v in _fmus_of(ssps).items()},
                          RunOptions(preset="rise", stop_time=STOP, step=STEP))
    for key in ("beta", "max_barrier", "dtilde_floor", "c1", "c2", "identified", "qp_failures"):
        assert s[key] == run[key], key


def _fmus_of(ssps) -> dict:
    from rise_cbf.harness.ssp.reader import read_ssp

    system = read_ssp(ssps["annotated"], folder=ssps["root"] / "unpacked")
    return {c.name if c.name != "tracker" else "tracker": c.fmu for c in system.spec.components}
