"""Bring your own plant: ``rise-cbf run --system DESC.py --plant PLANT.fmu`` with plants
that pythonfmu did not make (the C plants of examples/, co-simulation and FMI 2 / FMI 3
model exchange, a CasADi FMI 3 model-exchange plant), with and without ground truth, checked against the library's pipeline on the
same plant and against the plant model run in this process."""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from rise_cbf.harness.cli import main
from rise_cbf.harness.runs.own_plant import own_plant_scenario
from rise_cbf.harness.runs.plant_binding import CouplingError, read_connect_map
from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario
from rise_cbf.scenarios.library import SCENARIOS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from c_robot_plant import build_c_robot_plant  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

ROBOT = SCENARIOS["robot"]
DESCRIPTION = str(ROBOT.description)
VERDICTS = ("completed", "safe", "identified", "gain_condition_met", "qp_failures", "steps")
#: What the library's robot scenario sets on its plant (the C plant's defaults are Euler, 10 substeps).
LIBRARY_PLANT = ("--plant-set", "integrator=rk4", "--plant-set", "substeps=4")


@pytest.fixture(scope="module")
def plants(tmp_path_factory):
    root = tmp_path_factory.mktemp("own_plants")
    return {"truth": build_c_robot_plant(root / "truth"),
            "wind": build_c_robot_plant(root / "wind", truth_name="wind")}


def _run(out: Path, *args) -> dict:
    code = main(["run", "--system", DESCRIPTION, "--stop-time", "2", "--no-progress", "--out", str(out), *args])
    assert code == 0
    return json.loads((out / "summary.json").read_text())[0]


@pytest.fixture(scope="module")
def runs(plants, tmp_path_factory):
    root = tmp_path_factory.mktemp("own_runs")
    connect = root / "map.toml"
    connect.write_text('# description name = plant variable\n"d_true[1]" = "wind[1]"\n"d_true[2]" = "wind[2]"\n')
    return {
        "truth": _run(root / "truth", "--plant", str(plants["truth"]), *LIBRARY_PLANT),
        "measured": _run(root / "measured", "--plant", str(plants["wind"]), *LIBRARY_PLANT),
        "mapped": _run(root / "mapped", "--plant", str(plants["wind"]), "--connect", str(connect), *LIBRARY_PLANT),
        "beta0": _run(root / "beta0", "--plant", str(plants["wind"]), "--set", "beta=0", *LIBRARY_PLANT),
        "root": root,
    }


def test_own_plant_gives_the_library_pipelines_record_on_the_same_plant(runs, plants, scenario_fmus):
    """The one pipeline: the user's path (description + plant FMU, bound by name) and the
    library scenario run with the same C plant give the same verdicts and figures."""
    _, library = run_scenario(ROBOT, {"controller": scenario_fmus["robot", 2]["controller"],
                                      "plant": plants["truth"]}, RunOptions(stop_time=2.0))
    own = runs["truth"]
    assert {k: own[k] for k in VERDICTS} == {k: library[k] for k in VERDICTS}
    for key in ("max_barrier", "dtilde_floor", "worst_envelope_ratio", "c1", "c2", "mean_du_norm"):
        assert own[key] == library[key], key
    # and the library's own pythonfmu plant of the same model (tests/test_c_plant.py: the C plant's
    # state is that model integrated in this process to 1e-13)
    _, python_plant = run_scenario(ROBOT, scenario_fmus["robot", 2], RunOptions(stop_time=2.0))
    assert {k: own[k] for k in VERDICTS} == {k: python_plant[k] for k in VERDICTS}
    for key in ("max_barrier", "dtilde_floor", "c1", "c2"):
        assert own[key] == pytest.approx(python_plant[key], rel=1e-6, abs=1e-9), key
    assert own["identification_basis"] == "ground truth"
    assert own["plant_parameters_read_back"] == {"integrator": "rk4", "substeps": 4}
    assert own["connections"]["states"] == {"p1": "p1", "p2": "p2"}
    assert (runs["root"] / "truth" / own["csv"]).is_file()
    assert sorted(p.rsplit("_", 1)[1] for p in own["plots"]) == ["barrier.png", "dtilde.png", "states.png", "xy.png"]
    assert all((runs["root"] / "truth" / p).is_file() for p in own["plots"])


def test_without_ground_truth_the_verdicts_come_from_what_is_measurable(runs):
    truth, measured = runs["truth"], runs["measured"]
    assert measured["identification_basis"] == "measured" and measured["connections"]["ground_truth"] is None
    assert measured["safe"] == truth["safe"] and measured["max_barrier"] == truth["max_barrier"]
    assert measured["identified"] == truth["identified"] is True
    # the increment estimate of d reproduces d_true's derivative bounds and floor (an RK4 plant, h = 1e-3)
    assert measured["c1"] == pytest.approx(truth["c1"], rel=1e-3)
    # c2 (a max of second differences) is the rough one: the RK4 plant's increment mixes
    # d at its stage points (0.53 against 0.33 here; equal to 10 digits with an Euler plant)
    assert truth["c2"] <= measured["c2"] <= 2 * truth["c2"]
    assert measured["gain_condition_met"] == truth["gain_condition_met"] is True
    assert measured["d_residual_floor"] == pytest.approx(truth["dtilde_floor"], rel=0.05)
    assert measured["xtilde_bound_met"] and measured["c1_c2_source"].startswith("estimate")
    assert measured["dtilde0_bound"] == pytest.approx(0.4)  # d_bar + ||d_hat(0)||


def test_negative_control_a_linear_observer_is_flagged_unidentified_without_ground_truth(runs):
    beta0 = runs["beta0"]
    assert beta0["identification_basis"] == "measured"
    assert beta0["identified"] is False and beta0["d_residual_floor"] > 0.01


def test_a_connect_map_names_the_ground_truth(runs):
    mapped, truth = runs["mapped"], runs["truth"]
    assert mapped["identification_basis"] == "ground truth"
    assert mapped["connections"]["ground_truth"] == {"d_true[1]": "wind[1]", "d_true[2]": "wind[2]"}
    assert mapped["dtilde_floor"] == truth["dtilde_floor"] and mapped["c2"] == truth["c2"]


def test_a_mismatch_fails_before_anything_is_built_naming_the_variable_and_candidates(plants, tmp_path, capsys):
    with pytest.raises(CouplingError, match=r"state 'p1': plant FMU CRobotPlant.fmu has no output 'pos_x' \(mapped "
                                            r"from 'p1'\); candidates: .*p1"):
        own_plant_scenario(ROBOT.description, plants["truth"], connect={"p1": "pos_x"})
    with pytest.raises(CouplingError, match=r"--connect names 'q7'"):
        own_plant_scenario(ROBOT.description, plants["truth"], connect={"q7": "p1"})
    with pytest.raises(CouplingError, match=r"input 'v1': plant FMU CRobotPlant.fmu's 'p1' \(mapped from 'v1'\) is "
                                            r"output, expected input"):
        own_plant_scenario(ROBOT.description, plants["truth"], connect={"v1": "p1"})
    bad = tmp_path / "bad.toml"
    bad.write_text('p1 = "pos_x"\n')
    assert read_connect_map(bad) == {"p1": "pos_x"}
    out = tmp_path / "out"
    code = main(["run", "--system", DESCRIPTION, "--plant", str(plants["truth"]), "--connect", str(bad),
                 "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "has no output 'pos_x'" in err and "candidates" in err
    assert not out.exists()  # nothing built, nothing written


def test_user_errors_name_what_is_wrong(plants, tmp_path, capsys, paper_scenario_fmus):
    paper = str(SCENARIOS["paper"].description)
    cases = [
        (["--system", paper, "--plant", str(paper_scenario_fmus["plant"])], "no built-in nominal law, expected --nominal"),
        (["--system", paper, "--plant", str(plants["truth"])], "state 'x[1]': plant FMU CRobotPlant.fmu has no output"),
        (["--system", DESCRIPTION], "got one of them, expected both"),
        (["robot", "--plant", str(plants["truth"])], "expected one of them"),
        (["--system", DESCRIPTION, "--plant", str(tmp_path / "none.fmu")], "no such file"),
        (["--system", DESCRIPTION, "--plant", str(plants["truth"]), "--set", "betta=2"],
         "got an unknown name, expected a parameter of the controller of robot.py"),
        (["--system", DESCRIPTION, "--plant", str(plants["truth"]), "--plant-set", "wind=2"],
         "--plant-set wind: got an unknown name"),
        (["--system", DESCRIPTION, "--plant", str(plants["truth"]), "--fmi", "3"], "the plant FMU is FMI 2"),
    ]
    for args, message in cases:
        code = main(["run", *args, "--out", str(tmp_path / "o"), "--no-progress", "--stop-time", "1"])
        err = capsys.readouterr().err
        assert code == 2 and message in err, (args, err)


def test_plant_parameters_set_are_read_back(plants, tmp_path):
    s = _run(tmp_path / "wind", "--plant", str(plants["truth"]), "--plant-set", "wind_1=0.45")
    assert s["plant_parameters_read_back"] == {"wind_1": 0.45}
    assert s["completed"]


def test_an_fmi3_model_exchange_plant_from_casadi(tmp_path, scenario_fmus):
    """Another exporter, another interface: CasADi's FMI 3 model-exchange plant through
    the user's path gives the library's FMI 3 ME verdicts."""
    from casadi_robot_plant import build_casadi_robot_plant, skip_unless_toolchain

    skip_unless_toolchain()
    fmu = build_casadi_robot_plant(tmp_path / "casadi")
    own = own_plant_scenario(ROBOT.description, fmu, stop_time=1.0, step=1e-3)
    assert (own.fmi, own.interface) == (3, "me")
    s = _run(tmp_path / "run", "--plant", str(fmu), "--stop-time", "1", "--step", "1e-3")
    _, library = run_scenario(ROBOT, scenario_fmus["robot", 3], RunOptions(fmi=3, interface="me", stop_time=1.0))
    assert s["interface"] == "me" and s["fmi"] == 3
    assert {k: s[k] for k in VERDICTS} == {k: library[k] for k in VERDICTS}
    assert s["max_barrier"] == pytest.approx(library["max_barrier"], abs=1e-9)
    assert np.isfinite(s["dtilde_floor"])


def test_matrix_runs_your_own_plant_in_every_mode_and_engine(plants, tmp_path):
    out = tmp_path / "matrix"
    code = main(["matrix", "--system", DESCRIPTION, "--plant", str(plants["truth"]), "--modes", "rise,robust",
                 "--tools", "fmpy,libcosim", "--coupling", "jacobi", "--stop-time", "1", "--step", "1e-3",
                 "--out", str(out), "--no-progress", *LIBRARY_PLANT])
    assert code == 0
    rows = json.loads((out / "matrix.json").read_text())
    assert sorted((r["mode"], r["tool"]) for r in rows) == [("rise", "fmpy"), ("rise", "libcosim"),
                                                           ("robust", "fmpy"), ("robust", "libcosim")]
    for r in rows:
        assert r["completed"] and r["plant_fmu"].endswith("CRobotPlant.fmu")
        if r["tool"] == "libcosim":  # the same loop under the same (Jacobi) coupling: bit-identical
            assert r["verdicts_agree"] and r["engine_gap"] == 0.0


def test_sweep_runs_your_own_plant(plants, tmp_path):
    out = tmp_path / "sweep"
    code = main(["sweep", "--system", DESCRIPTION, "--plant", str(plants["truth"]), "--vary", "beta=0,0.8",
                 "--vary", "plant.substeps=4", "--stop-time", "2", "--step", "1e-3", "--workers", "1",
                 "--out", str(out), "--no-progress"])
    assert code == 0
    import csv

    with open(out / "sweep.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    by_beta = {float(r["beta"]): r for r in rows}
    assert set(by_beta) == {0.0, 0.8} and all(r["completed"] == "True" for r in rows)
    # the negative control: beta = 0 (a linear observer) is not identified
    assert by_beta[0.8]["identified"] == "True" and by_beta[0.0]["identified"] == "False"
    assert all(r["scenario"] == "Robot" and r["safe"] == "True" for r in rows)
    assert json.loads((out / "sweep.json").read_text())["spec"]["own"]["plant_fmu"].endswith("CRobotPlant.fmu")


@pytest.mark.parametrize("version", [2, 3])
def test_a_model_exchange_plant_written_in_c(tmp_path, scenario_fmus, version):
    """FMI 2 or FMI 3 model exchange, integrated by the harness: the same record as the library's
    co-simulation plant of the same FMI version with the same RK4 (4 substeps)."""
    from c_robot_plant_me import build_c_robot_plant_me

    fmu = build_c_robot_plant_me(tmp_path / f"me{version}", version)
    own = own_plant_scenario(ROBOT.description, fmu, stop_time=1.0, step=1e-3)
    assert (own.fmi, own.interface) == (version, "me")
    s = _run(tmp_path / "run", "--plant", str(fmu), "--stop-time", "1", "--step", "1e-3")
    _, library = run_scenario(ROBOT, scenario_fmus["robot", version], RunOptions(fmi=version, stop_time=1.0))
    assert s["interface"] == "me" and s["fmi"] == version
    assert {k: s[k] for k in VERDICTS} == {k: library[k] for k in VERDICTS}
    assert s["max_barrier"] == library["max_barrier"] and s["dtilde_floor"] == library["dtilde_floor"]
