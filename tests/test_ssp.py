"""SSP system files and the second engine (libcosim): round trip, agreement with the fmpy
master, the coupling semantics, and clear errors for malformed systems."""
import dataclasses
import shutil
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from rise_cbf.harness.engines.libcosim_engine import LibcosimUnsupported
from rise_cbf.harness.engines.dispatch import run_ssp, run_system
from rise_cbf.harness.engines.master import time_grid
from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario, coupled_system
from rise_cbf.harness.ssp.reader import SspError, read_ssp, remove_unpacked
from rise_cbf.harness.ssp.writer import NS, SSD_NAME, write_ssp
from rise_cbf.harness.ssp.system_structure import ComponentSpec, ConnectionSpec, CoupledSystem
from rise_cbf.plants.plant_model import resolve_model
from rise_cbf.scenarios.library import SCENARIOS


#: The paper scenario started off the origin (the plant's x0 parameters come from the scenario).
PAPER_OFF_ORIGIN = dataclasses.replace(SCENARIOS["paper"], x0=(0.25, 0.0))


@pytest.fixture(scope="module")
def paper_ssp(fmus, tmp_path_factory):
    spec = coupled_system(PAPER_OFF_ORIGIN, fmus, RunOptions(preset="dnn-rise", stop_time=0.2, step=1e-4,
                                                              tracker_parameters={"gain": 5.0}))
    return write_ssp(spec, tmp_path_factory.mktemp("ssp") / "paper.ssp")


def test_round_trip_keeps_components_parameters_connections_and_experiment(paper_ssp, fmus):
    system = read_ssp(paper_ssp)
    try:
        spec = system.spec
        assert [c.name for c in spec.components] == ["tracker", "controller", "plant"]
        assert [c.integrating for c in spec.components] == [False, False, True]
        ctl = spec.component("controller")
        assert ctl.parameters == {"mode": "rise", "secondary_model": True, "beta": 1.5}
        assert type(ctl.parameters["beta"]) is float and type(ctl.parameters["secondary_model"]) is bool
        assert spec.component("plant").parameters == {"x0[1]": 0.25, "x0[2]": 0.0, "integrator": "euler",
                                                      "substeps": 4}
        assert (spec.start_time, spec.stop_time, spec.step) == (0.0, 0.2, 1e-4)
        assert ConnectionSpec("controller", "u[1]", "plant", "u[1]") in spec.connections
        assert len(spec.connections) == 8
        # the run sees FMU start values overridden by the bindings
        values = system.parameter_values("controller")
        assert values["beta"] == 1.5 and values["alpha"] == 8.0 and values["mode"] == "rise"
        assert system.fmi_version("plant") == "2.0"
    finally:
        remove_unpacked(system)
    assert not system.folder.exists()


def test_ssd_is_what_libcosim_reads(paper_ssp):
    """Standard prefixes (libcosim matches them literally), connectors declared, OSP step."""
    with zipfile.ZipFile(paper_ssp) as zf:
        names = zf.namelist()
        text = zf.read(SSD_NAME).decode()
    assert SSD_NAME in names and {"resources/RiseCbfController.fmu", "resources/PaperPlant.fmu",
                                  "resources/SpiralTracker.fmu"} <= set(names)
    for tag in ("<ssd:SystemStructureDescription", "<ssd:Connector name=\"u[1]\" kind=\"output\"", "<ssc:Real",
                "<ssv:Parameter name=\"beta\"", "<osp:FixedStepAlgorithm baseStepSize=\"0.0001\""):
        assert tag in text, tag


def test_libcosim_equals_fmpy_jacobi_bit_for_bit(paper_ssp):
    """Same FMUs, same coupling semantics (Jacobi), same time instants (integer ns):
    the two engines give identical records. Tolerance: exact."""
    lc, _ = run_ssp(paper_ssp, "libcosim")
    fj, _ = run_ssp(paper_ssp, "fmpy", coupling="jacobi")
    assert lc.completed and fj.completed and len(lc.t) == len(fj.t) == 2000
    assert lc.columns == fj.columns
    np.testing.assert_array_equal(lc.t, fj.t)
    np.testing.assert_array_equal(lc.data, fj.data)
    # negative control: the default Gauss-Seidel coupling is a different loop (no delay)
    gs, _ = run_ssp(paper_ssp, "fmpy")
    assert np.abs(gs.column("plant.x[1]") - lc.column("plant.x[1]")).max() > 1e-6


def test_jacobi_is_gauss_seidel_with_one_step_delay(paper_ssp):
    """Row by row: in Jacobi the plant integrates the previous row's u (and the controller
    sees the previous row's u_nom), over the first step the u read after initialization (the
    controller's step-0 value, row 0's u); in Gauss-Seidel the same row's. The plant's drift is
    its ground truth ``d_true`` (f_k(x): the paper's description has no known drift)."""
    system = read_ssp(paper_ssp)
    try:
        for coupling, lag in (("gauss-seidel", 0), ("jacobi", 1)):
            rec = run_system(system, "fmpy", coupling, stop_time=0.01)
            x, u, f = (np.stack([rec.column(f"{p}[{i}]") for i in (1, 2)], 1)
                       for p in ("plant.x", "controller.u", "plant.d_true"))
            # the paper plant (Euler): x_{k+1} = x_k + h (f(x_k) + u_applied)
            applied = (x[1:] - x[:-1]) / 1e-4 - f[:-1]
            at_t0 = np.array([rec.initial[rec.columns.index(f"controller.u[{i}]")] for i in (1, 2)])
            np.testing.assert_array_equal(at_t0, u[0])  # the outputs after initialization: step 0's
            expected = u[:-1] if lag == 0 else np.vstack([at_t0, u[:-2]])
            np.testing.assert_allclose(applied, expected, atol=1e-9)
    finally:
        remove_unpacked(system)


def test_engines_give_the_same_verdicts_on_a_library_scenario(scenario_fmus, tmp_path):
    """robot, 2 s: libcosim and fmpy (Jacobi) identical; fmpy's default Gauss-Seidel run
    gives the same verdicts, and its trajectory differs by O(h): halving the step
    halves the difference (measured ratio ~2)."""
    sc = SCENARIOS["robot"]
    fmus = scenario_fmus["robot", 2]
    runs = {}
    for tool, coupling in (("libcosim", None), ("fmpy", "jacobi"), ("fmpy", "gauss-seidel")):
        runs[tool, coupling] = run_scenario(sc, fmus, RunOptions(stop_time=2.0, tool=tool, coupling=coupling),
                                            ssp_path=tmp_path / f"{tool}-{coupling}.ssp")
    (lc, s_lc), (fj, s_fj), (gs, s_gs) = runs.values()
    assert s_lc["tool"] == "libcosim" and s_lc["coupling"] == "jacobi" and s_gs["coupling"] == "gauss-seidel"
    np.testing.assert_array_equal(lc.data, fj.data)
    for key in ("safe", "identified", "gain_condition_met", "qp_failures", "completed"):
        assert s_lc[key] == s_fj[key] == s_gs[key], key
    assert s_lc["safe"] and s_lc["identified"]
    states = resolve_model(sc.plant_ref).state_names

    def gap(step):
        a = run_scenario(sc, fmus, RunOptions(stop_time=2.0, step=step))[0]
        b = run_scenario(sc, fmus, RunOptions(stop_time=2.0, step=step, coupling="jacobi"))[0]
        return max(np.abs(a.column(f"plant.{v}") - b.column(f"plant.{v}")).max() for v in states)

    ratio = gap(2e-3) / gap(1e-3)
    assert 1.6 < ratio < 2.5, ratio


def test_time_grid_matches_integer_nanoseconds():
    t = time_grid(0.0, 1e-4, 30000)
    assert t[3] == 300000 / 1e9 and t[-1] == 3.0
    assert time_grid(0.0, 1.0 / 3.0, 3)[-1] == 1.0  # not a whole number of ns: t_k = k h


def test_libcosim_refuses_fmi3_before_loading(scenario_fmus, tmp_path):
    fmus = scenario_fmus["robot", 3]
    spec = CoupledSystem("fmi3", (ComponentSpec("plant", fmus["plant"], integrating=True),), (), stop_time=0.1,
                      step=0.01)
    path = write_ssp(spec, tmp_path / "fmi3.ssp")
    with pytest.raises(LibcosimUnsupported, match="is FMI 3.0: libcosim loads FMI 1 and 2"):
        run_ssp(path, "libcosim")
    with pytest.raises(ValueError, match="expected fmi 2 interface 'cs'"):
        RunOptions(fmi=3, tool="libcosim")
    with pytest.raises(ValueError, match="expected 'jacobi'"):
        RunOptions(tool="libcosim", coupling="gauss-seidel")


# --- malformed systems: each error names the element ----------------------------------

def _edited(paper_ssp, tmp_path, edit, name="bad.ssp"):
    """A copy of the paper SSP with its SSD changed by ``edit(root)`` (or its members by
    ``edit(dict)`` when it takes a dict)."""
    with zipfile.ZipFile(paper_ssp) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    root = ET.fromstring(members[SSD_NAME])
    edit(root, members)
    members[SSD_NAME] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    path = tmp_path / name
    with zipfile.ZipFile(path, "w") as zf:
        for n, data in members.items():
            zf.writestr(n, data)
    return path


def _find(root, tag, **attrs):
    prefix, local = tag.split(":")
    for el in root.iter(f"{{{NS[prefix]}}}{local}"):
        if all(el.get(k) == v for k, v in attrs.items()):
            return el
    raise LookupError(tag)


def _drop_fmu(root, members):
    del members["resources/PaperPlant.fmu"]


def _unknown_connector(root, members):
    _find(root, "ssd:Connection", endElement="plant", endConnector="u[1]").set("endConnector", "u[3]")


def _declared_integer(root, members):
    connector = _find(_find(root, "ssd:Component", name="plant"), "ssd:Connector", name="x[1]")
    connector.remove(connector[0])
    ET.SubElement(connector, f"{{{NS['ssc']}}}Integer")


def _integer_into_real(root, members):
    _find(root, "ssd:Connection", endElement="plant", endConnector="u[1]").set("startConnector", "qp_status")


def _unknown_parameter(root, members):
    _find(root, "ssv:Parameter", name="beta").set("name", "betta")


def _output_as_input(root, members):
    _find(root, "ssd:Connection", endElement="plant", endConnector="u[1]").set("endConnector", "x[1]")


def _no_step(root, members):
    ann = _find(root, "ssd:DefaultExperiment")
    ann.remove(ann[0])


def _escaping_member(root, members):
    members["../evil.txt"] = b"x"


def _missing_element(root, members):
    _find(root, "ssd:Connection", endElement="plant", endConnector="u[1]").set("startElement", "ctrl")


@pytest.mark.parametrize("edit, message", [
    (_drop_fmu, r"component 'plant': source 'resources/PaperPlant.fmu' is not in the SSP"),
    (_unknown_connector, r"connection controller.u\[1\] -> plant.u\[3\]: element 'plant' has no connector 'u\[3\]'"),
    (_declared_integer, r"component 'plant' connector 'x\[1\]': declared Integer, but PaperPlant.fmu has it as Real"),
    (_integer_into_real, r"controller.qp_status -> plant.u\[1\]: type mismatch, Integer output connected to Real"),
    (_unknown_parameter, r"component 'controller' parameter 'betta': not a variable of RiseCbfController.fmu"),
    (_output_as_input, r"'plant.x\[1\]' is output, expected input"),
    (_no_step, r"got stopTime 0.2 and step None, expected both: a stopTime in ssd:DefaultExperiment"),
    (_escaping_member, r"member '../evil.txt' would be written outside the extraction folder"),
    (_missing_element, r"unknown element 'ctrl'"),
])
def test_malformed_ssp_names_the_element(paper_ssp, tmp_path, edit, message):
    bad = _edited(paper_ssp, tmp_path, edit)
    for tool in ("fmpy", "libcosim"):
        with pytest.raises(SspError, match=message):
            run_ssp(bad, tool)
    assert not (tmp_path / "evil.txt").exists()


def test_not_an_archive_and_missing_ssd(tmp_path, paper_ssp):
    junk = tmp_path / "junk.ssp"
    junk.write_text("not a zip")
    with pytest.raises(SspError, match="not an SSP archive"):
        read_ssp(junk)
    folder = tmp_path / "unpacked"
    shutil.unpack_archive(str(paper_ssp), str(folder), "zip")
    (folder / SSD_NAME).write_text("<ssd:SystemStructureDescription")
    with pytest.raises(SspError, match="not well-formed XML"):
        read_ssp(folder)
    (folder / SSD_NAME).unlink()
    with pytest.raises(SspError, match="no SystemStructure.ssd"):
        read_ssp(folder)


def test_cli_matrix_puts_the_engines_side_by_side(tmp_path, capsys):
    import json

    from rise_cbf.harness.cli import main

    out = tmp_path / "m"
    code = main(["matrix", "--scenarios", "robot", "--modes", "rise", "--variants", "fmi2-cs,fmi3-cs",
                 "--tools", "fmpy,libcosim", "--stop-time", "3", "--out", str(out), "--no-progress", "--workers", "2",
                 "--keep-ssp"])
    assert code == 0
    rows = json.loads((out / "matrix.json").read_text())
    # libcosim runs fmi2-cs only: 2 fmpy rows + 1 libcosim row
    assert sorted((r["tool"], r["fmi"]) for r in rows) == [("fmpy", 2), ("fmpy", 3), ("libcosim", 2)]
    assert all(r["safe"] and r["completed"] for r in rows)
    lc = next(r for r in rows if r["tool"] == "libcosim")
    assert lc["coupling"] == "jacobi" and (out / lc["ssp"]).is_file()
    printed = capsys.readouterr().out
    assert "libcosim runs the fmi2-cs variant only" in printed and "robot_rise_fmi2_cs_libcosim" in printed
    # the kept SSP runs again from the command line, with either tool
    assert main(["ssp", str(out / lc["ssp"]), "--tool", "libcosim", "--stop-time", "0.5", "--out", str(tmp_path)]) == 0
    assert main(["run", "robot", "--tool", "libcosim", "--fmi", "3", "--out", str(tmp_path)]) == 2
    assert "libcosim loads FMI 1/2 co-simulation FMUs only" in capsys.readouterr().err
