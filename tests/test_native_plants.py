"""Native (C) plant and tracker FMUs (harness/build/native_plants.py) against the Python FMUs.

Each library plant (scenarios/library.py SCENARIOS' plant_ref) is stepped 2000 times with the
same input sequence in its Python FMU and its native FMU, with both integrators: the states
and d_true must agree to 1e-12. Likewise the spiral tracker (across the spiral's saturation
at t = 50 s). Also: fmpy validate, parameter set and read back, refused parameters and
inputs, and a negative control (a changed parameter on one side must show).
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest


pytest.importorskip("casadi")
if shutil.which("gcc") is None and shutil.which("cc") is None:
    pytest.skip("no C compiler", allow_module_level=True)

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402

from rise_cbf.harness.build.paper_fmus import FMU_SOURCES  # noqa: E402
from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker  # noqa: E402
from rise_cbf.harness.build.plants import build_plant_fmu  # noqa: E402
from rise_cbf.plants.plant_model import resolve_model  # noqa: E402
from rise_cbf.scenarios.library import SCENARIOS  # noqa: E402
from native_plant_driver import PlantDriver, plant_inputs  # noqa: E402

PLANT_REFS = sorted({s.plant_ref for s in SCENARIOS.values() if getattr(s, "plant_ref", None)})
N_STEPS = 2000
H = 1e-3
TOL = 1e-12


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = {ref: (build_plant_fmu(ref, tmp_path_factory.mktemp("fmus"), fmi_version=2), build_native_plant(ref, tmp_path_factory.mktemp("fmus")))
           for ref in PLANT_REFS}
    out["tracker"] = (FMU_SOURCES["tracker"].build(tmp_path_factory.mktemp("fmus")), build_native_tracker(tmp_path_factory.mktemp("fmus")))
    return out


class Driver(PlantDriver):
    """One FMI 2 co-simulation instance by variable name (fmpy, in process)."""


def run_plant(path: Path, model, params: dict, inputs: np.ndarray, h: float = H) -> np.ndarray:
    outputs = list(model.state_names) + [f"d_true[{i + 1}]" for i in range(model.n)]
    d = Driver(path)
    try:
        d.start(params)
        rows = [d.get(outputs)]
        t = 0.0
        for k, u in enumerate(inputs):
            d.fmu.setReal([d.vr[name] for name in model.input_names], list(map(float, u)))
            d.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            t = (k + 1) * h
            rows.append(d.get(outputs))
        return np.array(rows)
    finally:
        d.close()


def _inputs(model, seed: int = 1) -> np.ndarray:
    return plant_inputs(model, N_STEPS, seed)


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("ref", PLANT_REFS)
def test_native_plant_matches_python(built, ref, integrator):
    model = resolve_model(ref)
    py, native = built[ref]
    params = {"integrator": integrator, "substeps": 4}
    u = _inputs(model)
    a = run_plant(py, model, params, u)
    b = run_plant(native, model, params, u)
    assert np.all(np.isfinite(a))
    scale = np.maximum(1.0, np.abs(a))
    dev = float(np.max(np.abs(a - b) / scale))
    assert dev <= TOL, f"{ref} {integrator}: max relative deviation {dev:.3e}"
    assert float(np.max(np.abs(a[-1] - a[0]))) > 1e-3  # the plant moved


def test_negative_control_changed_integrator_and_parameter(built):
    ref = "rise_cbf.plants.models.pendulum:PENDULUM_PLANT"
    model = resolve_model(ref)
    py, native = built[ref]
    u = _inputs(model)[:500]
    a = run_plant(py, model, {"integrator": "rk4", "substeps": 4}, u)
    b = run_plant(native, model, {"integrator": "euler", "substeps": 4}, u)
    assert float(np.max(np.abs(a - b))) > 1e-9  # the integrator parameter is honoured
    c = run_plant(native, model, {"integrator": "rk4", "substeps": 4, "damping": 0.2 * (1 + 1e-9)}, u)
    assert float(np.max(np.abs(a - c))) > TOL


@pytest.mark.parametrize("ref", PLANT_REFS)
def test_native_plant_validates_and_reads_back(built, ref):
    from fmpy.validation import validate_fmu

    model = resolve_model(ref)
    py, native = built[ref]
    assert validate_fmu(str(native)) == []
    md_py, md_n = read_model_description(str(py)), read_model_description(str(native))
    shape = lambda md: [(v.name, v.valueReference, v.causality, v.variability, v.type, v.start, v.unit)  # noqa: E731
                        for v in md.modelVariables]
    assert shape(md_py) == shape(md_n)
    assert md_n.coSimulation.needsExecutionTool is False or md_n.coSimulation.needsExecutionTool == "false" or \
        not md_n.coSimulation.needsExecutionTool
    params = {f"x0[{i + 1}]": float(v) + 0.25 for i, v in enumerate(model.x0)}
    params.update({k: float(v) * 1.5 + (0.1 if float(v) == 0 else 0.0) for k, v in model.params.items()})
    params.update(integrator="rk4", substeps=3)
    reads = []
    for path in (py, native):
        d = Driver(path)
        try:
            d.start(params)
            reads.append({k: d.read(k) for k in params} | {"out": d.get(list(model.state_names) +
                                                                       [f"d_true[{i + 1}]" for i in range(model.n)])})
        finally:
            d.close()
    for k, v in params.items():
        assert reads[0][k] == reads[1][k] == v, k
    np.testing.assert_allclose(reads[1]["out"], reads[0]["out"], rtol=TOL, atol=TOL)
    np.testing.assert_array_equal(reads[1]["out"][:model.n], [params[f"x0[{i + 1}]"] for i in range(model.n)])


def _refusals(path, params, bad_input=None):
    """Whether the first doStep of an instance started with params (and a NaN bad_input) is refused."""
    md = read_model_description(str(path))
    folder = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="neg")
    fmu.instantiate()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    types = {v.name: v.type for v in md.modelVariables}
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    for k, v in params.items():
        if types[k] == "Real":
            fmu.setReal([vr[k]], [v])
        elif types[k] == "Integer":
            fmu.setInteger([vr[k]], [v])
        else:
            fmu.setString([vr[k]], [v])
    fmu.exitInitializationMode()
    if bad_input is not None:
        fmu.setReal([vr[bad_input]], [float("nan")])
    refused = False
    try:
        fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-3)
    except Exception:  # noqa: BLE001 - fmpy raises on fmi2Discard / fmi2Error
        refused = True
    fmu.freeInstance()
    shutil.rmtree(folder, ignore_errors=True)
    return refused


@pytest.mark.parametrize("which", ["python", "native"])
def test_refusals_match(built, which):
    ref = "rise_cbf.plants.models.pendulum:PENDULUM_PLANT"
    path = built[ref][0 if which == "python" else 1]
    assert _refusals(path, {"mass": -1.0}) is True
    assert _refusals(path, {"integrator": "midpoint"}) is True
    assert _refusals(path, {"substeps": 0}) is True
    assert _refusals(path, {}, bad_input="torque") is True
    assert _refusals(path, {}) is False
    tpath = built["tracker"][0 if which == "python" else 1]
    assert _refusals(tpath, {"gain": 0.0}) is True
    assert _refusals(tpath, {}, bad_input="x[1]") is True
    assert _refusals(tpath, {}) is False


def run_tracker(path, start_time, xs, gain=5.0, h=H):
    d = Driver(path)
    names = ["u_nom[1]", "u_nom[2]", "xd[1]", "xd[2]"]
    try:
        d.start({"gain": gain}, start_time)
        rows = [d.get(names)]
        for k, x in enumerate(xs):
            d.fmu.setReal([d.vr["x[1]"], d.vr["x[2]"]], list(map(float, x)))
            d.fmu.doStep(currentCommunicationPoint=start_time + k * h, communicationStepSize=h)
            rows.append(d.get(names))
        return np.array(rows)
    finally:
        d.close()


@pytest.mark.parametrize("start_time", [0.0, 49.0])
def test_native_tracker_matches_python(built, start_time):
    from rise_cbf.harness.fmi.output_timing import fmu_outputs_are_sampled

    py, native = built["tracker"]
    rng = np.random.default_rng(3)
    xs = rng.uniform(-6, 6, (N_STEPS, 2))
    a = run_tracker(py, start_time, xs, gain=4.5)
    b = run_tracker(native, start_time, xs, gain=4.5)
    dev = float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(a))))
    assert dev <= TOL, f"tracker: max relative deviation {dev:.3e}"
    c = run_tracker(native, start_time, xs, gain=4.5 * (1 + 1e-9))  # negative control
    assert float(np.max(np.abs(a - c))) > TOL
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(native)) == []
    assert fmu_outputs_are_sampled(native) and fmu_outputs_are_sampled(py)
