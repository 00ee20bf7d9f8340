"""The native (C) FMI 3 co-simulation plant (harness/build/native_plants.py, fmu_src/native_plant/c/plant_hooks.c with the FMI 3 glue)
against the Python FMI 3 plant FMU (plants/fmu/fmi3_plant.py, pythonfmu3).

The native FMU must be a drop-in replacement of the Python one for co-simulation: the same
variables (names, value references, causalities, variabilities, start values, units),
``fmpy.validate`` clean, the same outputs step by step for the same inputs (open loop) and
in a closed loop, several instances per process, FMU state get/set/serialize, a NaN input
refused with an error-status message and fmi3Discard (not a crash), and ``rise-cbf run
--backend native --fmi 3`` running it with the verdicts of the Python backend.
"""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest


pytest.importorskip("casadi")
if shutil.which("gcc") is None and shutil.which("cc") is None:
    pytest.skip("no C compiler", allow_module_level=True)

from fmpy import read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402

from rise_cbf.harness.build.native_plants import build_native_plant  # noqa: E402
from rise_cbf.harness.build.plants import build_plant_fmu  # noqa: E402
from rise_cbf.plants.plant_model import resolve_model  # noqa: E402
from native_plant_driver import PlantDriver, plant_inputs  # noqa: E402

PAPER = "rise_cbf.plants.models.paper:PAPER_PLANT"
ROBOT = "rise_cbf.plants.models.robot:ROBOT_PLANT"
PENDULUM = "rise_cbf.plants.models.pendulum:PENDULUM_PLANT"
PLANT_REFS = (PAPER, ROBOT, PENDULUM)
N_STEPS = 1000
H = 1e-3
TOL = 1e-12
DISCARD = 2


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    return {ref: (build_plant_fmu(ref, tmp_path_factory.mktemp("fmus"), fmi_version=3),
                  build_native_plant(ref, tmp_path_factory.mktemp("fmus"), fmi_version=3))
            for ref in PLANT_REFS}


class Driver(PlantDriver):
    """One FMI 3 co-simulation instance by variable name (fmpy, in process), its log captured."""

    def step(self, t: float, h: float = H):
        return super().step(t, h)


def outputs(model) -> list:
    """Every Float64 the plant computes: time, the states, der(<state>), d_true."""
    return ["time", *model.state_names, *(f"der({s})" for s in model.state_names),
            *(f"d_true[{i + 1}]" for i in range(model.n))]


def _inputs(model, seed: int = 1) -> np.ndarray:
    return plant_inputs(model, N_STEPS, seed)


def run_open_loop(path: Path, model, params: dict, inputs: np.ndarray) -> np.ndarray:
    d = Driver(path)
    names = outputs(model)
    try:
        d.start(params)
        rows = [d.get(names)]
        for k, u in enumerate(inputs):
            d.fmu.setFloat64([d.vr[n] for n in model.input_names], list(map(float, u)))
            rows.append(d.get(names))  # a set input shows at once in der and d_true
            d.step(k * H)
            rows.append(d.get(names))
        return np.array(rows)
    finally:
        d.close()


def feedback(model, x: np.ndarray, t: float) -> np.ndarray:
    """A state feedback law (the closed loop): toward a moving reference, bounded."""
    ref = 0.5 * np.sin(2.0 * t + np.arange(model.m))
    return np.clip(-1.5 * (x[:model.m] - ref), -2.0, 2.0) if model.m <= model.n else np.zeros(model.m)


def run_closed_loop(path: Path, model, params: dict, n_steps: int = N_STEPS) -> np.ndarray:
    d = Driver(path)
    names = outputs(model)
    try:
        d.start(params)
        rows = [d.get(names)]
        for k in range(n_steps):
            x = d.get(list(model.state_names))
            d.fmu.setFloat64([d.vr[n] for n in model.input_names], list(map(float, feedback(model, x, k * H))))
            d.step(k * H)
            rows.append(d.get(names))
        return np.array(rows)
    finally:
        d.close()


def deviation(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(a))))


@pytest.mark.parametrize("ref", PLANT_REFS)
def test_validates_and_has_the_python_variables(built, ref):
    from fmpy.validation import validate_fmu

    py, native = built[ref]
    assert validate_fmu(str(native)) == []
    md_py, md_n = read_model_description(str(py)), read_model_description(str(native))
    shape = lambda md: [(v.name, v.valueReference, v.causality, v.variability, v.type, v.start, v.unit,  # noqa: E731
                         v.initial, v.min, v.max, getattr(v.derivative, "valueReference", None))
                        for v in md.modelVariables]
    assert shape(md_n) == shape(md_py)
    assert md_n.fmiVersion == "3.0" and md_n.modelExchange is None and md_py.modelExchange is not None
    cs = md_n.coSimulation
    assert cs.modelIdentifier == md_py.coSimulation.modelIdentifier == resolve_model(ref).name + "Fmi3"
    assert Path(native).name == f"{cs.modelIdentifier}_native.fmu"
    assert md_n.guid != md_py.guid
    import xml.etree.ElementTree as ET
    import zipfile

    with zipfile.ZipFile(native) as z:
        names = z.namelist()
        xml = z.read("modelDescription.xml").decode()
    attrs = ET.fromstring(xml).find("CoSimulation").attrib
    assert (attrs["needsExecutionTool"], attrs["canGetAndSetFMUState"], attrs["canSerializeFMUState"],
            attrs["canBeInstantiatedOnlyOncePerProcess"]) == ("false", "true", "true", "false")
    assert "documentation/licenses/NOTICE.txt" in names and "binaries/x86_64-linux/" + cs.modelIdentifier + ".so" in names
    assert not any(n.startswith("resources/") for n in names)  # no Python
    assert "RuntimeRequirements" not in xml and "<Annotations" not in xml


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("ref", PLANT_REFS)
def test_open_loop_matches_python(built, ref, integrator):
    model = resolve_model(ref)
    py, native = built[ref]
    params = {"integrator": integrator, "substeps": 4}
    u = _inputs(model)
    a = run_open_loop(py, model, params, u)
    b = run_open_loop(native, model, params, u)
    assert np.all(np.isfinite(a)) and a.shape == b.shape == (2 * N_STEPS + 1, len(outputs(model)))
    dev = deviation(a, b)
    print(f"{model.name} {integrator} open loop: max relative deviation {dev:.3e}")
    assert dev <= TOL, f"{ref} {integrator}: max relative deviation {dev:.3e}"
    assert float(np.max(np.abs(a[-1] - a[0]))) > 1e-3  # the plant moved
    np.testing.assert_array_equal(b[::2, 0], [0.0] + [k * H + H for k in range(N_STEPS)])  # time: t + h
    np.testing.assert_array_equal(b[:, 0], a[:, 0])


@pytest.mark.parametrize("ref", PLANT_REFS)
def test_closed_loop_matches_python(built, ref):
    model = resolve_model(ref)
    py, native = built[ref]
    params = {"integrator": "rk4", "substeps": 4}
    a = run_closed_loop(py, model, params)
    b = run_closed_loop(native, model, params)
    dev = deviation(a, b)
    print(f"{model.name} closed loop: max relative deviation {dev:.3e}")
    assert dev <= TOL, f"{ref}: max relative deviation {dev:.3e}"
    # negative control: a parameter changed by 1e-9 on one side shows
    if model.params:
        name, value = next(iter(model.params.items()))
        c = run_closed_loop(native, model, dict(params, **{name: float(value) * (1 + 1e-9)}))
        assert float(np.max(np.abs(a - c))) > TOL


def test_two_instances_in_one_process(built):
    """Two instances of one FMU (different parameters) and the paper plant beside them, stepped
    interleaved: each is the one instance run alone."""
    model = resolve_model(ROBOT)
    _, native = built[ROBOT]
    u = _inputs(model)[:300]
    alone = [run_open_loop(native, model, {"wind_1": w}, u)[::2] for w in (0.3, 0.1)]
    a, b, other = Driver(native, "a"), Driver(native, "b"), Driver(built[PAPER][1], "paper")
    try:
        a.start({"wind_1": 0.3})
        b.start({"wind_1": 0.1})
        other.start({})
        rows = ([a.get(outputs(model))], [b.get(outputs(model))])
        for k, uk in enumerate(u):
            for d, r in zip((a, b), rows):
                d.fmu.setFloat64([d.vr[n] for n in model.input_names], list(map(float, uk)))
                other.fmu.setFloat64([other.vr["u[1]"], other.vr["u[2]"]], [1.0, -1.0])
                other.step(k * H)
                d.step(k * H)
                r.append(d.get(outputs(model)))
        np.testing.assert_array_equal(np.array(rows[0]), alone[0])
        np.testing.assert_array_equal(np.array(rows[1]), alone[1])
        assert not np.array_equal(alone[0], alone[1])
        assert a.read("wind_1") == 0.3 and b.read("wind_1") == 0.1
    finally:
        for d in (a, b, other):
            d.close()


def test_fmu_state_get_set_serialize(built):
    model = resolve_model(PENDULUM)
    _, native = built[PENDULUM]
    names = outputs(model)
    u = _inputs(model)[:400]
    d, e = Driver(native, "d"), Driver(native, "e")
    try:
        d.start({"integrator": "rk4", "substeps": 3})
        for k in range(200):
            d.fmu.setFloat64([d.vr[n] for n in model.input_names], list(map(float, u[k])))
            d.step(k * H)
        state = d.fmu.getFMUState()
        saved = d.get(names)
        rest = []
        for k in range(200, 400):
            d.fmu.setFloat64([d.vr[n] for n in model.input_names], list(map(float, u[k])))
            d.step(k * H)
            rest.append(d.get(names))
        d.fmu.setFMUState(state)  # back to t = 0.2: the same continuation
        np.testing.assert_array_equal(d.get(names), saved)
        again = []
        for k in range(200, 400):
            d.fmu.setFloat64([d.vr[n] for n in model.input_names], list(map(float, u[k])))
            d.step(k * H)
            again.append(d.get(names))
        np.testing.assert_array_equal(np.array(again), np.array(rest))
        # serialized, restored into another instance (its parameters come with the state)
        blob = d.fmu.serializeFMUState(state)
        e.start({})
        copy = e.fmu.deserializeFMUState(blob)
        e.fmu.setFMUState(copy)
        np.testing.assert_array_equal(e.get(names), saved)
        assert e.read("integrator") == "rk4" and e.read("substeps") == 3
        e.fmu.setFloat64([e.vr[n] for n in model.input_names], list(map(float, u[200])))
        e.step(200 * H)
        np.testing.assert_array_equal(e.get(names), rest[0])
        e.fmu.freeFMUState(copy)
        # foreign bytes are refused with a message, not a crash
        with pytest.raises(FMICallException):
            e.fmu.deserializeFMUState(b"\0" * len(blob))
        with pytest.raises(FMICallException):
            e.fmu.deserializeFMUState(blob[:-1])
        assert any("not a state of this FMU" in m for _, _, m in e.messages)
        d.fmu.freeFMUState(state)
    finally:
        d.close()
        e.close()


def _step_status(d: Driver, t: float, h: float = H) -> int:
    try:
        d.step(t, h)
    except FMICallException as err:
        return err.status
    return 0


@pytest.mark.parametrize("which", ["python", "native"])
def test_nan_input_is_refused_not_a_crash(built, which):
    """Negative control: a NaN input refuses the step (fmi3Discard, an error-status message naming
    it), in the Python plant and the native one alike; the state is unchanged and the instance
    goes on with a finite input."""
    model = resolve_model(ROBOT)
    path = built[ROBOT][0 if which == "python" else 1]
    d = Driver(path)
    try:
        d.start({})
        assert _step_status(d, 0.0) == 0
        before = d.get(list(model.state_names))
        d.fmu.setFloat64([d.vr["v1"]], [float("nan")])
        assert _step_status(d, H) == DISCARD
        errors = [m for s, _, m in d.messages if s == 3]  # fmi3Error: logged even with loggingOn = false
        assert any("input 'v1' is nan at t = 0.001: expected a finite number" in m for m in errors), d.messages
        np.testing.assert_array_equal(d.get(list(model.state_names)), before)
        d.fmu.setFloat64([d.vr["v1"]], [0.5])
        assert _step_status(d, H) == 0
        assert d.read("time") == 2 * H
    finally:
        d.close()


def test_refusals(built):
    """Invalid parameters refuse the initialization and every later step (fmi_guard's policy);
    a bad value reference, a wrong type, a set output and a parameter set after initialization
    are fmi3Error with a message; doStep after fmi3Terminate is an error until fmi3Reset."""
    _, native = built[PENDULUM]
    for params, text in (({"mass": -1.0}, "invalid parameter 'mass': got -1.0, expected mass > 0"),
                         ({"integrator": "midpoint"}, "invalid parameter 'integrator': got 'midpoint'"),
                         ({"substeps": 0}, "invalid parameter 'substeps': got 0, expected an integer >= 1"),
                         ({"x0[1]": float("inf")}, "invalid parameter 'x0[1]': got inf, expected a finite number")):
        d = Driver(native)
        try:
            d.start(params)
            assert _step_status(d, 0.0) == DISCARD, params
            assert any(text in m for _, _, m in d.messages), (text, d.messages)
            assert any("the initialization was refused" in m for _, _, m in d.messages)
        finally:
            d.close()
    d = Driver(native)
    try:
        d.start({})
        for call in (lambda: d.fmu.getFloat64([999]), lambda: d.fmu.getInt32([d.vr["mass"]]),
                     lambda: d.fmu.setFloat64([d.vr["theta"]], [1.0]), lambda: d.fmu.setFloat64([d.vr["time"]], [1.0]),
                     lambda: d.fmu.setFloat64([d.vr["mass"]], [2.0])):
            with pytest.raises(FMICallException) as err:
                call()
            assert err.value.status == 3
        words = " | ".join(m for _, _, m in d.messages)
        for text in ("got value reference 999", "is a Float64", "'theta' is an output", "independent variable",
                     "parameter 'mass' is fixed"):
            assert text in words, text
        assert _step_status(d, 0.0) == 0 and _step_status(d, H, h=float("nan")) == DISCARD
        d.fmu.terminate()
        assert _step_status(d, H) == 3
        d.fmu.reset()  # back to the start values: settable again, steps again
        d.start({"mass": 2.0})
        assert d.read("mass") == 2.0 and _step_status(d, 0.0) == 0
    finally:
        d.close()


def test_start_time(built):
    """The time starts at fmi3EnterInitializationMode's startTime (pythonfmu3 keeps 0 until the
    first step; both agree from the first step on)."""
    model = resolve_model(ROBOT)
    py, native = built[ROBOT]
    values = []
    for path in (py, native):
        d = Driver(path)
        try:
            d.start({}, start_time=3.0)
            first = d.read("time")
            d.step(3.0)
            values.append((first, d.get(outputs(model))))
        finally:
            d.close()
    assert values[0][0] == 0.0 and values[1][0] == 3.0
    # two builds of one model (numpy against C's libm): equal under the reproducibility contract
    import contract

    np.testing.assert_allclose(values[0][1], values[1][1], rtol=contract.FLOOR_RELATIVE, atol=0.0)
    assert values[1][1][0] == 3.0 + H


def test_backend_plan_fmi3():
    from rise_cbf.harness.runs.scenario_run import NATIVE, PYTHON, RunOptions, backend_plan, plan_text
    from rise_cbf.scenarios.library import SCENARIOS

    robot, paper = SCENARIOS["robot"], SCENARIOS["paper"]
    cs3 = RunOptions(backend="native", fmi=3)
    assert backend_plan(robot, cs3) == {"controller": NATIVE, "plant": NATIVE}
    assert plan_text(backend_plan(robot, cs3), cs3).endswith(
        "plant native (C); stepping loop in Python (FMI 3: the C loop steps FMI 2 co-simulation FMUs only)")
    assert backend_plan(paper, cs3) == {"controller": NATIVE, "plant": NATIVE, "tracker": NATIVE}
    me3 = RunOptions(backend="native", fmi=3, interface="me")
    assert backend_plan(robot, me3) == {"controller": NATIVE, "plant": PYTHON}
    assert "stepping loop in Python (a Python component)" in plan_text(backend_plan(robot, me3), me3)
    cs2 = RunOptions(backend="native")
    assert "stepping loop in C (all native, Gauss-Seidel)" in plan_text(backend_plan(robot, cs2), cs2)


def test_cli_run_native_fmi3(tmp_path, capsys):
    """rise-cbf run robot --backend native --fmi 3: the native FMI 3 controller and plant, stepped
    by the Python master (the C loop is FMI 2 only), with the verdicts of the Python backend."""
    from rise_cbf.harness.cli import main
    from rise_cbf.harness.runs.scenario_run import NATIVE, PYTHON

    runs = {}
    for backend in ("python", "native"):
        out = tmp_path / backend
        assert main(["run", "robot", "--backend", backend, "--fmi", "3", "--stop-time", "2", "--out", str(out),
                     "--no-progress"]) == 0
        (runs[backend],) = json.loads((out / "summary.json").read_text())
    text = capsys.readouterr().out
    assert "backend native: controller native (C), plant native (C); stepping loop in Python (FMI 3" in text
    py, nat = runs["python"], runs["native"]
    assert py["components"] == {"controller": PYTHON, "plant": PYTHON}
    assert nat["components"] == {"controller": NATIVE, "plant": NATIVE}
    assert (nat["fmi"], nat["interface"], nat["backend"], nat["stepping_loop"]) == (3, "cs", "native", "python")
    assert "not an FMI 2 co-simulation instance" in nat["stepping_loop_reason"]
    assert any(Path(p).name == "RobotPlantFmi3_native.fmu" for p in (tmp_path / "native" / "fmus").iterdir())
    for key in ("completed", "safe", "identified", "gain_condition_met", "qp_failures", "envelope_holds",
                "xtilde_bound_met", "monitor_trips", "steps"):
        assert nat[key] == py[key], (key, nat[key], py[key])
    assert nat["completed"] and nat["safe"] and nat["steps"] == 2000
    print(f"robot fmi3 run: max B python {py['max_barrier']!r}, native {nat['max_barrier']!r}; final d_tilde "
          f"python {py['final_dtilde']!r}, native {nat['final_dtilde']!r}")
    assert math.isclose(nat["max_barrier"], py["max_barrier"], rel_tol=0, abs_tol=1e-5)



#: The study's part (bench/study_reproducibility.py) that measured each loop, and its CSV's name.
LOOP_STUDY = {"robot": ("robot1", "robot_default_fmi3_cs"), "paper": ("paper2fine", "rise")}


@pytest.mark.record
@pytest.mark.parametrize("name, stop, step, preset", [("robot", 1.0, None, None), ("paper", 2.0, 1e-4, "rise")])
def test_harness_closed_loop_with_the_controller(built, tmp_path, name, stop, step, preset):
    """A scenario's closed loop through the harness (fmpy master, SSP), the same native FMI 3
    controller (and, for the paper, the native tracker) with either FMI 3 plant: the whole record,
    step by step, and the verdicts. The two plants are two builds of one model (numpy against C's
    libm): they agree under the reproducibility contract, each column within the tolerance the
    study measured for this loop across machines and backends (tests/contract.py)."""
    import contract
    from rise_cbf.harness.build.native_controller import build_native_controller
    from rise_cbf.harness.build.native_plants import build_native_tracker
    from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario
    from rise_cbf.scenarios.library import SCENARIOS

    scenario = SCENARIOS[name]
    fmus = {"controller": build_native_controller(scenario.description, tmp_path / "controller", fmi_version=3)}
    if name == "paper":
        fmus["tracker"] = build_native_tracker(tmp_path / "tracker")
    options = RunOptions(fmi=3, stop_time=stop, step=step, preset=preset, backend="native")
    records, summaries = {}, {}
    for which, plant in zip(("python", "native"), built[scenario.plant_ref]):
        record, summary = run_scenario(scenario, dict(fmus, plant=plant), options)
        assert record.completed and record.stepping_loop == "python" and summary["safe"]
        records[which], summaries[which] = record, summary
    a, b = records["python"], records["native"]
    assert a.columns == b.columns and any(c.startswith("plant.d_true") for c in a.columns)
    assert len(a.t) == round(stop / (step or scenario.step)) and np.array_equal(a.t, b.t)
    part, label = LOOP_STUDY[name]
    csv_worst = contract.worst_of(f"{part}_csv", f"{part}_csv_native", label=label)
    worst = [csv_worst.get(column, 0.0) for column in a.columns]
    print(f"{name} closed loop with the native controller: max relative deviation {deviation(a.data, b.data):.3e} "
          f"over {a.data.shape[0]} steps x {a.data.shape[1]} columns")
    assert contract.record_problems(b.data, a.data, worst, a.columns) == []
    figures = contract.worst_of(f"{part}_figures", f"{part}_figures_native")
    assert contract.summary_problems(summaries["native"], summaries["python"], figures) == []
