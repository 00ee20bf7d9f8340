"""The native (C) controller FMU against the Python one (issue 14, first stages).

Both are built from ``scenarios/descriptions/paper.py`` and driven step by step through fmpy,
each in its own closed loop with the paper's Euler plant (same nominal law, same start).
Before the first active QP the outputs agree to 1e-12 (the C repeats the Python
filter's operations); afterwards to 1e-9 (OSQP at eps 1e-10 against the C's exact
dual active-set solution). Negative controls show the comparison can fail.
"""
from __future__ import annotations

import math
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmpy import read_model_description
from fmpy.validation import validate_fmu

from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION
from rise_cbf.harness.build.native_controller import build_native_controller
from rise_cbf.harness.build.controller import build_controller_fmu
from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance
from rise_cbf.harness.fmi.errors import FmuCallError
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.plants.models.paper_example import euler_step, nominal_tracker

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "fmu_src"))
from rise_cbf.native_controller.generate import TraceError, trace_system  # noqa: E402

H = 1e-4
STEPS = 2000
INPUTS = ["x[1]", "x[2]", "u_nom[1]", "u_nom[2]"]
BEFORE_TOL = 1e-12
AFTER_TOL = 1e-9


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return {"python": build_controller_fmu(PAPER_DESCRIPTION, tmp_path_factory.mktemp("fmus"), validate=False),
            "native": build_native_controller(PAPER_DESCRIPTION, tmp_path_factory.mktemp("fmus"))}


@pytest.fixture(scope="module")
def fmus3(tmp_path_factory):
    return {"python": build_controller_fmu(PAPER_DESCRIPTION, tmp_path_factory.mktemp("fmus"), validate=False, fmi_version=3),
            "native": build_native_controller(PAPER_DESCRIPTION, tmp_path_factory.mktemp("fmus"), fmi_version=3)}


@pytest.fixture(scope="module")
def outputs(fmus):
    md = read_model_description(str(fmus["python"]), validate=False)
    reals = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    ints = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Integer"]
    return reals, ints


def tracker(t, x):
    return nominal_tracker(t, x)


def push(t, x):
    """The paper's tracker plus a push out of the square that ramps up from t = 0.05 s."""
    ramp = min(1.0, max(0.0, (t - 0.05) / 0.05))
    return nominal_tracker(t, x) + ramp * np.array([12.0, -9.0])


def run_loop(c, outputs, nominal, steps=STEPS, x0=(0.0, 0.0), k0=0):
    """Closed loop of one controller instance with the paper's Euler plant: rows of (reals, ints)."""
    reals, ints = outputs
    inp, out, iout = c.real_port(INPUTS), c.real_port(reals), c.integer_port(ints)
    x = np.array(x0, dtype=float)
    rows = []
    for k in range(k0, k0 + steps):
        t = k * H
        inp.values[:] = [*x, *nominal(t, x)]
        inp.set(t)
        c.do_step(t, H)
        row = np.r_[out.get(), iout.get()]
        rows.append(row)
        x = euler_step(x, row[:2], H)
    return np.array(rows), x


def compare(fmus, outputs, nominal, params=None, native_params=None, steps=STEPS, cls=FmuInstance):
    """(first active step, max deviation before, max deviation after, integers equal)."""
    with cls(fmus["python"], "py", params) as c:
        rp, _ = run_loop(c, outputs, nominal, steps)
    with cls(fmus["native"], "nat", native_params if native_params is not None else params) as c:
        rn, _ = run_loop(c, outputs, nominal, steps)
    reals, ints = outputs
    nr = len(reals)
    active = np.nonzero(rp[:, nr + ints.index("n_active")] > 0)[0]
    first = int(active[0]) if len(active) else steps
    dev = np.abs(rp[:, :nr] - rn[:, :nr])
    before = float(dev[:first].max()) if first else 0.0
    after = float(dev[first:].max()) if first < steps else 0.0
    return first, before, after, bool(np.array_equal(rp[:, nr:], rn[:, nr:]))


def test_native_fmu_validates_and_carries_no_python(fmus):
    assert validate_fmu(str(fmus["native"])) == []
    with zipfile.ZipFile(fmus["native"]) as z:
        names = z.namelist()
        md_text = z.read("modelDescription.xml").decode()
    assert not [n for n in names if n.endswith((".py", ".pyc"))], names
    assert "binaries/linux64/RiseCbfController.so" in names
    assert 'needsExecutionTool="false"' in md_text and "RuntimeRequirements" not in md_text


def test_native_model_description_has_the_python_variables(fmus):
    py = read_model_description(str(fmus["python"]), validate=False)
    nat = read_model_description(str(fmus["native"]), validate=False)
    key = lambda v: (v.name, v.type, v.causality, v.variability, str(v.start), v.description)  # noqa: E731
    assert [key(v) for v in nat.modelVariables] == [key(v) for v in py.modelVariables]
    assert nat.coSimulation.modelIdentifier == py.coSimulation.modelIdentifier
    assert nat.guid != py.guid


def test_paper_tracker_loop_matches_python_to_rounding(fmus, outputs):
    first, before, after, ints_equal = compare(fmus, outputs, tracker)
    assert first == STEPS  # the tracker stays well inside the square over 0.2 s: no active QP
    assert before <= BEFORE_TOL, before
    assert ints_equal


def test_pushed_loop_matches_python_before_and_after_the_qp_activates(fmus, outputs):
    first, before, after, ints_equal = compare(fmus, outputs, push)
    assert 100 < first < STEPS - 100, first
    assert before <= BEFORE_TOL, before
    assert after <= AFTER_TOL, after
    assert ints_equal


@pytest.mark.parametrize("params", [
    {"mode": "robust"}, {"mode": "model"}, {"bound_form": "theorem"}, {"observer_integrator": "matched"},
    {"input_delay": 1}, {"secondary_model": False}, {"c": 0.8, "beta": 3.0, "d_ub_floor": 0.05},
    {"monitor_floor": 0.0, "monitor_hold": 0.01}, {"bound_form": "sampled"},
    {"bound_form": "sampled", "noise_bound": 1e-4, "barrier_curvature": 0.5, "sampled_window": 5},
    {"bound_form": "sampled", "input_delay": 1, "sampled_window": 3, "noise_bound": 1e-5},
], ids=lambda p: ",".join(f"{k}={v}" for k, v in p.items()))
def test_other_settings_match_python(fmus, outputs, params):
    first, before, after, ints_equal = compare(fmus, outputs, push, params, steps=1500)
    # the sampled bound's one-step prediction divides the response to u by h: OSQP's ~1e-10
    # error on u shows at ~1e-9 (see the next test)
    predicted = params.get("bound_form") == "sampled" and params.get("input_delay") == 1
    assert before <= BEFORE_TOL, (first, before)
    assert after <= (3 * AFTER_TOL if predicted else AFTER_TOL), (first, after)
    assert ints_equal


def test_sampled_bound_with_input_delay_matches_python(fmus, outputs):
    """The one-step prediction divides the plant's response to u by h (the measured increment):
    OSQP's ~1e-10 error on u shows at ~1e-9 here, so the tolerance is 3e-9."""
    first, before, after, ints_equal = compare(fmus, outputs, push, {"bound_form": "sampled", "input_delay": 1},
                                               steps=1500)
    assert before <= BEFORE_TOL and after <= 3 * AFTER_TOL, (first, before, after)
    assert ints_equal


@pytest.mark.parametrize("name", ["robot", "acc", "linear", "pendulum", "timevarying"])
def test_other_descriptions_match_python_on_the_same_inputs(tmp_path, name):
    """Built-in nominal laws (min/max/np.clip saturations), input boxes, g(x), a moving barrier,
    infeasible steps (linear): both FMUs read the same state sequence (x(t) sweeping the sample box),
    so only the filters differ. OSQP's relaxed QP runs at eps 1e-9 (linear's infeasible steps): 1e-8."""
    from rise_cbf.rise_cbf_filter.system import load_description

    desc = Path(PAPER_DESCRIPTION).parent / f"{name}.py"
    system = load_description(desc)
    paths = {"python": build_controller_fmu(desc, tmp_path, validate=False),
             "native": build_native_controller(desc, tmp_path)}
    md = read_model_description(str(paths["python"]), validate=False)
    reals = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    ints = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Integer"]
    ins = [v.name for v in md.modelVariables if v.causality == "input"]
    centre = (system.sample_lower + system.sample_upper) / 2
    half = (system.sample_upper - system.sample_lower) / 2
    rows = {}
    for which, path in paths.items():
        with FmuInstance(path, which) as c:
            inp, out, iout = c.real_port(ins), c.real_port(reals), c.integer_port(ints)
            got = []
            for k in range(1000):
                t = k * 1e-3
                x = centre + 0.9 * half * np.sin(1.3 * t + np.arange(system.n))
                inp.values[:] = [*x, *[0.5 * math.cos(t + j) for j in range(len(ins) - system.n)]]
                inp.set(t)
                c.do_step(t, 1e-3)
                got.append(np.r_[out.get(), iout.get()])
            rows[which] = np.array(got)
    nr = len(reals)
    assert np.max(np.abs(rows["python"][:, :nr] - rows["native"][:, :nr])) <= 1e-8
    assert np.array_equal(rows["python"][:, nr:], rows["native"][:, nr:])
    assert np.any(rows["python"][:, nr + ints.index("n_active")] > 0)  # the QP was active


def test_negative_control_a_changed_gain_fails_the_comparison(fmus, outputs):
    first, before, after, _ = compare(fmus, outputs, push, native_params={"alpha": 8.001})
    assert max(before, after) > AFTER_TOL
    first, before, after, _ = compare(fmus, outputs, push, native_params={"k_b": 10.5})
    assert after > AFTER_TOL


def test_two_instances_in_one_process_are_independent(fmus, outputs):
    alone = {}
    for beta in (1.5, 6.0):
        with FmuInstance(fmus["native"], f"alone{beta}", {"beta": beta}) as c:
            alone[beta], _ = run_loop(c, outputs, push, 600)
    with FmuInstance(fmus["native"], "a", {"beta": 1.5}) as a, FmuInstance(fmus["native"], "b", {"beta": 6.0}) as b:
        rows = {1.5: [], 6.0: []}
        x = {1.5: np.zeros(2), 6.0: np.zeros(2)}
        ports = {beta: (c.real_port(INPUTS), c.real_port(outputs[0]), c.integer_port(outputs[1]), c)
                 for beta, c in ((1.5, a), (6.0, b))}
        for k in range(600):  # interleaved
            t = k * H
            for beta, (inp, out, iout, c) in ports.items():
                inp.values[:] = [*x[beta], *push(t, x[beta])]
                inp.set(t)
                c.do_step(t, H)
                row = np.r_[out.get(), iout.get()]
                rows[beta].append(row)
                x[beta] = euler_step(x[beta], row[:2], H)
    for beta in rows:
        assert np.array_equal(np.array(rows[beta]), alone[beta])
    assert not np.array_equal(alone[1.5], alone[6.0])  # negative control: beta matters


def test_fmu_state_get_set_and_serialization_round_trip(fmus, outputs):
    with FmuInstance(fmus["native"], "s") as c:
        _, x_mid = run_loop(c, outputs, push, 700)
        state = c.fmu.getFMUstate()
        data = c.fmu.serializeFMUstate(state)
        reference, _ = run_loop(c, outputs, push, 500, x0=x_mid, k0=700)
        c.fmu.setFMUstate(state)
        again, _ = run_loop(c, outputs, push, 500, x0=x_mid, k0=700)
        c.fmu.freeFMUstate(state)
    assert np.array_equal(again, reference)
    with FmuInstance(fmus["native"], "fresh") as c:
        restored = c.fmu.deSerializeFMUstate(data)
        c.fmu.setFMUstate(restored)
        fresh, _ = run_loop(c, outputs, push, 500, x0=x_mid, k0=700)
        c.fmu.freeFMUstate(restored)
    assert np.array_equal(fresh, reference)
    # negative control: the same steps from another observer state differ
    with FmuInstance(fmus["native"], "cold") as c:
        cold, _ = run_loop(c, outputs, push, 500, x0=x_mid, k0=0)
    assert not np.array_equal(cold, reference)


@pytest.mark.parametrize("which", ["python", "native"])
def test_bad_beta_is_refused_at_initialization_naming_it(fmus, which):
    """As the Python FMU (fmi_guard): ExitInitializationMode logs the error and returns OK (libcosim
    aborts on a failed initialization); every doStep is then refused (discard), naming the cause."""
    with pytest.raises(FmuCallError) as info:
        FmuInstance(fmus[which], "bad", {"beta": -1.0})
    assert info.value.function == "fmi2ExitInitializationMode"
    assert info.value.status == "ok, but the FMU logged an error"
    assert "[error] invalid parameter 'beta': got -1.0, expected beta >= 0" in info.value.log, info.value.log
    from fmpy import extract
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmus[which]), validate=False)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmus[which])),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="raw")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([next(v.valueReference for v in md.modelVariables if v.name == "beta")], [-1.0])
    fmu.exitInitializationMode()  # fmi2OK
    for _ in range(2):
        assert fmu.dll.fmi2DoStep(fmu.component, 0.0, H, 1) == 2  # fmi2Discard, the host survives
    fmu.reset()  # a reset instance with the default beta steps again
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    assert fmu.dll.fmi2DoStep(fmu.component, 0.0, H, 1) == 0
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.parametrize("which", ["python", "native"])
def test_bad_beta_after_initialization_is_refused_and_the_next_step_fails_once(fmus, outputs, which):
    with FmuInstance(fmus[which], "c") as c:
        run_loop(c, outputs, tracker, 5)
        c.fmu.setReal([c.variable("beta").valueReference], [-1.0])  # fmi2OK: the refusal is logged
        assert any("parameter 'beta': got -1.0, expected beta >= 0: set refused, value 1.5 kept" in line
                   for line in c.log.lines), list(c.log.lines)
        assert c.get_value("fault") == 3 and c.get_value("beta") == 1.5
        inp = c.real_port(INPUTS)
        inp.values[:] = [0.0, 0.0, 0.0, 0.0]
        inp.set()
        with pytest.raises(FmuCallError) as info:
            c.do_step(5 * H, H)
        assert info.value.status == "discard"
        c.do_step(5 * H, H)  # retried: taken
        assert c.get_value("fault") == 0
        c.fmu.setReal([c.variable("alpha").valueReference], [9.0])  # fixed: refused
        assert any("parameter 'alpha' is fixed" in line for line in c.log.lines)
        assert c.get_value("alpha") == 8.0


def test_nan_input_is_refused_naming_it_and_the_step_can_be_retried(fmus):
    with FmuInstance(fmus["native"], "c") as c:
        inp = c.real_port(INPUTS)
        inp.values[:] = [0.0, math.nan, 0.0, 0.0]
        inp.set()
        with pytest.raises(FmuCallError):
            c.do_step(0.0, H)
        assert any("input 'x[2]' is nan at t = 0" in line for line in c.log.lines), list(c.log.lines)
        assert c.get_value("fault") == 1
        inp.values[:] = [0.0, 0.0, 0.0, 0.0]
        inp.set()
        c.do_step(0.0, H)
        assert c.get_value("fault") == 0


def test_untraceable_description_names_the_callback(tmp_path):
    from rise_cbf.rise_cbf_filter.system import load_description

    path = tmp_path / "branchy.py"
    path.write_text(textwrap.dedent('''
        import numpy as np
        from rise_cbf.rise_cbf_filter.config import FilterConfig
        from rise_cbf.rise_cbf_filter.system import SystemDescription

        def describe(resources):
            def barrier(t, x, p):
                if x[0] > 0:          # Python control flow on the state: not traceable
                    return np.array([x[0] - 1.0])
                return np.array([-x[0] - 1.0])
            return SystemDescription(name="Branchy", n=1, m=1, barrier=barrier, config=FilterConfig(),
                                     sample_lower=(-1.0,), sample_upper=(1.0,))
    '''))
    with pytest.raises(TraceError, match=r"cannot trace barrier B\(t, x, params\)"):
        trace_system(load_description(path))


# --- FMI 3 -------------------------------------------------------------------------------
def test_fmi3_native_fmu_validates_and_has_the_python_variables(fmus3):
    assert validate_fmu(str(fmus3["native"])) == []
    py = read_model_description(str(fmus3["python"]), validate=False)
    nat = read_model_description(str(fmus3["native"]), validate=False)
    key = lambda v: (v.name, v.type, v.causality, v.variability, str(v.start), v.valueReference)  # noqa: E731
    assert [key(v) for v in nat.modelVariables] == [key(v) for v in py.modelVariables]
    with zipfile.ZipFile(fmus3["native"]) as z:
        assert "binaries/x86_64-linux/RiseCbfController.so" in z.namelist()
        assert not [n for n in z.namelist() if n.endswith(".py")]
        xml = z.read("modelDescription.xml").decode("utf-8")
    with zipfile.ZipFile(fmus3["python"]) as z:
        xml_python = z.read("modelDescription.xml").decode("utf-8")
    # no Python requirement: FMI 3 keeps the Python FMU's under <Annotations><Annotation type=...>
    assert "RuntimeRequirements" in xml_python  # (what the native description must drop)
    assert "RuntimeRequirements" not in xml and 'type="rise-cbf-fmu"' not in xml
    assert "pip install" not in xml and "<Package " not in xml


@pytest.mark.parametrize("nominal, params", [(tracker, None), (push, None), (push, {"bound_form": "sampled"}),
                                             (push, {"mode": "robust"})])
def test_fmi3_loop_matches_the_python_fmi3_fmu(fmus3, outputs, nominal, params):
    first, before, after, ints_equal = compare(fmus3, outputs, nominal, params, cls=Fmu3Instance)
    assert before <= BEFORE_TOL and after <= AFTER_TOL, (first, before, after)
    assert ints_equal


def test_fmi3_state_round_trip_and_refusal(fmus3, outputs):
    with Fmu3Instance(fmus3["native"], "s") as c:
        _, x_mid = run_loop(c, outputs, push, 700)
        state = c.fmu.getFMUState()
        data = c.fmu.serializeFMUState(state)
        reference, _ = run_loop(c, outputs, push, 300, x0=x_mid, k0=700)
        c.fmu.setFMUState(state)
        again, _ = run_loop(c, outputs, push, 300, x0=x_mid, k0=700)
        c.fmu.freeFMUState(state)
    assert np.array_equal(again, reference)
    with Fmu3Instance(fmus3["native"], "fresh") as c:
        restored = c.fmu.deserializeFMUState(data)
        c.fmu.setFMUState(restored)
        fresh, _ = run_loop(c, outputs, push, 300, x0=x_mid, k0=700)
    assert np.array_equal(fresh, reference)
    with pytest.raises(FmuCallError) as info:
        Fmu3Instance(fmus3["native"], "bad", {"beta": -1.0})
    assert any("parameter 'beta': got -1.0, expected beta >= 0" in line for line in info.value.log), info.value.log


def test_infeasible_qp_is_relaxed_as_in_python(fmus):
    """A square of half-width 0.05 with d_bar = 50: the CBF rows contradict each other at every
    step; both FMUs return the slack-relaxed u (qp_status 2) and log the same warning."""
    outs = ["u[1]", "u[2]", "slack", "qp_residual", "d_hat[1]", "x_hat[1]"]
    rows, logs = {}, {}
    for which in ("python", "native"):
        with FmuInstance(fmus[which], which, {"c": 0.05, "d_bar": 50.0}) as c:
            inp, out = c.real_port(INPUTS), c.real_port(outs)
            status = c.integer_port(["qp_status", "n_active", "qp_events"])
            got = []
            for k in range(200):
                inp.values[:] = [0.049 * math.cos(k / 30), -0.049, 100.0 * math.sin(k / 20), -100.0]
                inp.set()
                c.do_step(k * H, H)
                got.append(np.r_[out.get(), status.get()])
            rows[which], logs[which] = np.array(got), list(c.log.lines)
    assert set(rows["python"][:, 6]) == {2.0}
    assert np.max(np.abs(rows["python"] - rows["native"])) <= AFTER_TOL
    first = [logs[w][0].split(", u = ")[0] for w in ("python", "native")]
    assert first[0] == first[1] and "QP infeasible (event 1)" in first[0]


def test_native_fmu_runs_under_libcosim_like_the_python_one(fmus):
    """libcosim (the harness's C++ engine) loads the native FMU; 200 steps with the same start
    values (the QP active, B[2] held at its CBF limit) give the Python FMU's outputs."""
    libcosim = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    got = {}
    for which in ("python", "native"):
        md = read_model_description(str(fmus[which]), validate=False)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        execution = libcosim.CosimExecution.from_step_size(step_size=int(round(H * 1e9)))
        index = execution.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(fmus[which]), instance_name=which))
        observer = CosimObserver.create_last_value()
        execution.add_observer(observer=observer)
        for name, value in (("x[1]", 0.95), ("u_nom[1]", 8.0), ("beta", 2.0)):
            execution.real_initial_value(index, vr[name], value)
        assert execution.step(step_count=200)
        reals = observer.last_real_values(index, [vr[n] for n in ("u[1]", "u[2]", "d_hat[1]", "x_hat[1]", "B[2]")])
        ints = observer.last_integer_values(index, [vr["qp_status"], vr["n_active"]])
        got[which] = (np.array(reals), list(ints))
    assert got["native"][1] == got["python"][1] == [1, 1]
    assert np.max(np.abs(got["native"][0] - got["python"][0])) <= AFTER_TOL


def test_dense_qp_solver_against_brute_force(tmp_path):
    """c/qp.c (min ||w - w0||^2 s.t. C w <= d, lb <= w <= ub) against the enumeration of active
    sets, on random problems with parallel, opposite, duplicate, zero and integer rows, and
    simple bounds (some infinite, some equal, some duplicating a row); infeasible ones (checked
    by an LP) must be reported infeasible (1), every solution must match to 1e-9."""
    import ctypes
    import itertools
    import subprocess

    from scipy.optimize import linprog

    from rise_cbf.harness.build.native_controller import c_compiler

    src = Path(__file__).resolve().parent.parent / "fmu_src" / "native_controller" / "c"
    (tmp_path / "model.h").write_text("#define NC_N 1\n#define NC_M 4\n#define NC_R 4\n#define NC_K 2\n"
                                      "#define NC_NVR 1\n#define NC_NREAL_P 0\n")
    lib_path = tmp_path / "libqp.so"
    subprocess.run([c_compiler(), "-O2", "-fPIC", "-shared", "-std=c99", "-ffp-contract=off", f"-I{tmp_path}",
                    f"-I{src}", "-o", str(lib_path), str(src / "qp.c"), "-lm"], check=True)
    lib = ctypes.CDLL(str(lib_path))
    ptr = ctypes.POINTER(ctypes.c_double)
    iptr = ctypes.POINTER(ctypes.c_int)
    lib.nc_qp_solve.argtypes = [ctypes.c_int, ctypes.c_int, ptr, ptr, ptr, ptr, ptr, ptr, ctypes.c_int, iptr, iptr]

    def solve(c, d, w0, lb=None, ub=None, warm=None):
        """(status, w); with ``warm`` (a list of constraint numbers, updated in place) warm-started."""
        c, d, w0 = (np.ascontiguousarray(a, float) for a in (c, d, w0))
        lb, ub = (None if b is None else np.ascontiguousarray(b, float) for b in (lb, ub))
        w = np.zeros(len(w0))
        ws, n_ws = (ctypes.c_int * 64)(*(warm or [])), ctypes.c_int(len(warm or []))
        status = lib.nc_qp_solve(len(w0), len(d), c.ctypes.data_as(ptr), d.ctypes.data_as(ptr),
                                 None if lb is None else lb.ctypes.data_as(ptr),
                                 None if ub is None else ub.ctypes.data_as(ptr),
                                 w0.ctypes.data_as(ptr), w.ctypes.data_as(ptr), 1000,
                                 ws if warm is not None else None, ctypes.byref(n_ws) if warm is not None else None)
        if warm is not None:
            warm[:] = list(ws[:n_ws.value])
        return status, w

    def with_bounds(c, d, lb, ub):  # the bounds as rows, for the LP and the enumeration
        eye = np.eye(c.shape[1])
        rows, rhs = [c], [d]
        for sign, b in ((1.0, ub), (-1.0, lb)):
            if b is not None:
                keep = np.isfinite(b)
                rows.append(sign * eye[keep])
                rhs.append(sign * b[keep])
        return np.vstack(rows), np.concatenate(rhs)

    def brute_force(c, d, w0):
        best = None
        for q in range(c.shape[1] + 1):
            for rows in itertools.combinations(range(c.shape[0]), q):
                n = c[list(rows)].T
                if q and np.linalg.matrix_rank(n) < q:
                    continue
                w = w0.copy()
                if q:
                    lam = np.linalg.solve(n.T @ n, n.T @ w0 - d[list(rows)])
                    if np.any(lam < -1e-9):
                        continue
                    w = w0 - n @ lam
                if np.all(c @ w <= d + 1e-9 * (1 + np.abs(d))):
                    f = float(np.sum((w - w0) ** 2))
                    if best is None or f < best[0] - 1e-12:
                        best = (f, w)
        return best

    rng = np.random.default_rng(1)
    n_infeasible = 0
    for trial in range(1000):
        nv, nc = int(rng.integers(1, 5)), int(rng.integers(1, 11))
        c = rng.normal(size=(nc, nv))
        kind = trial % 5
        if kind == 1 and nc > 1:
            c[1] = c[0] * rng.uniform(0.5, 2.0)
        if kind == 2 and nc > 2:
            c[2] = -c[0]
        if kind == 3:
            c[rng.integers(nc)] = 0.0
        if kind == 4:
            c = np.round(c)
        d = rng.normal(size=nc) * (3.0 if trial % 2 else 0.3)
        if kind == 1 and nc > 1:
            d[1] = d[0] * (c[1] @ c[0]) / (c[0] @ c[0])
        w0 = rng.normal(size=nv) * 3.0
        lb = ub = None
        if trial % 3 == 1:  # simple bounds too: some infinite, some pinned, one duplicating a row
            centre = rng.normal(size=nv)
            lb = centre - rng.uniform(0.0, 2.0, size=nv) * (rng.uniform(size=nv) < 0.8)
            ub = centre + rng.uniform(0.0, 2.0, size=nv)
            lb[rng.uniform(size=nv) < 0.25] = -np.inf
            ub[rng.uniform(size=nv) < 0.25] = np.inf
            if trial % 2 and nc > 0:
                c[0] = 0.0
                c[0, 0] = 1.0
                d[0] = ub[0] if np.isfinite(ub[0]) else 0.5
            if trial % 7 == 0:
                lb = None  # one side missing
        status, w = solve(c, d, w0, lb, ub)
        ca, da = with_bounds(c, d, lb, ub)
        feasible = linprog(np.zeros(nv), A_ub=ca, b_ub=da, bounds=[(None, None)] * nv, method="highs").status == 0
        if not feasible:
            n_infeasible += 1
            assert status == 1, (trial, status)
            continue
        ref = brute_force(ca, da, w0)
        assert status == 0, (trial, status)
        assert ref is not None and np.max(np.abs(w - ref[1])) <= 1e-9 * (1 + np.max(np.abs(ref[1]))), trial
        # warm starts: from the final active set, from a perturbed problem's, from nonsense
        warm = []
        assert solve(c, d, w0, lb, ub, warm)[0] == 0
        for start in (list(warm), [], [7, -3, 999, 0, 0, 1, 2]):
            for w0_k in (w0, w0 + rng.normal(size=nv) * 0.3):
                ws = list(start)
                st_k, w_k = solve(c, d, w0_k, lb, ub, ws)
                ref_k = brute_force(ca, da, w0_k) if w0_k is not w0 else ref
                assert st_k == 0 and np.max(np.abs(w_k - ref_k[1])) <= 1e-9 * (1 + np.max(np.abs(ref_k[1]))), trial
    assert 200 < n_infeasible < 800
    # an empty box is infeasible whatever the rows say
    assert solve(np.zeros((1, 2)), np.ones(1), np.zeros(2), [0.0, 1.0], [1.0, 0.5])[0] == 1


def test_reset_reruns_bit_for_bit(fmus, outputs):
    with FmuInstance(fmus["native"], "r", {"beta": 2.0}) as c:
        first, _ = run_loop(c, outputs, push, 600)
        c.fmu.reset()  # back to the start values: beta = 1.5 again
        c.fmu.setupExperiment(startTime=0.0)
        c.fmu.enterInitializationMode()
        c.fmu.setReal([c.variable("beta").valueReference], [2.0])
        c.fmu.exitInitializationMode()
        second, _ = run_loop(c, outputs, push, 600)
        c.fmu.reset()
        c.fmu.setupExperiment(startTime=0.0)
        c.fmu.enterInitializationMode()
        c.fmu.exitInitializationMode()
        default, _ = run_loop(c, outputs, push, 600)
    assert np.array_equal(first, second)
    assert not np.array_equal(first, default)  # negative control: the reset restored beta = 1.5


@pytest.mark.parametrize("name, value, text", [
    ("c", 0.0, "parameter 'c': got 0.0, expected a number > 0"), ("c", math.inf, "parameter 'c': got inf, expected"),
    ("alpha", 0.5, "parameter 'alpha': got 0.5, expected alpha > 1"), ("k_d", -1.0, "parameter 'k_d': got -1.0"),
    ("mode", "adaptive", "parameter 'mode': got 'adaptive', expected one of 'rise', 'robust', 'model'"),
    ("sampled_window", 0, "parameter 'sampled_window': got 0"), ("input_delay", 2, "parameter 'input_delay': got 2"),
])
def test_invalid_parameters_are_refused_like_python(fmus, name, value, text):
    for which in ("python", "native"):
        with pytest.raises(FmuCallError) as info:
            FmuInstance(fmus[which], "bad", {name: value})
        assert any(text in line for line in info.value.log), (which, info.value.log)


def test_cli_build_backend_native(tmp_path, capsys):
    """``rise-cbf build --backend native``: both FMI versions from the paper's description;
    without --system or --paper-only a clear error."""
    from fmpy import read_model_description

    from rise_cbf.harness.cli import main

    assert main(["build", "--backend", "native", "--paper-only", "--out", str(tmp_path)]) == 0
    built = sorted(p.name for p in tmp_path.glob("*.fmu"))
    assert built == ["RiseCbfController_native.fmu", "RiseCbfController_native_fmi3.fmu"]
    for name in built:
        md = read_model_description(str(tmp_path / name))
        assert md.coSimulation.needsExecutionTool is False or md.coSimulation.needsExecutionTool in (None, "false")
    assert main(["build", "--backend", "native", "--out", str(tmp_path / "x")]) == 2
    assert "got neither --system FILE nor --paper-only" in capsys.readouterr().err


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli), as the native FMUs' state header holds it."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0x82F63B78 & -(crc & 1))
    return crc ^ 0xFFFFFFFF


#: Serialized state header of the native FMUs (fmu_src/fmi_glue/glue_common.c): tag, size, format, CRC-32C, build identity.
STATE_HEADER = 32


@pytest.mark.parametrize("version", [2, 3])
def test_a_changed_byte_of_a_serialized_state_is_refused_and_the_instance_stays_usable(fmus, fmus3, outputs, version):
    """Bytes of the native controller's serialized state after 300 steps set to 0x80 and to
    0xff, one at a time (every header byte, then every 61st byte): each is refused with the
    reason, and the instance then restores the good state and steps on. The full sweep of every
    byte is bench/sweep_state_bytes.py. Negative control: a changed payload byte with its
    checksum recomputed gets past the checksum (the field checks then judge it)."""
    cls, path = (FmuInstance, fmus["native"]) if version == 2 else (Fmu3Instance, fmus3["native"])
    with cls(path, "s") as c:
        _, x_mid = run_loop(c, outputs, push, 300)
        get, serialize = (c.fmu.getFMUstate, c.fmu.serializeFMUstate) if version == 2 else \
            (c.fmu.getFMUState, c.fmu.serializeFMUState)
        deserialize = c.fmu.deSerializeFMUstate if version == 2 else c.fmu.deserializeFMUState
        good = bytes(serialize(get()))
        assert len(good) > 10000
        reference, _ = run_loop(c, outputs, push, 20, x0=x_mid, k0=300)
        positions = list(range(STATE_HEADER)) + list(range(STATE_HEADER, len(good), 61))
        accepted = []
        for i in positions:
            for value in (0x80, 0xFF):
                if good[i] == value:
                    continue
                bad = good[:i] + bytes([value]) + good[i + 1:]
                try:
                    deserialize(bad)
                    accepted.append((i, value))
                except Exception:  # noqa: BLE001 -- fmpy raises FMICallException on fmi2Error / fmi3Error
                    pass
        assert accepted == []
        assert any("checksum (CRC-32C) does not match" in line for line in c.log.lines), list(c.log.lines)[-3:]
        restored = deserialize(good)
        (c.fmu.setFMUstate if version == 2 else c.fmu.setFMUState)(restored)
        again, _ = run_loop(c, outputs, push, 20, x0=x_mid, k0=300)
        assert np.array_equal(again, reference)
        # negative control: re-sealed with a matching checksum, a changed byte of a double passes it
        i = STATE_HEADER + 8 * 40 + 7
        resealed = bytearray(good[:i] + bytes([good[i] ^ 0x01]) + good[i + 1:])
        resealed[20:24] = crc32c(bytes(resealed[STATE_HEADER:])).to_bytes(4, "little")
        c.log.lines.clear()
        try:
            deserialize(bytes(resealed))
        except Exception:  # noqa: BLE001
            pass
        assert not any("checksum" in line for line in c.log.lines), list(c.log.lines)
