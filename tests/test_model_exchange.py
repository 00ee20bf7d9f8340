"""Model-exchange plants integrated by the harness (:mod:`rise_cbf.harness.engines.model_exchange`), FMI 2
(:class:`rise_cbf.harness.engines.model_exchange2.ModelExchangePlant2`) and FMI 3
(:class:`rise_cbf.harness.engines.model_exchange3.ModelExchangePlant`) alike, with the robot plant written
in C as a model-exchange FMU of each version (``examples/c_robot_plant_me.py``: made with gcc,
not with pythonfmu) and its variant with a time, a state and a step event."""
import dataclasses
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from rise_cbf.harness.engines.model_exchange2 import ModelExchangePlant2
from rise_cbf.harness.engines.model_exchange3 import ModelExchangePlant
from rise_cbf.harness.fmi.errors import FmuCallError
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance
from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario
from rise_cbf.scenarios.library import SCENARIOS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from c_robot_plant_me import build_c_robot_plant_me  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

VERSIONS = (2, 3)
#: The harness's model-exchange plant of each FMI version.
PLANTS = {2: ModelExchangePlant2, 3: ModelExchangePlant}
#: The derivative call of each version, named in errors.
DERIVATIVES = {2: "fmi2GetDerivatives", 3: "fmi3GetContinuousStateDerivatives"}
ROBOT = SCENARIOS["robot"]
X0 = np.array([-3.0, 1.5])
WIND = {"wind_1": 0.3, "wind_2": 0.2}
VERDICTS = ("completed", "safe", "identified", "gain_condition_met", "qp_failures", "steps")
#: fmpy's CVODE (rtol 1e-10) against a fine RK4 of the same ODE: measured 3e-10.
TOL_FMPY_CVODE = 1e-8
#: The harness's RK4 against a numpy RK4 with the same substeps and the same operations
#: (only libm's sin/cos in C against numpy's could differ): measured 0.
TOL_RK4 = 1e-12
#: The robot loop with the C ME plant against the library's CS plant of the same FMI version
#: (pythonfmu / pythonfmu3, RK4 with 4 substeps both): the same arithmetic; measured 0
#: (bit-identical records).
TOL_LOOP = 1e-12
#: A negative control must miss the handled trajectory by this many tolerances at least.
MARGIN = 100


def f(x, u, wind=WIND):
    """The robot's ODE: p_dot = v + (wind_1 sin p2, wind_2 cos p1)."""
    return np.asarray(u, dtype=float) + np.array([wind["wind_1"] * np.sin(x[1]), wind["wind_2"] * np.cos(x[0])])


def rk4(x, u, h, substeps, wind=WIND):
    """``substeps`` RK4 steps of h / substeps with u held, in the harness's order of operations."""
    dt = h / substeps
    for _ in range(substeps):
        k1 = f(x, u, wind)
        k2 = f(x + dt / 2 * k1, u, wind)
        k3 = f(x + dt / 2 * k2, u, wind)
        k4 = f(x + dt * k3, u, wind)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@pytest.fixture(scope="module")
def me_fmus(tmp_path_factory):
    """{FMI version: the C robot plant as a model-exchange FMU}."""
    return {v: build_c_robot_plant_me(tmp_path_factory.mktemp(f"c_plant_me{v}"), v) for v in VERSIONS}


@pytest.mark.parametrize("version", VERSIONS)
def test_me_plant_passes_fmpy_validate(me_fmus, version):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(me_fmus[version])) == []
    md = read_model_description(str(me_fmus[version]))
    assert md.fmiVersion == f"{version}.0" and md.coSimulation is None and md.modelExchange is not None
    assert [d.variable.derivative.name for d in md.derivatives] == ["p1", "p2"]
    assert {o.variable.name for o in md.outputs} == {"p1", "p2", "d_true[1]", "d_true[2]"}
    assert md.numberOfEventIndicators == 0


@pytest.mark.parametrize("version", VERSIONS)
def test_fmpy_simulate_fmu_matches_the_ode(me_fmus, version):
    """(a) fmpy's own ME driver (CVODE) on the FMU, constant inputs, against the ODE in Python."""
    import fmpy

    u = np.array([0.5, -0.2])
    result = fmpy.simulate_fmu(str(me_fmus[version]), stop_time=2.0, output_interval=0.01,
                               relative_tolerance=1e-10, start_values={"v1": u[0], "v2": u[1]},
                               output=["p1", "p2", "d_true[1]", "d_true[2]"])
    x, h, rows = X0.copy(), 0.01, []
    for _ in range(len(result)):  # a fine RK4 (100 substeps of 1e-4 s): error ~1e-15
        rows.append(x)
        x = rk4(x, u, h, 100)
    expected = np.array(rows)
    got = np.stack([result["p1"], result["p2"]], axis=1)
    assert np.allclose(result["time"], h * np.arange(len(result)), atol=1e-12)
    err = np.max(np.abs(got - expected))
    assert err < TOL_FMPY_CVODE, err
    np.testing.assert_allclose(np.stack([result["d_true[1]"], result["d_true[2]"]], axis=1),
                               np.array([f(xk, (0.0, 0.0)) for xk in got]), rtol=0, atol=1e-15)


@pytest.mark.parametrize("version", VERSIONS)
def test_rk4_states_equal_a_numpy_rk4(me_fmus, version):
    """(b) The plant stepped directly: the states are a numpy RK4 with the same substeps."""
    h, n, substeps = 1e-3, 500, 4
    t = h * np.arange(n)
    u = np.stack([np.sin(5 * t), np.cos(3 * t)], axis=1)
    with PLANTS[version](me_fmus[version], "plant", solver="rk4", substeps=substeps) as plant:
        inp = plant.real_port(["v1", "v2"])
        out = plant.real_port(["p1", "p2", "d_true[1]", "d_true[2]"])
        np.testing.assert_array_equal(out.get()[:2], X0)
        x, worst = X0.copy(), 0.0
        for k in range(n):
            inp.values[:] = u[k]
            inp.set()
            plant.do_step(t[k], h)
            x = rk4(x, u[k], h, substeps)
            y = out.get()
            worst = max(worst, float(np.max(np.abs(y[:2] - x))))
            np.testing.assert_array_equal(y[:2], plant.state)
            np.testing.assert_allclose(y[2:], f(y[:2], (0.0, 0.0)), rtol=0, atol=1e-15)
        assert plant.time == pytest.approx(n * h)
    assert worst <= TOL_RK4, worst


@pytest.mark.parametrize("version", VERSIONS)
def test_parameters_are_set_and_read_back(me_fmus, version):
    """(c) wind_1 and x0 set in initialization mode, read back, and used by the model."""
    params = {"wind_1": 0.45, "x0[1]": -2.5}
    with PLANTS[version](me_fmus[version], "plant", params, solver="rk4", substeps=4) as plant:
        assert plant.get_value("wind_1") == 0.45
        assert plant.get_value("wind_2") == WIND["wind_2"]
        assert plant.get_value("x0[1]") == -2.5
        np.testing.assert_array_equal(plant.state, [-2.5, X0[1]])
        plant.do_step(0.0, 1e-2)
        wind = dict(WIND, wind_1=0.45)
        np.testing.assert_allclose(plant.state, rk4(np.array([-2.5, X0[1]]), (0.0, 0.0), 1e-2, 4, wind),
                                   rtol=0, atol=TOL_RK4)
    with pytest.raises(KeyError, match="has no variable 'wind_3'"):
        PLANTS[version](me_fmus[version], "plant", {"wind_3": 1.0})


@pytest.fixture(scope="module", params=VERSIONS)
def loop_runs(request, me_fmus, scenario_fmus):
    """(version, the robot loop with the C ME plant, the same loop with the library's CS plant)."""
    version = request.param
    fmus = scenario_fmus["robot", version]
    me = run_scenario(ROBOT, {"controller": fmus["controller"], "plant": me_fmus[version]},
                      RunOptions(fmi=version, interface="me", stop_time=1.0))
    cs = run_scenario(ROBOT, fmus, RunOptions(fmi=version, stop_time=1.0))
    return version, me, cs


def test_robot_scenario_with_the_me_plant_matches_the_library_cs_plant(loop_runs):
    """(d) The robot loop through the harness: same verdicts and records as the CS plant."""
    version, (r_me, s_me), (r_cs, s_cs) = loop_runs
    assert s_me["completed"], s_me["error"]
    assert s_me["interface"] == "me" and s_me["fmi"] == version and s_me["me_solver"] == "rk4"
    assert {k: s_me[k] for k in VERDICTS} == {k: s_cs[k] for k in VERDICTS}
    assert r_me.columns == r_cs.columns
    states = ["plant.p1", "plant.p2"]
    x_me = np.stack([r_me.column(c) for c in states], axis=1)
    x_cs = np.stack([r_cs.column(c) for c in states], axis=1)
    assert np.max(np.abs(x_me - x_cs)) <= TOL_LOOP
    np.testing.assert_allclose(r_me.data, r_cs.data, rtol=0, atol=TOL_LOOP)
    # the plant's bound parameters (x0) arrived and were read back
    assert r_me.parameters_read["plant"] == {"x0[1]": -3.0, "x0[2]": 1.5}


def test_negative_control_another_wind_is_seen(me_fmus, scenario_fmus, loop_runs):
    """(e) The comparison can fail: a stronger wind gives states far outside TOL_LOOP."""
    version, (r_me, _), _ = loop_runs
    windy = dataclasses.replace(ROBOT, plant_parameters={"wind_1": 0.6})
    record, summary = run_scenario(windy, {"controller": scenario_fmus["robot", version]["controller"],
                                           "plant": me_fmus[version]},
                                   RunOptions(fmi=version, interface="me", stop_time=1.0))
    assert summary["completed"]
    assert record.parameters_read["plant"]["wind_1"] == 0.6
    diff = np.max(np.abs(record.column("plant.p2") - r_me.column("plant.p2")))
    assert diff > 1e-3 > 1e6 * TOL_LOOP, diff


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("solver", ["rk4", "cvode"])
def test_non_finite_input_raises_naming_the_call(me_fmus, version, solver):
    """(f) A NaN input (the C plant does not check it) gives non-finite derivatives: FmuCallError, no crash."""
    with PLANTS[version](me_fmus[version], "plant", solver=solver, substeps=4) as plant:
        inp = plant.real_port(["v1", "v2"])
        inp.values[:] = [0.1, 0.0]
        inp.set()
        plant.do_step(0.0, 1e-3)
        inp.values[:] = [np.nan, 0.0]
        inp.set()
        with pytest.raises(FmuCallError, match=f"{DERIVATIVES[version]} returned non-finite derivatives") as info:
            plant.do_step(1e-3, 1e-3)
        assert info.value.function == DERIVATIVES[version] and info.value.instance == "plant"
        assert np.all(np.isfinite(plant.state))  # the last accepted state is kept
    # the process goes on: a fresh instance runs
    with PLANTS[version](me_fmus[version], "plant2", solver=solver) as plant:
        plant.do_step(0.0, 1e-3)
        assert np.all(np.isfinite(plant.state))


def test_cvode_close_to_rk4_in_the_loop(me_fmus, scenario_fmus, loop_runs):
    """The CVODE solver through the harness: same verdicts, states close to RK4's."""
    version, (r_rk4, s_rk4), _ = loop_runs
    record, summary = run_scenario(ROBOT, {"controller": scenario_fmus["robot", version]["controller"],
                                           "plant": me_fmus[version]},
                                   RunOptions(fmi=version, interface="me", stop_time=1.0, me_solver="cvode"))
    assert summary["completed"] and summary["safe"] == s_rk4["safe"]
    assert np.max(np.abs(record.column("plant.p1") - r_rk4.column("plant.p1"))) < 1e-6


def test_wrong_fmus_are_refused(me_fmus, scenario_fmus):
    """An FMU of the other version, or without the interface asked for, is refused with a clear error."""
    with pytest.raises(ValueError, match="got FMI 3.0 with model exchange, expected an FMI 2 model-exchange FMU"):
        ModelExchangePlant2(scenario_fmus["robot", 3]["plant"], "plant")
    with pytest.raises(ValueError, match="got FMI 2.0 without model exchange"):
        ModelExchangePlant2(scenario_fmus["robot", 2]["plant"], "plant")
    with pytest.raises(ValueError, match="got FMI 2.0 with model exchange, expected an FMI 3 model-exchange FMU"):
        ModelExchangePlant(me_fmus[2], "plant")
    with pytest.raises(ValueError, match="got FMI 2.0 without co-simulation, expected an FMI 2 co-simulation FMU"):
        FmuInstance(me_fmus[2], "plant")
    with pytest.raises(ValueError, match="got FMI 3.0 without co-simulation, expected an FMI 3 co-simulation FMU"):
        Fmu3Instance(me_fmus[3], "plant")
    with pytest.raises(ValueError, match="got FMI 3.0 with co-simulation, expected an FMI 2 co-simulation FMU"):
        FmuInstance(scenario_fmus["robot", 3]["plant"], "plant")
    # refused before anything runs, naming the FMU
    with pytest.raises(ValueError, match="interface 'me': the plant FMU RobotPlant.fmu has no model exchange"):
        run_scenario(ROBOT, scenario_fmus["robot", 2], RunOptions(fmi=2, interface="me", stop_time=0.01))
    for plant_class, fmu in ((ModelExchangePlant2, me_fmus[2]), (ModelExchangePlant, me_fmus[3])):
        with pytest.raises(ValueError, match="solver: got 'euler'"):
            plant_class(fmu, "plant", solver="euler")


# --- events: the variant of the plant with a time, a state and a step event, in both versions ---

@pytest.fixture(scope="module")
def events_fmus(tmp_path_factory):
    return {v: build_c_robot_plant_me(tmp_path_factory.mktemp(f"c_plant_me{v}_events"), v, events=True)
            for v in VERSIONS}


def _run_plant(fmu, version, params, u, n, h=1e-3, solver="rk4", substeps=4):
    """Step the plant n times with u held; returns (states after each step, events handled, d_true after)."""
    with PLANTS[version](fmu, "plant", params, solver=solver, substeps=substeps) as plant:
        inp = plant.real_port(["v1", "v2"])
        out = plant.real_port(["p1", "p2", "d_true[1]", "d_true[2]"])
        inp.values[:] = u
        inp.set()
        rows = []
        for k in range(n):
            plant.do_step(k * h, h)
            rows.append(out.get()[:2].copy())
            np.testing.assert_array_equal(rows[-1], plant.state)
        return np.array(rows), plant.events, out.get()[2:].copy()


def _plain(u, n, h=1e-3, substeps=4):
    """The states without any event: what an engine that ignored the events would give."""
    x, rows = X0.copy(), []
    for _ in range(n):
        x = rk4(x, u, h, substeps)
        rows.append(x)
    return np.array(rows)


@pytest.mark.parametrize("version", VERSIONS)
def test_events_variant_passes_fmpy_validate_and_is_the_plain_plant_without_events(events_fmus, me_fmus, version):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(events_fmus[version])) == []
    md = read_model_description(str(events_fmus[version]))
    assert md.numberOfEventIndicators == 1 and md.modelExchange.needsCompletedIntegratorStep
    u = np.array([0.3, -0.1])
    x_events, events, _ = _run_plant(events_fmus[version], version, {}, u, 50)
    x_plain, _, _ = _run_plant(me_fmus[version], version, {}, u, 50)
    assert events == 0
    np.testing.assert_array_equal(x_events, x_plain)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("solver", ["rk4", "cvode"])
def test_time_event_splits_the_step(events_fmus, version, solver):
    """t_gust inside a communication step: integrated up to it, the event handled there, then the rest.

    Negative controls: the event handled only at the end of its step, and the event never
    handled (an engine that discards nextEventTime, as the FMI 3 engine did before issue 19),
    both miss the states by far more than the tolerance."""
    h, n, t_gust, u = 1e-3, 30, 0.0105, np.array([0.2, 0.1])
    got, events, d_true = _run_plant(events_fmus[version], version, {"t_gust": t_gust}, u, n, h, solver=solver)
    gust = {k: 2 * v for k, v in WIND.items()}
    x, x_late, rows, rows_late = X0.copy(), X0.copy(), [], []
    for k in range(n):
        t, te = k * h, k * h + h
        if t < t_gust < te:
            x = rk4(rk4(x, u, t_gust - t, 4), u, te - t_gust, 4, gust)
        else:
            x = rk4(x, u, h, 4, gust if t >= t_gust else WIND)
        x_late = rk4(x_late, u, h, 4, gust if te > t_gust + h else WIND)  # the event at the step's end
        rows.append(x)
        rows_late.append(x_late)
    # CVODE at rtol 1e-8, restarted every step: measured 2e-7 after 30 steps
    tol = TOL_RK4 if solver == "rk4" else 1e-6
    assert events == 1
    assert np.max(np.abs(got - np.array(rows))) <= tol
    assert np.max(np.abs(np.array(rows_late) - np.array(rows))) > MARGIN * tol  # the split matters (1.5e-4)
    assert np.max(np.abs(_plain(u, n, h) - np.array(rows))) > MARGIN * tol  # the event matters (5.8e-3)
    np.testing.assert_allclose(d_true, f(got[-1], (0.0, 0.0), gust), rtol=0, atol=1e-15)


@pytest.mark.parametrize("version", VERSIONS)
def test_state_event_is_handled_at_the_communication_point(events_fmus, version):
    """Event indicator p1 - p1_kick changes sign during a step: event at its end, p2 jumps, states re-read.

    Negative control: without the event (an engine that reads no event indicators, as the
    FMI 3 engine before issue 19) p2 misses the jump."""
    h, n, p1_kick, kick, u = 1e-3, 20, -2.99, 0.01, np.array([1.0, 0.0])
    got, events, _ = _run_plant(events_fmus[version], version, {"p1_kick": p1_kick, "kick": kick}, u, n, h)
    x, above, rows = X0.copy(), False, []
    for _ in range(n):
        x = rk4(x, u, h, 4)
        if (x[0] > p1_kick) != above:
            above = not above
            x = x + np.array([0.0, kick])
        rows.append(x)
    assert events == 1 and above
    assert np.max(np.abs(got - np.array(rows))) <= TOL_RK4
    assert np.max(np.abs(_plain(u, n, h) - np.array(rows))) > MARGIN * TOL_RK4  # the jump: about kick


@pytest.mark.parametrize("version", VERSIONS)
def test_step_event_from_completed_integrator_step(events_fmus, version):
    """CompletedIntegratorStep asks for event mode (p2 crossed p2_kick) after an RK4 substep: p1 jumps there.

    Negative controls: the event ignored, and the event handled only at the communication
    point (not after the substep that completed), both miss the states."""
    h, n, p2_kick, kick, u = 1e-3, 10, X0[1] + 1e-3, 0.01, np.array([0.0, 1.0])
    got, events, _ = _run_plant(events_fmus[version], version, {"p2_kick": p2_kick, "kick": kick}, u, n, h)
    x, x_late, above, above_late, rows, rows_late = X0.copy(), X0.copy(), False, False, [], []
    for _ in range(n):
        for _ in range(4):  # the FMU needs CompletedIntegratorStep after every substep
            x = rk4(x, u, h / 4, 1)
            if (x[1] > p2_kick) != above:
                above = not above
                x = x + np.array([kick, 0.0])
        x_late = rk4(x_late, u, h, 4)
        if (x_late[1] > p2_kick) != above_late:
            above_late = not above_late
            x_late = x_late + np.array([kick, 0.0])
        rows.append(x)
        rows_late.append(x_late)
    assert events == 1 and above
    assert np.max(np.abs(got - np.array(rows))) <= TOL_RK4
    assert np.max(np.abs(_plain(u, n, h) - np.array(rows))) > MARGIN * TOL_RK4  # the jump: about kick
    assert np.max(np.abs(np.array(rows_late) - np.array(rows))) > MARGIN * TOL_RK4  # a substep late: 2.2e-7
