"""A plant FMU from another exporter, CasADi (``tests/casadi_robot_plant.py``): an FMI 3.0
model-exchange FMU of the robot scenario's plant, checked with fmpy alone (interface,
validation, trajectory against ``plants/models/robot.py`` integrated in this process, a negative
control, parameters read back) and run through the scenario pipeline's model-exchange path
against the library's pythonfmu3 plant of the same model."""
import contextlib
import io

import numpy as np
import pytest

from casadi_robot_plant import NAME, X0, build_casadi_robot_plant, skip_unless_toolchain

ROBOT_INPUT = (0.4, -0.3)  # constant v1, v2, m/s
STOP = 5.0
INTERVAL = 0.01
#: |p_FMU - p_reference| allowed on the 0.01 s grid over 5 s: CVode at rtol 1e-10 against
#: RK4 at h = 1e-3 (error ~1e-13); measured 5e-9
TRAJECTORY_TOL = 1e-7


@pytest.fixture(scope="module")
def casadi_fmu(tmp_path_factory):
    skip_unless_toolchain()
    return build_casadi_robot_plant(tmp_path_factory.mktemp("casadi_plant"))


def simulate(fmu, start_values=None, solver="CVode"):
    import fmpy

    inputs = np.array([(0.0, *ROBOT_INPUT), (STOP, *ROBOT_INPUT)],
                      dtype=[("time", np.float64), ("v1", np.float64), ("v2", np.float64)])
    return fmpy.simulate_fmu(str(fmu), validate=True, fmi_type="ModelExchange", solver=solver, stop_time=STOP,
                             output_interval=INTERVAL, step_size=INTERVAL, relative_tolerance=1e-10,
                             record_events=False, input=inputs, start_values=dict(start_values or {}),
                             output=["p1", "p2", "d_true[1]", "d_true[2]"])


def reference(times, x0=X0, params=None, h=1e-3):
    """rise_cbf.plants.models.robot's dynamics integrated here (RK4, h), sampled at ``times`` (multiples of 10 h)."""
    from rise_cbf.plants.models.robot import ROBOT_PLANT

    params = dict(ROBOT_PLANT.params, **(params or {}))
    u = np.array(ROBOT_INPUT)
    x, t, out = np.array(x0, dtype=float), 0.0, []
    per_sample = round(INTERVAL / h)
    for k, tk in enumerate(times):
        assert abs(tk - k * INTERVAL) < 1e-9
        if k:
            for _ in range(per_sample):
                x = ROBOT_PLANT.rk4_step(t, x, u, h, params)
                t += h
        out.append(x.copy())
    return np.array(out), params


def test_casadi_exports_fmi3_model_exchange_with_the_library_names(casadi_fmu):
    import fmpy
    from fmpy import read_model_description

    md = read_model_description(str(casadi_fmu))
    assert md.fmiVersion == "3.0" and md.generationTool == "CasADi"
    assert md.modelExchange is not None and md.coSimulation is None
    assert md.modelExchange.modelIdentifier == NAME
    by_causality = {}
    for v in md.modelVariables:
        by_causality.setdefault(v.causality, set()).add(v.name)
    assert by_causality["input"] == {"v1", "v2"}
    assert by_causality["output"] == {"p1", "p2", "d_true[1]", "d_true[2]"}
    assert by_causality["parameter"] == {"wind_1", "wind_2", "x0[1]", "x0[2]"}
    assert all(v.variability == "tunable" for v in md.modelVariables if v.causality == "parameter")
    # the continuous states are the offsets q = p - x0 (see the builder's docstring)
    assert md.numberOfContinuousStates == 2
    assert [(d.variable.name, d.variable.derivative.name) for d in md.derivatives] == [("der(q1)", "q1"), ("der(q2)", "q2")]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        fmpy.dump(str(casadi_fmu))
    assert "Model Exchange" in out.getvalue() and "3.0" in out.getvalue()


def test_casadi_fmu_passes_fmpy_validation(casadi_fmu, tmp_path):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(casadi_fmu)) == []
    without = build_casadi_robot_plant(tmp_path, with_ground_truth=False)
    assert validate_fmu(str(without)) == []
    from fmpy import read_model_description

    assert not any(v.name.startswith("d_true") for v in read_model_description(str(without)).modelVariables)


def test_trajectory_is_the_model_integrated_in_process(casadi_fmu):
    from rise_cbf.plants.models.robot import wind

    result = simulate(casadi_fmu)
    assert len(result) == round(STOP / INTERVAL) + 1
    x_ref, params = reference(result["time"])
    x = np.stack([result["p1"], result["p2"]], axis=1)
    error = np.max(np.abs(x - x_ref))
    assert error < TRAJECTORY_TOL, error
    assert np.max(np.abs(x - x_ref[0])) > 1.0  # it moved: the comparison is not vacuous
    d = np.stack([result["d_true[1]"], result["d_true[2]"]], axis=1)
    np.testing.assert_allclose(d, np.stack([wind(xk, params) for xk in x]), rtol=0, atol=1e-14)


def test_initial_state_parameters_are_honoured(casadi_fmu):
    x0 = (0.5, -1.0)
    result = simulate(casadi_fmu, {"x0[1]": x0[0], "x0[2]": x0[1]})
    x_ref, _ = reference(result["time"], x0=x0)
    assert (result["p1"][0], result["p2"][0]) == x0
    assert np.max(np.abs(np.stack([result["p1"], result["p2"]], axis=1) - x_ref)) < TRAJECTORY_TOL


def test_negative_control_another_wind_fails_the_comparison(casadi_fmu):
    """The comparison can fail: a stronger wind in the FMU, the default in the reference."""
    result = simulate(casadi_fmu, {"wind_1": 0.6})
    x_ref, _ = reference(result["time"])
    error = np.max(np.abs(np.stack([result["p1"], result["p2"]], axis=1) - x_ref))
    assert error > 1e3 * TRAJECTORY_TOL, error
    windy_ref, _ = reference(result["time"], params={"wind_1": 0.6})
    assert np.max(np.abs(np.stack([result["p1"], result["p2"]], axis=1) - windy_ref)) < TRAJECTORY_TOL


def test_wind_parameter_is_read_back_and_used(casadi_fmu, tmp_path):
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Model

    md = read_model_description(str(casadi_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU3Model(guid=md.guid, unzipDirectory=extract(str(casadi_fmu), unzipdir=str(tmp_path / "x")),
                    modelIdentifier=NAME, instanceName="plant")
    fmu.instantiate()
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.setFloat64([vr["wind_1"]], [0.45])
        fmu.exitInitializationMode()
        assert fmu.getFloat64([vr["wind_1"]]) == [0.45]
        # used, not only stored (a "fixed" CasADi parameter would be stored and ignored)
        assert fmu.getFloat64([vr["d_true[1]"]])[0] == pytest.approx(0.45 * np.sin(X0[1]), rel=1e-15)
        fmu.terminate()
    finally:
        fmu.freeInstance()


def test_known_exporter_defect_event_indicators_fatal_breaks_fmpy_euler(casadi_fmu):
    """CasADi 3.8.2's wrapper returns fmi3Fatal from fmi3GetEventIndicators when the model
    has none; fmpy's fixed-step Euler calls it (n = 0) and fails. Why the tests use CVode."""
    from fmpy.fmi1 import FMICallException

    with pytest.raises(FMICallException, match="fmi3GetEventIndicators"):
        simulate(casadi_fmu, solver="Euler")


def test_casadi_plant_runs_through_the_harness_model_exchange_path(casadi_fmu, scenario_fmus):
    """The scenario pipeline's ME path (rise_cbf.harness.engines.model_exchange3, RK4 4 substeps) runs the CasADi
    plant like the library's pythonfmu3 plant; its state is the model's RK4 in process."""
    from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario
    from rise_cbf.plants.plant_model import resolve_model
    from rise_cbf.scenarios.library import SCENARIOS

    robot = SCENARIOS["robot"]
    options = RunOptions(fmi=3, interface="me", stop_time=1.0)
    fmus = scenario_fmus["robot", 3]
    record, summary = run_scenario(robot, {"controller": fmus["controller"], "plant": casadi_fmu}, options)
    lib_record, lib_summary = run_scenario(robot, fmus, options)
    assert summary["completed"], summary["error"]
    verdicts = ("completed", "safe", "identified", "gain_condition_met", "qp_failures", "steps")
    assert {k: summary[k] for k in verdicts} == {k: lib_summary[k] for k in verdicts}
    assert record.columns == lib_record.columns
    # the states differ in rounding only (q = p - x0 here, p there); the observer's sign
    # term amplifies that a little (measured 3e-11)
    np.testing.assert_allclose(record.data, lib_record.data, rtol=0, atol=1e-8)
    model = resolve_model(robot.plant_ref)
    params = dict(model.params)
    x = np.stack([record.column("plant.p1"), record.column("plant.p2")], axis=1)
    u = np.stack([record.column("controller.v1"), record.column("controller.v2")], axis=1)
    h, n = robot.step, options.substeps
    for k in range(0, len(x) - 1, 97):
        y = x[k].copy()
        for j in range(n):
            y = model.rk4_step(record.t[k] + j * h / n, y, u[k], h / n, params)
        np.testing.assert_allclose(x[k + 1], y, rtol=0, atol=1e-13)
