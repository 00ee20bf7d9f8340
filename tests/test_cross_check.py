"""Reference results in the fmi-cross-check layout: ``rise-cbf cross-check`` writes every
FMU with its _in.csv / _ref.csv / _ref.opt / ReadMe.txt, the files follow the rules, fmpy
reproduces every reference from its _in.csv, and the comparison catches what it must
(a perturbed reference, a changed parameter, inputs one step late, the wrong step).

Tolerance: the reference was computed by fmpy from the same FMU file, with the same
inputs (read back bit for bit from _in.csv) and the same communication points (k h with
h a power of two, so every step size is exact), on the same host and Python stack: the
same floating-point operations in the same order. So the test asks for identical values
(rtol = atol = 0); any difference means that the inputs, the grid or the parameters were
applied differently.
"""
import json
import shutil

import numpy as np
import pytest

from rise_cbf.harness.cli import main
from rise_cbf.harness.cross_check.references import (MAX_FILE_BYTES, NATIVE_SOURCE, OPT_KEYS, PAPER_SOURCE, STEPS, SUMMARY_NAME,
                                 CrossCheckError, compare_results, check_model_dir, fmu_ports, model_dirs,
                                 model_files, native_unavailable, read_csv, read_opt, reference_step,
                                 simulate_reference, tool_version)
from rise_cbf.scenarios.library import SCENARIOS


@pytest.fixture(scope="module")
def layout(tmp_path_factory):
    """The whole layout, made by the command line (FMUs built into a temporary folder)."""
    root = tmp_path_factory.mktemp("cross_check")
    code = main(["cross-check", "--out", str(root / "xc"), "--build-dir", str(root / "build")])
    summary = json.loads((root / "xc" / SUMMARY_NAME).read_text())
    return {"root": root / "xc", "code": code, "summary": summary,
            "dirs": {(d.parents[4].name, d.name): d for d in model_dirs(root / "xc")}}


def expected_models():
    """(FMI folder, model name) of every model the layout must hold, from the sources."""
    from rise_cbf.plants.plant_model import resolve_model
    from rise_cbf.rise_cbf_filter.system import load_description

    fmi2 = {"RiseCbfController", "PaperPlant", "SpiralTracker"}      # the paper's build_all
    fmi3 = set()
    for scenario in SCENARIOS.values():
        # the paper scenario's FMI 2 controller and plant are the paper's own: listed once
        controller = f"{load_description(scenario.description).name}Controller"
        plant = resolve_model(scenario.plant_ref).name
        fmi2 |= {controller, plant}
        fmi3 |= {controller, f"{plant}Fmi3"}
    if native_unavailable() is None:   # the native (C) builds of the paper's FMUs, beside the Python ones
        fmi2 |= {"RiseCbfController_native", "PaperPlant_native", "SpiralTracker_native"}
        fmi3 |= {"RiseCbfController_native"}
    return {("2.0", m) for m in fmi2} | {("3.0", m) for m in fmi3}


#: The native models of the layout and the Python model each one is the build of.
NATIVE_TWINS = {("2.0", "RiseCbfController_native"): ("2.0", "RiseCbfController"),
                ("2.0", "PaperPlant_native"): ("2.0", "PaperPlant"),
                ("2.0", "SpiralTracker_native"): ("2.0", "SpiralTracker"),
                ("3.0", "RiseCbfController_native"): ("2.0", "RiseCbfController")}


def test_command_writes_every_model_and_reproduces_its_closed_loop(layout):
    assert layout["code"] == 0
    assert set(layout["dirs"]) == expected_models()
    native = 4 if native_unavailable() is None else 0
    assert len(layout["dirs"]) == 3 + 4 * len(SCENARIOS) - 2 + native   # the paper's FMI 2 controller and plant: once
    summary = layout["summary"]
    assert summary["ok"] and summary["version"] == tool_version() == "0.1.0"
    assert len(summary["skipped"]) == 2 + (native == 0)
    assert "RiseCbfController (FMI 2)" in summary["skipped"][0] and "PaperPlant (FMI 2)" in summary["skipped"][1]
    for m in summary["models"]:
        # every reference equals the closed loop's recording of the same FMU, bit for bit
        assert m["check"]["ok"] and m["check"]["bitwise"], (m["model"], m["check"])
        assert m["check"]["compared"] == len(m["outputs"]), m["model"]
        if m["role"] == "plant" and m["source"] not in (PAPER_SOURCE, NATIVE_SOURCE):
            # the loop ran the plant with RK4, the reference is at the start value (Euler)
            assert m["loop_parameters_off_start"] == {"integrator": "rk4", "substeps": 4}
            assert m["start_value_effect"]["max_abs"] > 0.0
        else:
            assert m["start_value_effect"] is None


def test_layout_paths_and_file_formats(layout):
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu

    platforms = {"2.0": "linux64", "3.0": "x86_64-linux"}
    for (fmi, name), d in layout["dirs"].items():
        rel = d.relative_to(layout["root"]).parts
        assert rel == ("fmus", fmi, "cs", platforms[fmi], "rise-cbf", "0.1.0", name)
        assert check_model_dir(d) == [], name
        assert validate_test_fmu(str(d)) == [], name          # fmpy's own cross-check validator
        files = model_files(d)
        inputs, outputs = fmu_ports(files["fmu"])
        assert files["in"].is_file() == bool(inputs), name
        header = files["ref"].read_text().splitlines()[0]
        assert header == ",".join(f'"{n}"' for n in ["time"] + outputs)   # every Real and Integer output
        if inputs:
            assert files["in"].read_text().splitlines()[0] == ",".join(f'"{n}"' for n in ["time"] + inputs)
        lines = files["opt"].read_text().splitlines()
        assert [ln.split(",")[0] for ln in lines] == list(OPT_KEYS) + ["OutputIntervalLength"]
        opts = read_opt(files["opt"])
        step = opts["StepSize"]
        assert step == 2.0 ** round(np.log2(step)) and opts["StopTime"] == STEPS * step and opts["StartTime"] == 0.0
        ref = read_csv(files["ref"])
        assert len(ref) == STEPS + 1 and ref["time"][-1] == opts["StopTime"]
        assert all(p.stat().st_size <= MAX_FILE_BYTES for p in d.iterdir() if p.suffix != ".fmu")
        readme = files["readme"].read_text()
        assert "start value" in readme and "fmpy.simulate_fmu" in readme and f"{name}_ref.csv" in readme


def test_fmpy_reproduces_every_reference(layout):
    """Each FMU run by plain fmpy.simulate_fmu against its _in.csv gives its _ref.csv exactly."""
    for (fmi, name), d in sorted(layout["dirs"].items()):
        reference = read_csv(model_files(d)["ref"])
        result = simulate_reference(d)
        c = compare_results(result, reference, rtol=0.0, atol=0.0)
        assert c.ok and c.bitwise, (fmi, name, c.problems)


def test_native_models_reproduce_their_loops_and_agree_with_the_python_fmus(layout):
    """The native (C) FMUs are in the layout like the others (checked above), and their
    references agree with the Python FMUs' references of the same role under the
    reproducibility contract (docs/developers.md#reproducibility-contract): a C build against
    numpy rounds like another machine (C's libm against numpy's, in the last bit of d_true
    on some CPUs), so plant and tracker agree to the contract's floor (a relative 1e-12), the
    controller within 1e-12 absolute (it repeats the Python filter's operations; no constraint
    of the QP is active over the 0.5 s: rounding differences of the order 1e-15,
    docs/native_controller.md). The FMI 3 native controller equals the FMI 2 one bit for bit:
    the same C on the same machine (its loop has the FMI 2 native plant and tracker)."""
    import contract

    pytest.importorskip("casadi")
    dirs = layout["dirs"]
    by_name = {(m["fmi"], m["model"]): m for m in layout["summary"]["models"]}
    for key, twin in NATIVE_TWINS.items():
        m = by_name[key]
        assert m["source"] == NATIVE_SOURCE and m["check"]["bitwise"] and m["loop_parameters_off_start"] == {}, key
        assert m["outputs"] == by_name[twin]["outputs"] and m["inputs"] == by_name[twin]["inputs"], key
        readme = model_files(dirs[key])["readme"].read_text()
        assert "needsExecutionTool = false" in readme and "native (C) build" in readme, key
        ours, theirs = read_csv(model_files(dirs[key])["ref"]), read_csv(model_files(dirs[twin])["ref"])
        if m["role"] == "controller":
            c = compare_results(ours, theirs, rtol=0.0, atol=1e-12)
        else:
            c = compare_results(ours, theirs, rtol=contract.FLOOR_RELATIVE, atol=0.0)
        assert c.ok, (key, c.problems)
    fmi2 = read_csv(model_files(dirs["2.0", "RiseCbfController_native"])["ref"])
    fmi3 = read_csv(model_files(dirs["3.0", "RiseCbfController_native"])["ref"])
    assert fmi2.tobytes() == fmi3.tobytes()
    # the native controller's loop is a loop of the native FMUs only
    loops = layout["summary"]["loops"]
    assert "SpiralTracker_native -> RiseCbfController_native -> PaperPlant_native" in loops["paper-native"]["description"]


@pytest.fixture(scope="module")
def controller(layout):
    """A model whose observer chatters (the time-varying controller, FMI 3), and its reference."""
    d = layout["dirs"]["3.0", "TimeVaryingController"]
    return d, read_csv(model_files(d)["ref"]), simulate_reference(d)


def test_negative_control_perturbed_reference_is_detected(controller):
    _, reference, result = controller
    assert compare_results(result, reference, rtol=0.0, atol=0.0).ok
    k = len(reference) // 2
    for rel, rtol, atol in ((1e-12, 0.0, 0.0), (1e-6, 1e-9, 1e-12)):
        perturbed = reference.copy()
        perturbed["d_hat[1]"][k] *= 1.0 + rel
        c = compare_results(result, perturbed, rtol=rtol, atol=atol)
        assert not c.ok and c.worst == "d_hat[1]" and c.worst_time == reference["time"][k]
        assert "d_hat[1]" in c.problems[0] and "expected" in c.problems[0]
        assert compare_results(result, reference, rtol=rtol, atol=atol).ok


def test_negative_control_changed_parameter_is_detected(layout, controller):
    d, reference, _ = controller
    c = compare_results(simulate_reference(d, start_values={"beta": 0.0}), reference, rtol=1e-9, atol=1e-12)
    assert not c.ok and c.worst is not None
    plant = layout["dirs"]["2.0", "PaperPlant"]
    c = compare_results(simulate_reference(plant, start_values={"x0[1]": 0.1}),
                        read_csv(model_files(plant)["ref"]), rtol=1e-9, atol=1e-12)
    assert not c.ok and c.worst is not None


def test_negative_control_inputs_one_step_late_are_detected(controller, tmp_path):
    d, reference, _ = controller
    late = tmp_path / d.name
    shutil.copytree(d, late)
    lines = model_files(late)["in"].read_text().splitlines()
    rows = [ln.split(",") for ln in lines[1:]]
    shifted = [[rows[k][0]] + rows[max(k - 1, 0)][1:] for k in range(len(rows))]
    model_files(late)["in"].write_text("\n".join([lines[0]] + [",".join(r) for r in shifted]) + "\n")
    c = compare_results(simulate_reference(late), reference, rtol=1e-9, atol=1e-12)
    assert not c.ok


def test_negative_control_stepping_at_another_interval_is_detected(controller):
    """fmpy's pitfall: a co-simulation FMU is stepped at output_interval, not step_size."""
    d, reference, _ = controller
    step = read_opt(model_files(d)["opt"])["StepSize"]
    c = compare_results(simulate_reference(d, output_interval=2 * step), reference)
    assert not c.ok and c.problems[0].startswith("time: got")


def test_reference_step_is_a_power_of_two_not_above_the_scenario_step():
    assert reference_step(5e-4) == 2.0 ** -11 and reference_step(1e-3) == 2.0 ** -10
    assert reference_step(5e-3) == 2.0 ** -8 and reference_step(2.0 ** -9) == 2.0 ** -9
    assert reference_step(1e-4) == 2.0 ** -11          # the paper's step: coarsened to the smallest allowed
    with pytest.raises(CrossCheckError, match="got -1.0, expected a finite number > 0"):
        reference_step(-1.0)


@pytest.mark.parametrize("text, message", [
    ('time,"x"\n0.0,1.0\n', "expected a name in double quotes"),
    ('"t","x"\n0.0,1.0\n', "got first column 't', expected 'time'"),
    ('"time","x"\n0.0,1.0\n1.0\n', "line 3: got 1 fields, expected 2"),
    ('"time","x"\n0.0,1.0,\n', "line 2: got 3 fields, expected 2"),
    ('"time","x"\n0.0,one\n', "expected numbers only"),
    ('"time","x"\n0.0,nan\n', "expected finite numbers"),
    ('"time","x"\n1.0,1.0\n0.5,1.0\n', "time decreases at line 3"),
])
def test_read_csv_rejects_files_that_break_the_rules(tmp_path, text, message):
    path = tmp_path / "m_ref.csv"
    path.write_text(text)
    with pytest.raises(CrossCheckError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_csv(path)


@pytest.mark.parametrize("text, message", [
    ("StartTime, 0.0\nStopTime, 1.0\nStepSize, 0.5\n", "expected also \\['RelTol'\\]"),
    ("StartTime, 0.0\nStopTime, 1.0\nStepSize, 0.5\nRelTol\n", "line 4: got 'RelTol', expected 'Key, number'"),
    ("StartTime, 1.0\nStopTime, 1.0\nStepSize, 0.5\nRelTol, 1e-6\n", "expected StopTime > StartTime"),
    ("StartTime, 0.0\nStopTime, 1.0\nStepSize, 0.0\nRelTol, 1e-6\n", "expected 0 < StepSize"),
])
def test_read_opt_rejects_bad_files(tmp_path, text, message):
    path = tmp_path / "m_ref.opt"
    path.write_text(text)
    with pytest.raises(CrossCheckError, match=message):
        read_opt(path)


def test_command_refuses_an_unknown_scenario(tmp_path, capsys):
    assert main(["cross-check", "--out", str(tmp_path), "--scenarios", "acc,nope"]) == 2
    assert "--scenarios: got 'acc,nope', expected a comma-separated subset of" in capsys.readouterr().err
