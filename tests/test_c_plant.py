"""A plant FMU the project wrote in C (not pythonfmu; issue 11, item 6), run by the same
scenario pipeline as ``rise-cbf run`` and checked against the library's pythonfmu plant of
the same model, and against that model integrated in this process."""
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario
from rise_cbf.plants.plant_model import resolve_model
from rise_cbf.scenarios.library import SCENARIOS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from c_robot_plant import build_c_robot_plant  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

ROBOT = SCENARIOS["robot"]
OPTIONS = RunOptions(stop_time=1.0)  # h = 1e-3: 1000 steps, the plant integrates RK4 with 4 substeps
VERDICTS = ("completed", "safe", "identified", "gain_condition_met", "qp_failures", "steps")


@pytest.fixture(scope="module")
def c_plant(tmp_path_factory):
    return build_c_robot_plant(tmp_path_factory.mktemp("c_plant"))


@pytest.fixture(scope="module")
def runs(c_plant, scenario_fmus):
    fmus = scenario_fmus["robot", 2]
    c_record, c_summary = run_scenario(ROBOT, {"controller": fmus["controller"], "plant": c_plant}, OPTIONS)
    py_record, py_summary = run_scenario(ROBOT, fmus, OPTIONS)
    return (c_record, c_summary), (py_record, py_summary)


def test_c_plant_runs_through_the_scenario_pipeline_like_the_pythonfmu_plant(runs):
    (c_record, c_summary), (py_record, py_summary) = runs
    assert c_summary["completed"], c_summary["error"]
    assert {k: c_summary[k] for k in VERDICTS} == {k: py_summary[k] for k in VERDICTS}
    assert c_record.columns == py_record.columns  # same variable names: p1, p2, d_true[i], ...
    # C libm and numpy may differ in the last bit of sin/cos; the observer's sign term can
    # amplify that a little, nothing more
    np.testing.assert_allclose(c_record.data, py_record.data, rtol=0, atol=1e-8)
    for key in ("max_barrier", "dtilde_floor", "worst_envelope_ratio", "c1", "c2"):
        assert c_summary[key] == pytest.approx(py_summary[key], rel=1e-6, abs=1e-9), key


def test_c_plant_state_is_the_model_integrated_in_process(runs):
    """The plant's state over each step, from the recorded inputs, by the model's own RK4
    (``rise_cbf.plants.models.robot``), in this process."""
    (c_record, _), _ = runs
    model = resolve_model(ROBOT.plant_ref)
    params = dict(model.params)
    x = np.stack([c_record.column("plant.p1"), c_record.column("plant.p2")], axis=1)
    u = np.stack([c_record.column("controller.v1"), c_record.column("controller.v2")], axis=1)
    h, n = 1e-3, 4
    for k in range(0, len(x) - 1, 97):
        y = x[k].copy()
        for j in range(n):
            y = model.rk4_step(c_record.t[k] + j * h / n, y, u[k], h / n, params)
        np.testing.assert_allclose(x[k + 1], y, rtol=0, atol=1e-13)
    d = np.stack([c_record.column("plant.d_true[1]"), c_record.column("plant.d_true[2]")], axis=1)
    np.testing.assert_allclose(d, np.stack([model.disturbance(0.0, xk, None, params) for xk in x]), atol=1e-15)


def test_negative_control_another_wind_is_seen(c_plant, scenario_fmus, tmp_path):
    """The comparison can fail: the same C plant with a stronger wind gives another record."""
    import dataclasses

    fmus = scenario_fmus["robot", 2]
    windy = dataclasses.replace(ROBOT, plant_parameters={"wind_1": 0.6})
    record, _ = run_scenario(windy, {"controller": fmus["controller"], "plant": c_plant}, OPTIONS)
    base, _ = run_scenario(ROBOT, {"controller": fmus["controller"], "plant": c_plant}, OPTIONS)
    assert np.max(np.abs(record.column("plant.p2") - base.column("plant.p2"))) > 1e-3


def test_c_plant_runs_with_libcosim_as_with_fmpy_jacobi(c_plant, scenario_fmus):
    """The second engine loads the C plant too; same record as our master's Jacobi coupling."""
    fmus = {"controller": scenario_fmus["robot", 2]["controller"], "plant": c_plant}
    lc, s_lc = run_scenario(ROBOT, fmus, RunOptions(stop_time=1.0, tool="libcosim"))
    fj, s_fj = run_scenario(ROBOT, fmus, RunOptions(stop_time=1.0, coupling="jacobi"))
    assert s_lc["completed"], s_lc["error"]
    assert lc.columns == fj.columns and np.array_equal(lc.data, fj.data)
    assert {k: s_lc[k] for k in VERDICTS} == {k: s_fj[k] for k in VERDICTS}
