"""The sampled-loop options of the harness (issue 10, item 6): ``--bound``, ``--sensor-noise``,
``--noise-seed``, ``--step`` and ``--set`` on paper / run / matrix / sweep, typed parameters
read back after initialization, the verdict on the plant's true state, the monitor's keys.

Real FMUs run with fmpy (and libcosim where the point is libcosim), short horizons.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import re
import zipfile

import numpy as np
import pytest

from rise_cbf.harness.cli import main
from rise_cbf.harness.engines.dispatch import run_spec
from rise_cbf.harness.fmi.parameters import ParameterMismatch, check_parameters
from rise_cbf.harness.runs.loop_settings import (LoopSettings, SettingError, controller_parameters, convert_value,
                                        fmu_parameters, noise_bound, parse_settings, typed_settings)
from rise_cbf.harness.runs.jobs import Job, run_job_to_files
from rise_cbf.harness.runs.scenario_run import RunOptions, coupled_system
from rise_cbf.plants.plant_model import resolve_model
from rise_cbf.scenarios.library import SCENARIOS

STEP = 1e-3
STOP = 0.2  # 200 steps
PAPER = SCENARIOS["paper"]
STATE_NAMES = resolve_model(PAPER.plant_ref).state_names


def paper_spec(fmus, preset, stop_time, **controller_parameters):
    """The paper scenario's system for one preset; ``controller_parameters`` replace the
    controller's parameters as given (untyped: the SSP writer sees them as they are)."""
    spec = coupled_system(PAPER, fmus, RunOptions(preset=preset, stop_time=stop_time, step=STEP))
    components = tuple(dataclasses.replace(c, parameters={**c.parameters, **controller_parameters})
                       if c.name == "controller" else c for c in spec.components)
    return dataclasses.replace(spec, components=components)

#: What summary.json (paper and run) and matrix.json carry for the options and the monitor.
OPTION_KEYS = {"bound", "sensor_noise", "noise_bound", "input_delay", "step", "monitor_trips",
               "guarantee_lost_fraction", "mean_d_ub", "max_d_ub", "mean_d_residual", "max_d_residual",
               "max_barrier_measured"}


def has_parameter(fmu, name) -> bool:
    return name in fmu_parameters(fmu)[0]


def run_case(fmus, out, case="rise", settings=None, user=None, tool="fmpy", coupling=None, stop=STOP):
    """One paper case in this process, as ``rise-cbf paper`` runs it (a preset of the paper
    scenario, ``fmus`` the scenario's); (summary, CSV rows by column)."""
    settings = settings or LoopSettings()
    job = Job("paper", RunOptions(preset=case, stop_time=stop, step=STEP, tool=tool, coupling=coupling,
                                  controller_parameters=user, bound=settings.bound, sensor_noise=settings.sensor_noise,
                                  noise_seed=settings.noise_seed, tracker_parameters={"gain": 5.0}))
    summary = run_job_to_files(0, job, {k: str(v) for k, v in fmus.items()}, str(out), 0.001, True)
    with open(out / summary["csv"], newline="") as fh:
        rows = list(csv.reader(fh))
    columns = {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}
    return summary, columns


def ssp_bindings(path) -> str:
    with zipfile.ZipFile(path) as zf:
        return zf.read("SystemStructure.ssd").decode()


# -- typing of --set, the derived parameters ---------------------------------------------------

def test_set_values_are_typed_by_the_model_description(fmus):
    types, _ = fmu_parameters(fmus["controller"])
    typed = typed_settings(parse_settings(["beta=2", "mode=robust", "qp_max_iter=100", "secondary_model=false"]),
                           types, "RiseCbfController.fmu")
    assert typed == {"beta": 2.0, "mode": "robust", "qp_max_iter": 100, "secondary_model": False}
    assert type(typed["beta"]) is float and type(typed["qp_max_iter"]) is int
    assert convert_value("qp_max_iter", "50.0", "Integer") == 50


@pytest.mark.parametrize("texts, message", [
    (["betta=2"], "--set betta: got an unknown name, expected a parameter of RiseCbfController.fmu: one of alpha"),
    (["beta=abc"], "--set beta: got 'abc', expected a number (beta is a Real parameter)"),
    (["beta=nan"], "expected a finite number"),
    (["qp_max_iter=2.5"], "--set qp_max_iter: got '2.5', expected an integer"),
    (["secondary_model=maybe"], "expected true or false"),
])
def test_bad_set_values_name_the_variable(fmus, texts, message):
    types, _ = fmu_parameters(fmus["controller"])
    with pytest.raises(SettingError, match=None) as err:
        typed_settings(parse_settings(texts), types, "RiseCbfController.fmu")
    assert message in str(err.value)
    if "unknown name" in message:
        assert "beta" in str(err.value) and "k_d" in str(err.value)  # the candidates


def test_malformed_and_repeated_set():
    with pytest.raises(SettingError, match="expected NAME=VALUE"):
        parse_settings(["beta"])
    with pytest.raises(SettingError, match="got beta twice"):
        parse_settings(["beta=1", "beta=2"])


def test_noise_bound_rule():
    assert noise_bound(1e-5, 2) == pytest.approx(4e-5 * math.sqrt(2))
    assert noise_bound(0.1, 1) == pytest.approx(0.4)
    # the 4 sigma sqrt(n) bound of ||e||, e ~ N(0, sigma^2 I_2): exceeded with probability exp(-16)
    e = np.random.default_rng(1).standard_normal((200_000, 2))
    assert np.mean(np.linalg.norm(e, axis=1) > 4 * math.sqrt(2)) == 0.0


def test_input_delay_follows_the_coupling_for_the_sampled_bound_only(fmus):
    types, starts = fmu_parameters(fmus["controller"])
    if "input_delay" not in types:
        pytest.skip("the controller FMU has no input_delay parameter yet")

    def params(bound, coupling, user=None, sigma=0.0):
        return controller_parameters({"beta": 6.0}, user or {}, LoopSettings(bound, sigma), types, starts, coupling,
                                     2, "RiseCbfController.fmu")

    assert params("sampled", "gauss-seidel")["input_delay"] == 0
    assert params("sampled", "jacobi")["input_delay"] == 1
    assert params("sampled", "jacobi", {"input_delay": "0"})["input_delay"] == 0  # the user's wins
    for bound in ("floored", "theorem", None):  # the paper's forms: left at the FMU's value
        assert "input_delay" not in params(bound, "jacobi")
    assert params(None, "jacobi", {"bound_form": "sampled"})["input_delay"] == 1
    noisy = params("floored", "gauss-seidel", sigma=1e-4)
    assert noisy["noise_bound"] == pytest.approx(4e-4 * math.sqrt(2)) and noisy["bound_form"] == "floored"
    assert params("sampled", "gauss-seidel", {"noise_bound": "0"}, sigma=1e-4)["noise_bound"] == 0.0
    assert "noise_bound" not in params("sampled", "gauss-seidel")
    with pytest.raises(SettingError, match="got two bound forms"):
        params("sampled", "jacobi", {"bound_form": "theorem"})


def test_loop_settings_are_checked():
    with pytest.raises(SettingError, match="--bound: got 'nope'"):
        LoopSettings("nope")
    with pytest.raises(SettingError, match="expected a finite standard deviation >= 0"):
        LoopSettings(None, -1e-3)
    with pytest.raises(SettingError, match="with --tool libcosim"):
        LoopSettings(None, 1e-3).check_tool("libcosim")
    assert LoopSettings(None, 0.0).noise() is None  # sigma = 0 is no noise at all


def test_check_parameters_names_a_mismatch():
    check_parameters("controller", {"beta": 2.0, "mode": "rise"}, {"beta": 2.0, "mode": "rise"}.get)
    with pytest.raises(ParameterMismatch, match="'beta' set to 2.0, read back 1.5"):
        check_parameters("controller", {"beta": 2.0}, {"beta": 1.5}.get)


# -- refusals on the command line, before anything is built or run ------------------------------

@pytest.mark.parametrize("argv", [
    ["paper", "--tool", "libcosim", "--sensor-noise", "1e-5"],
    ["run", "robot", "--tool", "libcosim", "--sensor-noise", "1e-5"],
    ["matrix", "--tools", "fmpy,libcosim", "--sensor-noise", "1e-5"],
])
def test_libcosim_with_noise_is_refused_before_building(tmp_path, capsys, argv):
    assert main(argv + ["--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--sensor-noise 1e-05 with --tool libcosim" in err and "cannot add noise" in err
    assert not (tmp_path / "out" / "fmus").exists()


@pytest.mark.parametrize("argv, message", [
    (["paper", "--cases", "rise", "--set", "betta=2"], "--set betta: got an unknown name"),
    (["run", "robot", "--set", "betta=2"], "--set betta: got an unknown name"),
    (["matrix", "--scenarios", "robot", "--modes", "rise", "--variants", "fmi2-cs", "--set", "beta=abc"],
     "--set beta: got 'abc', expected a number"),
])
def test_bad_set_is_refused_before_any_run(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert main(argv + ["--out", str(out), "--no-progress", "--stop-time" if argv[0] != "matrix" else "--step",
                        "0.1" if argv[0] != "matrix" else "0.005"]) == 2
    assert message in capsys.readouterr().err
    assert not list(out.glob("*.csv")) and not (out / "summary.json").exists()


@pytest.mark.parametrize("argv", [["paper", "--bound", "nope"], ["run", "robot", "--bound", "nope"],
                                  ["matrix", "--bound", "nope"], ["sweep", "--scenarios", "robot", "--bound", "x"],
                                  ["paper", "--sensor-noise", "-1"]])
def test_bad_bound_or_noise_is_an_argument_error(capsys, argv):
    with pytest.raises(SystemExit):
        main(argv)
    err = capsys.readouterr().err
    assert "invalid choice" in err or "expected a finite number >= 0" in err


def test_matrix_step_must_divide_every_horizon(tmp_path, capsys):
    assert main(["matrix", "--scenarios", "robot", "--step", "0.0003", "--out", str(tmp_path)]) == 2
    assert "scenario robot: --stop-time 10 must be a multiple" in capsys.readouterr().err


# -- sensor noise in the fmpy master -------------------------------------------------------------

def test_noise_is_seeded_reproducible_and_shared_by_the_readers(fmus, tmp_path):
    spec = paper_spec(fmus, "rise", STOP)
    sigma = 1e-3
    runs = [run_spec(spec, noise=LoopSettings(None, sigma, seed).noise())[0] for seed in (7, 7, 8)]
    a, b, c = runs
    assert np.array_equal(a.data, b.data)
    assert not np.array_equal(a.column("measured.x[1]"), c.column("measured.x[1]"))
    e = np.stack([a.column(f"measured.{v}") - a.column(f"plant.{v}") for v in STATE_NAMES], axis=1)
    assert 0.8 * sigma < np.std(e) < 1.2 * sigma and abs(np.mean(e)) < 0.2 * sigma
    # the controller's B is at the measured state: B[2] = x1 - c, B[4] = x2 - c
    assert np.array_equal(a.column("controller.B[2]"), a.column("measured.x[1]") - 1.0)
    assert np.array_equal(a.column("controller.B[4]"), a.column("measured.x[2]") - 1.0)
    # under Jacobi coupling the draws are the same (one per step and plant output)
    j = run_spec(spec, coupling="jacobi", noise=LoopSettings(None, sigma, 7).noise())[0]
    assert np.allclose(j.column("measured.x[1]") - j.column("plant.x[1]"), e[:, 0], rtol=0, atol=1e-15)


def test_zero_noise_is_bit_identical_to_no_noise(tmp_path, capsys):
    base = ["paper", "--cases", "rise", "--stop-time", str(STOP), "--step", str(STEP), "--no-progress", "--workers",
            "1"]
    assert main(base + ["--out", str(tmp_path / "none")]) == 0
    assert main(base + ["--out", str(tmp_path / "zero"), "--sensor-noise", "0", "--noise-seed", "3"]) == 0
    assert (tmp_path / "none" / "rise.csv").read_bytes() == (tmp_path / "zero" / "rise.csv").read_bytes()
    s0, s1 = (json.loads((tmp_path / d / "summary.json").read_text())[0] for d in ("none", "zero"))
    for key in s0:
        if key not in ("wall_s", "us_per_step", "fmu_log_tail"):
            assert s0[key] == s1[key], key


def test_the_verdict_uses_the_plant_true_state(fmus, paper_scenario_fmus, tmp_path):
    from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION
    from rise_cbf.rise_cbf_filter.system import load_description

    sigma = 0.02  # large, so the controller's B (at the measured state) and the true B differ visibly
    summary, col = run_case(paper_scenario_fmus, tmp_path, settings=LoopSettings(None, sigma, 0))
    system = load_description(PAPER_DESCRIPTION)
    x = np.stack([col[f"plant.{v}"] for v in STATE_NAMES], axis=1)
    b_true = np.stack([system.barrier_value(xk, {"c": 1.0, "secondary_model": False}) for xk in x])
    b_ctrl = np.stack([col[f"controller.B[{i}]"] for i in range(1, 5)], axis=1)
    # (the CSV holds 10 significant digits)
    assert np.allclose(b_true, np.stack([col[f"B_true[{i}]"] for i in range(1, 5)], axis=1), rtol=0, atol=1e-9)
    assert np.max(np.abs(b_ctrl - b_true)) > 5 * sigma / 10  # they differ by the noise
    assert summary["max_barrier"] == pytest.approx(np.max(b_true), abs=1e-9)
    assert summary["max_barrier"] != summary["max_barrier_measured"]
    assert summary["sensor_noise"] == sigma and summary["noise_seed"] == 0
    if has_parameter(fmus["controller"], "noise_bound"):
        assert summary["noise_bound"] == pytest.approx(4 * sigma * math.sqrt(2))


# -- bound, input delay and typed parameters in real runs -------------------------------------------

@pytest.mark.parametrize("coupling, delay", [("gauss-seidel", 0), ("jacobi", 1)])
def test_sampled_bound_sets_input_delay_from_the_coupling(fmus, paper_scenario_fmus, tmp_path, coupling, delay):
    if not has_parameter(fmus["controller"], "input_delay"):
        pytest.skip("the controller FMU has no input_delay parameter yet")
    summary, _ = run_case(paper_scenario_fmus, tmp_path, settings=LoopSettings("sampled"), coupling=coupling)
    assert summary["completed"], summary["error"]
    assert (summary["bound"], summary["input_delay"], summary["coupling"]) == ("sampled", delay, coupling)
    assert re.search(rf'name="input_delay">\s*<ssv:Integer value="{delay}"', ssp_bindings(tmp_path / summary["ssp"]))


def test_floored_bound_leaves_input_delay_alone(paper_scenario_fmus, tmp_path):
    summary, _ = run_case(paper_scenario_fmus, tmp_path, settings=LoopSettings("floored"), coupling="jacobi")
    assert summary["bound"] == "floored"
    assert summary["input_delay"] in (0, None)  # the FMU's own (0), never derived from the coupling
    assert "input_delay" not in ssp_bindings(tmp_path / summary["ssp"])


def test_set_beta_2_arrives_as_real_and_is_read_back_by_libcosim(fmus, paper_scenario_fmus, tmp_path,
                                                                 monkeypatch):
    """libcosim drops an Integer binding for a Real variable (with only a warning): the SSP
    carries beta=2 as ssv:Real 2.0, and the read-back would catch it otherwise."""
    summary, _ = run_case(paper_scenario_fmus, tmp_path, user=parse_settings(["beta=2"]), tool="libcosim", stop=0.05)
    assert summary["completed"] and summary["beta"] == 2.0 and isinstance(summary["beta"], float)
    assert re.search(r'name="beta">\s*<ssv:Real value="2.0"', ssp_bindings(tmp_path / summary["ssp"]))
    # negative control: the old writer (an Integer binding) -> libcosim keeps the FMU's start, the read-back says so
    import rise_cbf.harness.ssp.writer as writer

    old = writer.format_value
    monkeypatch.setattr(writer, "format_value", lambda value, fmi_type=None: old(value))
    with pytest.raises(ParameterMismatch, match=r"'beta' set to 2.0, read back 1.5"):
        run_spec(paper_spec(fmus, "rise", 0.01, beta=2), tool="libcosim")


def test_fmpy_reads_every_binding_back(fmus, monkeypatch):
    """A value that does not arrive (here: an FMU that reports another beta) stops the run before its first step."""
    from rise_cbf.harness.fmi.fmi2_instance import FmuInstance

    real = FmuInstance.get_value
    monkeypatch.setattr(FmuInstance, "get_value",
                        lambda self, name: 99.0 if (self.name, name) == ("controller", "beta") else real(self, name))
    with pytest.raises(ParameterMismatch, match="component 'controller'.*'beta' set to 6.0, read back 99.0"):
        run_spec(paper_spec(fmus, "rise", 0.01))


# -- summaries, CSVs ----------------------------------------------------------------------------------

def test_paper_and_run_summaries_carry_the_options(tmp_path, capsys):
    common = ["--stop-time", str(STOP), "--step", str(STEP), "--no-progress", "--set", "beta=2",
              "--sensor-noise", "1e-4", "--noise-seed", "5", "--bound", "theorem"]
    assert main(["paper", "--cases", "rise", "--out", str(tmp_path / "p"), "--workers", "1"] + common) == 0
    assert main(["run", "robot", "--out", str(tmp_path / "r")] + common) == 0
    printed = capsys.readouterr().out
    assert "theorem" in printed and "e-0" in printed  # the bound column, max B in exponent form
    for folder, n in (("p", 2), ("r", 2)):
        s = json.loads((tmp_path / folder / "summary.json").read_text())[0]
        assert OPTION_KEYS <= set(s), OPTION_KEYS - set(s)
        assert (s["bound"], s["sensor_noise"], s["noise_seed"], s["step"], s["beta"]) == \
            ("theorem", 1e-4, 5, STEP, 2.0)
        header = (tmp_path / folder / (s.get("csv") or "")).read_text().splitlines()[0].split(",")
        assert "measured.x[1]" in header or "measured." in ",".join(header)
        assert any(h.startswith("B_true[") for h in header)
        for name in ("d_residual", "guarantee", "monitor_trips"):  # recorded when the FMU has them
            if s.get("monitor_trips") is not None:
                assert f"controller.{name}" in header
        if s.get("noise_bound") is not None:
            assert s["noise_bound"] == pytest.approx(4e-4 * math.sqrt(n))


def test_matrix_json_carries_the_options(tmp_path, capsys):
    assert main(["matrix", "--scenarios", "linear", "--modes", "rise", "--variants", "fmi2-cs", "--step", "0.004",
                 "--bound", "floored", "--set", "beta=2", "--out", str(tmp_path), "--no-progress",
                 "--workers", "1"]) == 0
    rows = json.loads((tmp_path / "matrix.json").read_text())
    assert len(rows) == 1 and OPTION_KEYS <= set(rows[0]), OPTION_KEYS - set(rows[0])
    assert (rows[0]["bound"], rows[0]["step"], rows[0]["beta"], rows[0]["sensor_noise"]) == \
        ("floored", 0.004, 2.0, 0.0)
    assert rows[0]["steps"] == round(8.0 / 0.004)


def test_noise_without_a_noise_term_is_the_negative_control(fmus, paper_scenario_fmus, tmp_path):
    """Qualitative only (numbers are the method's, issue 10): sensor noise inflates the
    measured residual ||d_m - d_hat|| (the increment (x_k - x_{k-1})/h carries the noise
    over h), and a declared noise bound raises the sampled d_UB above the one without it."""
    if not has_parameter(fmus["controller"], "noise_bound"):
        pytest.skip("the controller FMU has no sampled bound yet")
    runs = {}
    for name, sigma, user in (("quiet", 0.0, None), ("noisy", 1e-4, None), ("blind", 1e-4, {"noise_bound": "0"})):
        runs[name] = run_case(paper_scenario_fmus, tmp_path / name, settings=LoopSettings("sampled", sigma), user=user, stop=1.0)
    # after the observer's transient (the first half second): the noise's share of the residual
    late = {name: np.mean(col["controller.d_residual"][500:]) for name, (_, col) in runs.items()}
    assert late["noisy"] > 1.5 * late["quiet"]
    assert runs["blind"][0]["noise_bound"] == 0.0 and runs["noisy"][0]["noise_bound"] > 0
    assert runs["noisy"][0]["mean_d_ub"] > runs["blind"][0]["mean_d_ub"]


# -- sweep ---------------------------------------------------------------------------------------------

def test_sweep_spec_takes_bound_and_noise():
    from rise_cbf.harness.sweep.spec import SpecError, build_spec

    spec = build_spec(None, ["sensor_noise=0,1e-4"], scenarios="robot", bound="sampled", noise_seed=3)
    points = spec.points()
    assert [(p["bound"], p["sensor_noise"], p["noise_seed"]) for p in points] == \
        [("sampled", 0.0, 3), ("sampled", 1e-4, 3)]
    assert spec.to_dict()["bound"] == "sampled"
    with pytest.raises(SpecError, match="expected a standard deviation >= 0"):
        build_spec(None, ["sensor_noise=-1"], scenarios="robot")
    with pytest.raises(SpecError, match="--bound: got 'x'"):
        build_spec(None, [], scenarios="robot", bound="x")
    fixed = build_spec(None, [], scenarios="robot", tools="fmpy,libcosim", sensor_noise=1e-4)
    assert {p["tool"] for p in fixed.points()} == {"fmpy"}  # libcosim cannot add noise: skipped
    assert any("libcosim" in reason for _, reason in fixed.combinations()[1])
