"""Generic plant FMUs from a PlantModel: FMI 2 co-simulation, FMI 3 co-simulation and model exchange.

The paper's plant is built both ways into tmp_path, validated with fmpy, run open loop
on a recorded input through all four paths (FMI 2 CS, FMI 3 CS, FMI 3 ME with RK4,
FMI 3 ME with CVODE) against a scipy reference, and closed loop in the master with the
FMI 3 ME plant in place of the FMI 2 plant FMU.

Measured agreement (h = 1e-2 s, 5 s, u(t) = (sin t, cos 2t) held over each step; RK4
with 10 substeps): the three RK4 paths agree bitwise (max difference 0); RK4 vs the
reference 3e-14; CVODE (rtol 1e-10) vs the reference 9e-8. Closed loop (1 s, h = 1e-3,
dnn-rise controller, RK4 with 4 substeps in both plants): x, u and d_true of the two
loops agree bitwise; with the ME plant on CVODE (rtol 1e-10) they differ by 2e-8 (x)
and 1.1e-7 (u).
"""
import zipfile

import numpy as np
import pytest
from fmpy.validation import validate_fmu
from scipy.integrate import solve_ivp

from rise_cbf.harness.build.plants import build_plant_fmu, build_plant_fmus, model_identifier, slave_module_name
from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance
from rise_cbf.harness.fmi.errors import FmuCallError
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.harness.engines.master import Component, Connection, CoSimulation
from rise_cbf.harness.engines.model_exchange3 import ModelExchangePlant
from rise_cbf.harness.runs.controller_outputs import CONTROLLER_INTEGERS, CONTROLLER_REALS
from rise_cbf.plants.models.paper import PAPER_PLANT
from rise_cbf.plants.models.paper_example import f_k
from rise_cbf.scenarios.library import PAPER_PRESETS

REF = "rise_cbf.plants.models.paper:PAPER_PLANT"
STEP, STOP = 1e-2, 5.0
OUTPUTS = ["x[1]", "x[2]", "d_true[1]", "d_true[2]"]

#: Tolerances (max abs over the run, states and d_true), a margin above what was measured.
TOL_RK4_PATHS = 1e-13    # FMI 2 CS vs FMI 3 CS vs FMI 3 ME rk4; measured 0 (same arithmetic)
TOL_RK4_VS_REF = 1e-10   # measured 3e-14
TOL_CVODE_VS_REF = 1e-6  # rtol 1e-10; measured 9e-8
TOL_CLOSED_LOOP = 1e-10  # ME rk4 vs FMI 2 rk4 (4 substeps both); measured 0
TOL_CLOSED_LOOP_CVODE = 1e-6  # ME cvode (rtol 1e-10) vs FMI 2 rk4; measured 2e-8 (x), 1.1e-7 (u)


@pytest.fixture(scope="module", autouse=True)
def release_orphaned_fmi2_libraries():
    """Release the interpreter state of FMI 2 libraries that FmuInstance had to keep after a failed init.

    pythonfmu 0.7 trap: its library holds its ``PyState`` only in a static shared_ptr
    (the instance does not share it), and at process exit the C++ static destructor
    frees it before the library's ``__attribute__((destructor))`` resets the same,
    destroyed, shared_ptr: a use-after-free (valgrind: invalid read in
    ``finalizePythonInterpreter``) that corrupts the heap ("corrupted double-linked
    list" at exit, about 1 run in 6 here) whenever a pythonfmu FMI 2 library is still
    loaded at exit: the instances of the invalid-parameter tests must stay (freeing a
    pythonfmu instance whose Python code raised crashes), and a library on which
    ``fmi2GetString`` was called is never unloaded by ``dlclose``. Calling the exported
    ``finalizePythonInterpreter`` once beforehand releases it cleanly (later calls are
    no-ops). pythonfmu3 libraries share the state with their instances and need nothing.
    """
    yield
    from rise_cbf.harness.fmi.fmi2_instance import release_orphans

    release_orphans()  # only pythonfmu FMI 2 libraries have something to release


@pytest.fixture(scope="module")
def plant_fmus(tmp_path_factory):
    """{2: path, 3: path} of the paper plant built as FMI 2 and FMI 3 FMUs."""
    built = build_plant_fmus(tmp_path_factory.mktemp("plant_fmus"), [REF])
    return {version: built[(REF, version)] for version in (2, 3)}


@pytest.fixture(scope="module")
def recorded_input():
    t = STEP * np.arange(int(round(STOP / STEP)))
    return t, np.stack([np.sin(t), np.cos(2.0 * t)], axis=1)


def _open_loop(instances, t, u):
    """Step all instances in lockstep (all loaded at once); returns {name: (N + 1, 4) outputs}."""
    ports = [(inst, inst.real_port(["u[1]", "u[2]"]), inst.real_port(OUTPUTS)) for inst in instances]
    out = {inst.name: np.empty((len(t) + 1, len(OUTPUTS))) for inst in instances}
    for inst, _, op in ports:
        out[inst.name][0] = op.get()
    for k, tk in enumerate(t):
        for inst, ip, op in ports:
            ip.values[:] = u[k]
            ip.set(tk)
            inst.do_step(float(tk), STEP)
            out[inst.name][k + 1] = op.get(tk + STEP)
    return out


def _reference(t, u):
    """Per-interval solve_ivp with u held: states (N + 1, 2)."""
    x = np.array(PAPER_PLANT.x0, dtype=float)
    xs = [x]
    for k, tk in enumerate(t):
        sol = solve_ivp(lambda s, y: PAPER_PLANT.dynamics(s, y, u[k], {}), (tk, tk + STEP), x,
                        method="DOP853", rtol=1e-12, atol=1e-13)
        x = sol.y[:, -1]
        xs.append(x)
    return np.array(xs)


@pytest.mark.parametrize("version", [2, 3])
def test_plant_fmu_passes_fmpy_validate(plant_fmus, version):
    assert validate_fmu(str(plant_fmus[version])) == []


def test_names_do_not_clash_between_versions(plant_fmus):
    assert plant_fmus[2].name == "PaperPlant.fmu" and plant_fmus[3].name == "PaperPlantFmi3.fmu"
    modules = set()
    for version, path in plant_fmus.items():
        with zipfile.ZipFile(path) as z:
            module = z.read("resources/slavemodule.txt").decode()
            # the build's tag follows the prefix: two builds never share a slave module
            prefix, _, tag = module.rpartition("_")
            modules.add(prefix)
            assert len(tag) == 12 and f"resources/_rcfmu_{tag}.py" in z.namelist()  # its private namespace
            assert f"resources/rise_cbf/plants/fmu/fmi{version}_plant.py" in z.namelist()
            assert "resources/rise_cbf/plants/fmu/core.py" in z.namelist()
    assert modules == {slave_module_name("PaperPlant", 2), slave_module_name("PaperPlant", 3)}
    assert model_identifier("PaperPlant", 3) == "PaperPlantFmi3"
    with pytest.raises(ValueError, match="fmi_version: got 4"):
        build_plant_fmu(REF, plant_fmus[2].parent, fmi_version=4)


def test_variables_and_start_values(plant_fmus):
    with FmuInstance(plant_fmus[2], "p2") as p2, Fmu3Instance(plant_fmus[3], "p3") as p3:
        for inst in (p2, p3):
            assert inst.variable("integrator").start == "euler"
            assert inst.get_value("substeps") == 10
            assert inst.get_value("x0[2]") == 0.0
            assert "must not read it" in inst.variable("d_true[1]").description
        # not p2.get_value("integrator"): after fmi2GetString a pythonfmu 0.7 library is never
        # unloaded, which exposes it to the exit-time use-after-free described above
        assert p3.get_value("integrator") == "euler"
        assert p3.variable("der(x[1])").derivative is p3.variable("x[1]")
        with pytest.raises(KeyError, match="has no variable 'y'.*d_true\\[1\\]"):
            p3.variable("y")
    for cls in (Fmu3Instance, ModelExchangePlant):  # a harness-side failure frees the instance normally
        with pytest.raises(KeyError, match="has no variable 'gain'"):
            cls(plant_fmus[3], "p", {"gain": 1.0})


def test_open_loop_fmi2_fmi3_cs_me_and_reference_agree(plant_fmus, recorded_input):
    t, u = recorded_input
    rk4 = {"integrator": "rk4", "substeps": 10}
    with FmuInstance(plant_fmus[2], "cs2", rk4) as cs2, Fmu3Instance(plant_fmus[3], "cs3", rk4) as cs3, \
            ModelExchangePlant(plant_fmus[3], "me_rk4", solver="rk4", substeps=10) as me, \
            ModelExchangePlant(plant_fmus[3], "me_cvode", solver="cvode", rtol=1e-10) as cv:
        out = _open_loop([cs2, cs3, me, cv], t, u)
    ref = _reference(t, u)
    ref_d = np.array([f_k(x) for x in ref])
    for name in ("cs3", "me_rk4"):
        np.testing.assert_allclose(out[name], out["cs2"], rtol=0, atol=TOL_RK4_PATHS, err_msg=name)
    np.testing.assert_allclose(out["cs2"][:, :2], ref, rtol=0, atol=TOL_RK4_VS_REF)
    np.testing.assert_allclose(out["cs2"][:, 2:], ref_d, rtol=0, atol=TOL_RK4_VS_REF)
    np.testing.assert_allclose(out["me_cvode"][:, :2], ref, rtol=0, atol=TOL_CVODE_VS_REF)
    np.testing.assert_allclose(out["me_cvode"][:, 2:], ref_d, rtol=0, atol=TOL_CVODE_VS_REF)
    assert np.abs(ref).max() > 0.5  # the input moved the state: the comparison is not trivial


def test_euler_is_one_explicit_step_in_both_versions(plant_fmus, recorded_input):
    t, u = recorded_input
    t, u = t[:50], u[:50]
    par = {"integrator": "euler", "x0[1]": 0.3, "x0[2]": -0.2}
    with FmuInstance(plant_fmus[2], "e2", par) as e2, Fmu3Instance(plant_fmus[3], "e3", par) as e3:
        out = _open_loop([e2, e3], t, u)
    x = np.array([0.3, -0.2])
    for k in range(len(t)):
        x = x + STEP * (f_k(x) + u[k])
    np.testing.assert_allclose(out["e2"][-1, :2], x, rtol=0, atol=1e-15)
    np.testing.assert_allclose(out["e3"], out["e2"], rtol=0, atol=1e-15)


_FACTORIES = {
    "fmi2-cs": lambda fmus, name, par: FmuInstance(fmus[2], name, par),
    "fmi3-cs": lambda fmus, name, par: Fmu3Instance(fmus[3], name, par),
    "fmi3-me": lambda fmus, name, par: ModelExchangePlant(fmus[3], name, par),
}


@pytest.mark.parametrize("kind", list(_FACTORIES))
@pytest.mark.parametrize("par, text", [
    ({"substeps": 0}, "invalid parameter 'substeps': got 0, expected an integer >= 1"),
    ({"integrator": "adams"}, "invalid parameter 'integrator': got 'adams', expected one of euler, rk4"),
    ({"x0[2]": float("inf")}, "invalid parameter 'x0[2]': got inf, expected a finite number"),
])
def test_invalid_parameter_fails_initialization(plant_fmus, kind, par, text):
    with pytest.raises(FmuCallError) as info:
        _FACTORIES[kind](plant_fmus, "bad", par)
    assert info.value.function.endswith("ExitInitializationMode")
    assert any(text in line for line in info.value.log), info.value.log


@pytest.mark.parametrize("kind", list(_FACTORIES))
def test_nan_input_is_an_error_naming_the_input(plant_fmus, kind):
    with _FACTORIES[kind](plant_fmus, "p", {"integrator": "rk4"}) as p:
        inp = p.real_port(["u[1]", "u[2]"])
        out = p.real_port(["x[1]", "x[2]"])
        inp.values[:] = [0.5, -0.5]
        inp.set()
        p.do_step(0.0, 0.1)
        before = out.get().copy()
        inp.values[:] = [0.0, np.nan]
        inp.set()
        with pytest.raises(FmuCallError) as info:
            p.do_step(0.1, 0.1)
        assert any("input 'u[2]' is nan at t = 0.1: expected a finite number" in line for line in info.value.log), \
            info.value.log
        if kind != "fmi3-me":  # a CS FMU keeps its outputs; the ME harness stops mid-integration
            np.testing.assert_array_equal(out.get(), before)
    assert info.value.status in ("discard", "non-finite derivatives")


def test_model_exchange_plant_rejects_bad_arguments(plant_fmus):
    with pytest.raises(ValueError, match="solver: got 'euler', expected one of rk4, cvode"):
        ModelExchangePlant(plant_fmus[3], "me", solver="euler")
    with pytest.raises(ValueError, match="substeps: got 0, expected an integer >= 1"):
        ModelExchangePlant(plant_fmus[3], "me", substeps=0)
    with pytest.raises(ValueError, match="expected an FMI 3 model-exchange FMU"):
        ModelExchangePlant(plant_fmus[2], "me")


def _closed_loop(fmus, plant, stop_time=1.0, step=1e-3):
    """Tracker -> controller (dnn-rise) -> plant, as rise_cbf.harness.runs.scenario_run.coupled_system wires
    the paper scenario."""
    tracker = FmuInstance(fmus["tracker"], "tracker", stop_time=stop_time)
    controller = FmuInstance(fmus["controller"], "controller", dict(PAPER_PRESETS["dnn-rise"].controller_parameters),
                             stop_time=stop_time)
    try:
        states = ("x[1]", "x[2]")
        components = [
            Component(tracker, ("u_nom[1]", "u_nom[2]", "xd[1]", "xd[2]")),
            Component(controller, CONTROLLER_REALS, CONTROLLER_INTEGERS),
            Component(plant, states + ("d_true[1]", "d_true[2]"), integrating=True),
        ]
        connections = [Connection("plant", v, "tracker", v) for v in states]
        connections += [Connection("plant", v, "controller", v) for v in states]
        connections += [Connection("tracker", f"u_nom[{i}]", "controller", f"u_nom[{i}]") for i in (1, 2)]
        connections += [Connection("controller", f"u[{i}]", "plant", f"u[{i}]") for i in (1, 2)]
        return CoSimulation(components, connections).run(stop_time, step)
    finally:
        tracker.close()
        controller.close()
        plant.close()


def test_closed_loop_with_model_exchange_plant_matches_fmi2_plant(fmus, plant_fmus):
    rec2 = _closed_loop(fmus, FmuInstance(plant_fmus[2], "plant", {"integrator": "rk4", "substeps": 4}))
    rec3 = _closed_loop(fmus, ModelExchangePlant(plant_fmus[3], "plant", solver="rk4", substeps=4))
    rec_cv = _closed_loop(fmus, ModelExchangePlant(plant_fmus[3], "plant", solver="cvode", rtol=1e-10))
    for rec in (rec2, rec3, rec_cv):
        assert rec.completed, rec.error
        assert len(rec.t) == 1000
    for name in ("plant.x", "controller.u", "plant.d_true"):
        np.testing.assert_allclose(rec3.columns_like(name, 2), rec2.columns_like(name, 2), rtol=0,
                                   atol=TOL_CLOSED_LOOP, err_msg=name)
        np.testing.assert_allclose(rec_cv.columns_like(name, 2), rec2.columns_like(name, 2), rtol=0,
                                   atol=TOL_CLOSED_LOOP_CVODE, err_msg=name)
    assert np.abs(rec2.columns_like("plant.x", 2)).max() > 0.05  # the spiral moved the state
