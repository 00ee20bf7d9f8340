"""FMI 3 array variables and structural parameters in the bring-your-own-plant path.

The plant is a linear state-space FMU of the FMI 3 reference ``StateSpace`` kind written in C
(tests/fmi_models/state_space.c): inputs ``u`` and outputs ``y`` as arrays, matrices ``A``,
``B``, ``C``, ``D`` as array parameters, their sizes ``m``, ``n``, ``r`` structural parameters,
and the ground truth ``d_true`` an array output. The two-state linear description
(scenarios/descriptions/linear.py) runs against it with its own ``--connect`` map, A, B, C, D
(and the sizes) set with ``--plant-set``; the verdicts and figures equal those of the same
plant written with scalar variables (its twin, the same C with one scalar per element),
in co-simulation and in model exchange. Negative controls: a wrong dimension and an element
that does not exist are refused before anything is built.
"""
from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from c_test_models import STATE_SPACE_C, build_state_space
from rise_cbf.harness.build.controller import build_controller_fmu
from rise_cbf.harness.cli import main
from rise_cbf.harness.engines.model_exchange3 import ModelExchangePlant
from rise_cbf.harness.fmi.errors import FmuCallError
from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance
from rise_cbf.harness.runs.loop_settings import SettingError, parse_settings
from rise_cbf.harness.runs.own_plant import own_plant_scenario
from rise_cbf.harness.runs.plant_binding import CouplingError, read_connect_map
from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario
from rise_cbf.harness.runs.ssp_verdicts import find_controller_loop
from rise_cbf.harness.ssp.reader import read_ssp, remove_unpacked
from rise_cbf.rise_cbf_filter.system import load_description
from rise_cbf.scenarios.library import SCENARIOS

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

DESCRIPTION = SCENARIOS["linear"].description
VERDICTS = ("completed", "safe", "identified", "gain_condition_met", "qp_failures", "steps", "identification_basis")
FIGURES = ("max_barrier", "dtilde_floor", "c1", "c2", "mean_du_norm")
#: The plant: the description's mass-spring-damper with a stiffer spring (d = (0, -0.2 x1)).
ARRAY_SETTINGS = {"m": "1", "n": "2", "r": "2", "A": "0 1 -1.2 -0.5", "B": "0 1", "C": "[1, 0, 0, 1]", "D": "0 0"}
TWIN_SETTINGS = {"a21": "-1.2"}
CONNECT = '# description name = plant variable\nx1 = "y[1]"\nx2 = "y[2]"\nforce = "u[1]"\n'
STOP = 1.5


@pytest.fixture(scope="module")
def plants(tmp_path_factory):
    root = tmp_path_factory.mktemp("state_space")
    return {"arrays": build_state_space(STATE_SPACE_C, root / "arrays", True),
            "scalars": build_state_space(STATE_SPACE_C, root / "scalars", False), "root": root}


def _plant_set(settings: dict) -> list:
    return [arg for k, v in settings.items() for arg in ("--plant-set", f"{k}={v}")]


@pytest.fixture(scope="module")
def runs(plants):
    """The array plant through the user's path (its --connect file and --plant-set texts, as the
    command line reads them; tests/test_own_plant.py runs that path end to end), co-simulation
    and model exchange, and its scalar twin bound by name."""
    root = plants["root"]
    # the linear scenario's FMI 3 controller, as build_scenario_fmus builds it (one build per session)
    controller = build_controller_fmu(DESCRIPTION, root / "controller", fmi_version=3, n_samples=100)
    connect = root / "map.toml"
    connect.write_text(CONNECT)
    settings = parse_settings([f"{k}={v}" for k, v in ARRAY_SETTINGS.items()], option="--plant-set")
    out = {"ssp": root / "arrays.ssp"}
    system = load_description(DESCRIPTION)  # once: the runs share it
    own = own_plant_scenario(DESCRIPTION, plants["arrays"], connect=read_connect_map(connect), stop_time=STOP,
                             plant_parameters=settings)
    assert (own.fmi, own.interface) == (3, "cs")
    for interface in ("cs", "me"):
        record, out[f"arrays_{interface}"] = run_scenario(
            own.scenario, {"controller": controller, "plant": plants["arrays"]},
            RunOptions(fmi=3, interface=interface, plant_parameters=settings),
            ssp_path=out["ssp"] if interface == "cs" else None, system=system, binding=own.binding)
        out.setdefault("columns", record.columns)
        out.setdefault("record", record)
    twin = own_plant_scenario(DESCRIPTION, plants["scalars"], stop_time=STOP)
    _, out["scalars"] = run_scenario(twin.scenario, {"controller": controller, "plant": plants["scalars"]},
                                     RunOptions(fmi=3, plant_parameters=TWIN_SETTINGS), system=system,
                                     binding=twin.binding)
    return out


def test_a_two_state_description_runs_against_an_fmi3_array_plant_as_against_its_scalar_twin(runs):
    arrays, scalars = runs["arrays_cs"], runs["scalars"]
    assert arrays["fmi"] == 3 and arrays["interface"] == "cs" and arrays["completed"]
    assert {k: arrays[k] for k in VERDICTS} == {k: scalars[k] for k in VERDICTS}
    assert arrays["safe"] and arrays["identified"] and arrays["identification_basis"] == "ground truth"
    for key in FIGURES:  # the same C arithmetic through either interface of variables
        assert arrays[key] == scalars[key], key
    assert arrays["connections"] == {"states": {"x1": "y[1]", "x2": "y[2]"}, "inputs": {"force": "u[1]"},
                                     "ground_truth": {"d_true[1]": "d_true[1]", "d_true[2]": "d_true[2]"}}
    # everything set was read back after initialization, the structural parameters too
    read = arrays["plant_parameters_read_back"]
    assert {k: read[k] for k in ("m", "n", "r")} == {"m": 1, "n": 2, "r": 2}
    assert [read[f"A[{i}]"] for i in range(1, 5)] == [0.0, 1.0, -1.2, -0.5]
    assert [read[f"C[{i}]"] for i in range(1, 5)] == [1.0, 0.0, 0.0, 1.0] and read["D[2]"] == 0.0
    assert scalars["plant_parameters_read_back"] == {"a21": -1.2}
    # the plant ran with the A set: its ground truth is (A - A0) x = (0, -0.2 x1), which is not zero
    record = runs["record"]
    x1, d1, d2 = (record.column(f"plant.{v}") for v in ("y[1]", "d_true[1]", "d_true[2]"))
    assert np.all(d1 == 0.0) and np.allclose(d2, -0.2 * x1, rtol=0, atol=1e-15) and np.abs(d2).max() > 0.1


def test_the_model_exchange_interface_of_the_array_plant_gives_the_same_verdicts(runs):
    me, cs = runs["arrays_me"], runs["arrays_cs"]
    assert me["interface"] == "me" and {k: me[k] for k in VERDICTS} == {k: cs[k] for k in VERDICTS}
    assert me["max_barrier"] == pytest.approx(cs["max_barrier"], abs=1e-9)
    assert me["plant_parameters_read_back"]["A[3]"] == -1.2


def test_the_ssp_carries_array_elements_as_connectors_and_parameters(runs):
    ssd = zipfile.ZipFile(runs["ssp"]).read("SystemStructure.ssd").decode()
    for name in ('Connector name="y[1]"', 'Connector name="u[1]"', 'Connector name="d_true[2]"',
                 'Parameter name="A[3]"', 'Parameter name="n"'):
        assert name in ssd, name
    assert 'Connector name="y"' not in ssd
    assert {"plant.y[1]", "plant.y[2]", "plant.d_true[1]", "plant.d_true[2]"} <= set(runs["columns"])
    # read back as any SSP: the structural parameter sizes the arrays, the ground truth is found by element
    loaded = read_ssp(runs["ssp"])
    try:
        assert loaded.outputs("plant") == ["y[1]", "y[2]", "d_true[1]", "d_true[2]"]
        assert loaded.spec.component("plant").parameters["n"] == 2
        loop = find_controller_loop(loaded)
        assert loop.binding.states == ("y[1]", "y[2]") and loop.binding.ground_truth == ("d_true[1]", "d_true[2]")
    finally:
        remove_unpacked(loaded)


def test_negative_controls_a_wrong_dimension_or_a_missing_element_is_refused_before_anything_runs(plants, tmp_path,
                                                                                                 capsys):
    arrays = plants["arrays"]
    with pytest.raises(SettingError, match=r"--plant-set A: got 4 values, expected 9 \(A is 3 x 3 \(n x n\)\)"):
        own_plant_scenario(DESCRIPTION, arrays, connect={"x1": "y[1]", "x2": "y[2]", "force": "u[1]"},
                           plant_parameters={**ARRAY_SETTINGS, "n": "3"})
    with pytest.raises(CouplingError, match=r"states: the plant's array 'y' got 3 elements, expected 2"):
        own_plant_scenario(DESCRIPTION, arrays, connect={"x1": "y[1]", "x2": "y[2]", "force": "u[1]"},
                           plant_parameters={"r": "3", "C": "1 0 0 1 0 0", "D": "0 0 0"})
    with pytest.raises(CouplingError, match=r"state 'x2': plant FMU StateSpace.fmu has no output 'y\[5\]' \(mapped "
                                            r"from 'x2'\); candidates: y\[1\], y\[2\]"):
        own_plant_scenario(DESCRIPTION, arrays, connect={"x1": "y[1]", "x2": "y[5]", "force": "u[1]"})
    # the same through the command line: exit 2, nothing built or written
    connect = tmp_path / "map.toml"
    connect.write_text(CONNECT)
    out = tmp_path / "out"
    code = main(["run", "--system", str(DESCRIPTION), "--plant", str(arrays), "--connect", str(connect),
                 *_plant_set({**ARRAY_SETTINGS, "n": "3"}), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "got 4 values, expected 9" in err and not out.exists()


@pytest.mark.parametrize("engine", [Fmu3Instance, ModelExchangePlant])
def test_structural_parameters_are_set_in_configuration_mode_and_size_the_arrays(plants, engine):
    """n = 3 in configuration mode: a 3 x 3 A and three states; x' = A x integrated to t = 1
    (RK4, 4 substeps of 0.01 s) matches exp(A t) x0."""
    params = {"n": 3, "m": 1, "r": 3, **{f"A[{i + 1}]": a for i, a in enumerate(np.diag([-1.0, -2.0, -3.0]).ravel())},
              **{f"C[{i + 1}]": c for i, c in enumerate(np.eye(3).ravel())}, "x0[1]": 1.0, "x0[2]": 1.0, "x0[3]": 1.0}
    inst = engine(plants["arrays"], "plant", params)
    try:
        assert {k: inst.get_value(k) for k in ("n", "A[9]", "x0[3]")} == {"n": 3, "A[9]": -3.0, "x0[3]": 1.0}
        y = inst.real_port(["y[1]", "y[2]", "y[3]"])
        for k in range(100):
            inst.do_step(k * 0.01, 0.01)
        assert np.allclose(y.get(), np.exp([-1.0, -2.0, -3.0]), rtol=1e-8)
        if engine is ModelExchangePlant:
            assert inst.nx == 3
        # negative control: outside configuration mode the FMU refuses a structural parameter
        with pytest.raises(FmuCallError, match="configuration mode only"):
            inst.set_start("n", 2)
    finally:
        inst.close()
