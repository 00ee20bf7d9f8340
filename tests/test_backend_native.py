"""``--backend native`` on paper / run / matrix / sweep, and the C stepping loop wired into
the fmpy engine (issue 14).

The native backend changes which FMUs are built (rise_cbf.harness.runs.scenario_run.build_scenario_fmus),
nothing else; an all-native FMI 2 Gauss-Seidel run is stepped in C
(rise_cbf.harness.engines.fmpy_engine.run_master), bit for bit the Python loop's record.
"""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from rise_cbf.harness.build.native_controller import NativeBuildError, c_compiler
from rise_cbf.harness.cli import main
from rise_cbf.harness.runs.scenario_run import (NATIVE, PYTHON, RunOptions, backend_plan, build_scenario_fmus,
                                       check_backend, plan_text)
from rise_cbf.scenarios.library import SCENARIOS

HAVE_TOOLS = (shutil.which("gcc") or shutil.which("cc")) is not None
try:
    import casadi  # noqa: F401
except ImportError:
    HAVE_TOOLS = False
needs_tools = pytest.mark.skipif(not HAVE_TOOLS, reason="the native backend needs gcc and casadi")

#: Verdicts that must be equal between the backends (summary.json keys).
VERDICTS = ("completed", "safe", "identified", "gain_condition_met", "qp_failures", "envelope_holds",
            "xtilde_bound_met", "monitor_trips", "steps")


def _summaries(out: Path, name: str = "summary.json") -> dict:
    return {s["label"]: s for s in json.loads((out / name).read_text())}


# -- refusals and the missing compiler (fast) ----------------------------------------------------

def test_unknown_backend_is_refused():
    with pytest.raises(ValueError, match=r"backend: got 'rust', expected one of python, native"):
        RunOptions(backend="rust")
    with pytest.raises(ValueError, match=r"backend: got 'rust', expected one of python, native"):
        check_backend("rust")
    from rise_cbf.harness.sweep.spec import SpecError, build_spec

    with pytest.raises(SpecError, match=r"backend: got 'rust', expected one of python, native"):
        build_spec(None, [], scenarios="robot", backend="rust")
    assert build_spec(None, [], scenarios="robot", backend="native").points()[0]["backend"] == "native"
    assert "backend" not in build_spec(None, [], scenarios="robot").points()[0]


@pytest.mark.parametrize("command", ["paper", "run", "matrix"])
def test_cli_refuses_an_unknown_backend(command, capsys):
    argv = {"paper": ["paper"], "run": ["run", "robot"], "matrix": ["matrix"]}[command]
    with pytest.raises(SystemExit) as exc:
        main(argv + ["--backend", "rust"])
    assert exc.value.code == 2
    assert "invalid choice: 'rust'" in capsys.readouterr().err


def test_missing_compiler_named_with_what_to_install(monkeypatch):
    monkeypatch.setenv("CC", "no-such-cc-rise-cbf")
    with pytest.raises(NativeBuildError, match=r"got CC='no-such-cc-rise-cbf', which is not found.*install a C "
                                               r"compiler \(apt-get install gcc\) or use --backend python"):
        c_compiler()
    monkeypatch.delenv("CC")
    monkeypatch.setattr(shutil, "which", lambda name, *a, **kw: None)
    with pytest.raises(NativeBuildError, match=r"^gcc not found .*install a C compiler \(apt-get install gcc\) or use "
                                               r"--backend python"):
        c_compiler()
    with pytest.raises(NativeBuildError, match="gcc not found"):
        check_backend("native")
    check_backend("python")  # needs nothing


def test_missing_casadi_named_with_what_to_install(monkeypatch):
    import sys

    if not (shutil.which("gcc") or shutil.which("cc")):
        pytest.skip("the compiler is checked first")
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setitem(sys.modules, "casadi", None)  # import casadi raises ImportError
    with pytest.raises(NativeBuildError, match=r"casadi not found: .*pip install '\.\[native\]'.* or use --backend "
                                               r"python"):
        check_backend("native")


def test_missing_compiler_on_every_path(monkeypatch, tmp_path):
    """build_native_controller / build_native_plant / build_scenario_fmus / the C loop: the same message."""
    import rise_cbf.harness.engines.c_loop as c_loop
    from rise_cbf.harness.build.native_controller import build_native_controller
    from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker
    from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION

    monkeypatch.setenv("CC", "no-such-cc-rise-cbf")
    hint = r"install a C compiler \(apt-get install gcc\) or use --backend python"
    for build in (lambda: build_native_controller(PAPER_DESCRIPTION, tmp_path / "c"),
                  lambda: build_native_plant(SCENARIOS["paper"].plant_ref, tmp_path / "p"),
                  lambda: build_native_tracker(tmp_path / "t"),
                  lambda: build_scenario_fmus(SCENARIOS["robot"], tmp_path / "s", 2, backend="native")):
        with pytest.raises(NativeBuildError, match=hint):
            build()
    assert not any(tmp_path.rglob("*.fmu"))  # refused before anything was built
    # the C loop compiles its own library on first use: without a compiler the engine says why
    monkeypatch.setattr(c_loop, "_LIB", None)
    monkeypatch.setattr(c_loop.tempfile, "gettempdir", lambda: str(tmp_path))
    assert "install a C compiler (apt-get install gcc)" in c_loop.library_problem()


@pytest.mark.parametrize("argv", [
    ["paper", "--stop-time", "0.01"],
    ["run", "robot", "--stop-time", "0.1"],
    ["matrix", "--scenarios", "robot", "--modes", "rise", "--variants", "fmi2-cs"],
    ["sweep", "--scenarios", "robot", "--vary", "beta=0,1", "--stop-time", "0.1"],
])
def test_cli_without_a_compiler_refuses_before_building(argv, monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("CC", "no-such-cc-rise-cbf")
    out = tmp_path / "out"
    rc = main(argv + ["--backend", "native", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert f"rise-cbf {argv[0]}: " in err and "CC='no-such-cc-rise-cbf'" in err
    assert "install a C compiler (apt-get install gcc) or use --backend python" in err
    assert not out.exists() or not any(out.rglob("*.fmu"))  # nothing was built


def test_backend_plan_says_what_is_native():
    paper, robot = SCENARIOS["paper"], SCENARIOS["robot"]
    native2 = RunOptions(backend="native")
    assert backend_plan(paper, native2) == {"controller": NATIVE, "plant": NATIVE, "tracker": NATIVE}
    assert "stepping loop in C" in plan_text(backend_plan(paper, native2), native2)
    native3 = RunOptions(backend="native", fmi=3, interface="me")
    assert backend_plan(robot, native3) == {"controller": NATIVE, "plant": PYTHON}  # model exchange: the Python plant
    assert "stepping loop in Python (a Python component)" in plan_text(backend_plan(robot, native3), native3)
    jacobi = RunOptions(backend="native", coupling="jacobi")
    assert "stepping loop in Python (Jacobi coupling)" in plan_text(backend_plan(robot, jacobi), jacobi)
    noisy = RunOptions(backend="native", sensor_noise=1e-3)
    assert "stepping loop in Python (sensor noise)" in plan_text(backend_plan(robot, noisy), noisy)
    assert backend_plan(robot, RunOptions()) == {"controller": PYTHON, "plant": PYTHON}
    own = SimpleNamespace(description=robot.description, plant_fmu="mine.fmu", nominal_fmu=None)
    assert backend_plan(own, native2) == {"controller": NATIVE, "plant": "yours"}  # used as given


def test_stepping_loop_choice_is_checked():
    from rise_cbf.harness.engines.fmpy_engine import _stepping_loop

    assert _stepping_loop(None) in ("auto", "python", "c")
    with pytest.raises(ValueError, match=r"stepping loop: got 'fortran'.*expected one of auto, python, c"):
        _stepping_loop("fortran")


# -- the C loop wired into the engine ------------------------------------------------------------

@pytest.fixture(scope="module")
def native_paper(tmp_path_factory):
    if not HAVE_TOOLS:
        pytest.skip("the native backend needs gcc and casadi")
    return build_scenario_fmus(SCENARIOS["paper"], tmp_path_factory.mktemp("native_paper"), 2, backend="native")


def _paper_system(fmus, tmp_path, stop=2.0, **controller):
    from rise_cbf.harness.runs.scenario_run import coupled_system
    from rise_cbf.harness.ssp.reader import read_ssp
    from rise_cbf.harness.ssp.writer import write_ssp

    options = RunOptions(preset="rise", stop_time=stop, step=1e-4, controller_parameters=controller or None)
    spec = coupled_system(SCENARIOS["paper"], fmus, options)
    path = write_ssp(spec, tmp_path / f"paper-{len(list(tmp_path.iterdir()))}.ssp")
    return read_ssp(path)


@needs_tools
def test_c_loop_record_is_bit_identical_to_the_python_loop(native_paper, tmp_path):
    """2 s of the paper's 'rise' case on the native FMUs: the whole record, bit for bit."""
    from rise_cbf.harness.engines.fmpy_engine import run_fmpy

    system = _paper_system(native_paper, tmp_path)
    rec_py = run_fmpy(system, stepping_loop="python")
    rec_c = run_fmpy(system, stepping_loop="c")
    rec_auto = run_fmpy(system)
    assert (rec_py.stepping_loop, rec_c.stepping_loop, rec_auto.stepping_loop) == ("python", "c", "c")
    assert rec_py.completed and rec_c.completed and len(rec_c.t) == 20000
    assert rec_c.columns == rec_py.columns
    assert np.array_equal(rec_c.t, rec_py.t)
    assert np.array_equal(rec_c.data, rec_py.data)
    assert np.array_equal(rec_auto.data, rec_py.data)
    # negative control: the comparison sees a changed gain (beta 2 instead of the preset's)
    changed = run_fmpy(_paper_system(native_paper, tmp_path, beta=2.0), stepping_loop="c")
    assert changed.data.shape == rec_c.data.shape and not np.array_equal(changed.data, rec_c.data)


@needs_tools
def test_engine_keeps_the_python_loop_when_the_c_loop_cannot_run(native_paper, tmp_path, monkeypatch):
    from rise_cbf.harness.engines.fmpy_engine import STEPPING_LOOP_ENV, run_fmpy
    from rise_cbf.harness.engines.master import SensorNoise

    system = _paper_system(native_paper, tmp_path, stop=0.05)
    rec = run_fmpy(system, coupling="jacobi")
    assert rec.stepping_loop == "python" and "Jacobi" in rec.stepping_loop_reason
    rec = run_fmpy(system, noise=SensorNoise(1e-3, 1, "plant"))
    assert rec.stepping_loop == "python" and rec.stepping_loop_reason == "sensor noise"
    with pytest.raises(ValueError, match=r"stepping loop 'c': got a system the C loop cannot run \(sensor noise\)"):
        run_fmpy(system, noise=SensorNoise(1e-3, 1, "plant"), stepping_loop="c")
    monkeypatch.setenv(STEPPING_LOOP_ENV, "python")
    rec = run_fmpy(system)
    assert rec.stepping_loop == "python" and rec.stepping_loop_reason == "the Python loop was asked for"


def test_python_fmus_are_not_stepped_in_c():
    from rise_cbf.harness.engines.fmpy_engine import c_loop_problem, python_backed

    py = SimpleNamespace(name="plant", _unzipdir=None, description=SimpleNamespace(generationTool="PythonFMU 0.7.0"))
    assert python_backed(py)
    assert not python_backed(SimpleNamespace(name="c", _unzipdir=None,
                                             description=SimpleNamespace(generationTool="rise-cbf native plant")))
    master = SimpleNamespace(components=[SimpleNamespace(instance=py)], coupling="gauss-seidel", noise=None)
    assert c_loop_problem(master) == "component 'plant' is a Python FMU (pythonfmu)"


# -- the commands --------------------------------------------------------------------------------

@needs_tools
def test_run_robot_native(tmp_path, capsys):
    """run robot --backend native: C controller and plant, stepped in C; the verdicts of Python's."""
    out = tmp_path / "native"
    assert main(["run", "robot", "--backend", "native", "--stop-time", "2", "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "backend native: controller native (C), plant native (C); stepping loop in C" in text
    (s,) = _summaries(out).values()
    assert s["backend"] == "native" and s["stepping_loop"] == "c" and "stepping_loop_reason" not in s
    assert s["components"] == {"controller": NATIVE, "plant": NATIVE}
    assert s["completed"] and s["safe"] and s["identified"] and s["dtilde_floor"] < 0.05


@needs_tools
def test_run_robot_native_beta_zero_is_flagged(tmp_path):
    """Negative control: beta = 0 misses the envelope (EXPECTED_FLAGS 'beta-zero'), natively too."""
    out0 = tmp_path / "beta0"
    assert main(["run", "robot", "--backend", "native", "--stop-time", "2", "--set", "beta=0", "--out", str(out0),
                 "--no-progress"]) == 0
    (s0,) = _summaries(out0).values()
    assert s0["stepping_loop"] == "c" and s0["identified"] is False and s0["dtilde_floor"] > 0.05


@pytest.mark.slow
@needs_tools
def test_run_robot_native_gives_the_python_verdicts(tmp_path):
    runs = {}
    for backend in ("python", "native"):
        out = tmp_path / backend
        assert main(["run", "robot", "--backend", backend, "--stop-time", "2", "--out", str(out),
                     "--no-progress"]) == 0
        (runs[backend],) = _summaries(out).values()
    py, nat = runs["python"], runs["native"]
    assert py["stepping_loop"] == "python" and py["components"] == {"controller": PYTHON, "plant": PYTHON}
    for key in VERDICTS:
        assert nat[key] == py[key], key
    assert math.isclose(nat["max_barrier"], py["max_barrier"], rel_tol=0, abs_tol=1e-5)


@pytest.mark.slow
@needs_tools
def test_paper_native_gives_the_python_verdicts(tmp_path, capsys):
    """paper --backend native --stop-time 2: every case's verdicts equal the Python FMUs', max B within 1e-5."""
    runs = {}
    for backend in ("python", "native"):
        out = tmp_path / backend
        rc = main(["paper", "--backend", backend, "--stop-time", "2", "--workers", "1", "--out", str(out),
                   "--no-progress"])
        assert rc == 0
        runs[backend] = _summaries(out)
    assert "backend native: controller native (C), plant native (C), tracker native (C); stepping loop in C" \
        in capsys.readouterr().out
    assert set(runs["native"]) == set(runs["python"]) == {"dnn-rise", "rise", "dnn-only", "robust"}
    for case, py in runs["python"].items():
        nat = runs["native"][case]
        assert py["backend"] == "python" and py["stepping_loop"] == "python"
        assert nat["backend"] == "native" and nat["stepping_loop"] == "c"
        assert nat["components"] == {"controller": NATIVE, "plant": NATIVE, "tracker": NATIVE}
        for key in VERDICTS:
            assert nat[key] == py[key], (case, key, nat[key], py[key])
        assert abs(nat["max_barrier"] - py["max_barrier"]) <= 1e-5, case
        assert abs(nat["final_dtilde"] - py["final_dtilde"]) <= 1e-5, case
    # negative control: over 2 s max B is B(x0) in every case, but ||d_tilde|| tells the cases apart
    # (dnn-only has no observer: ~3.5 against ~1e-4 for dnn-rise), in both backends alike
    for backend in ("python", "native"):
        s = runs[backend]
        assert s["dnn-only"]["final_dtilde"] > 1.0 > 1e-3 > s["dnn-rise"]["final_dtilde"]
        assert s["robust"]["final_dtilde"] > 0.1 > 0.05 > s["rise"]["final_dtilde"]


@needs_tools
def test_paper_native_short(tmp_path, capsys):
    """paper --backend native, one case, 0.2 s: the summary says what ran."""
    out = tmp_path / "p"
    assert main(["paper", "--backend", "native", "--cases", "rise", "--stop-time", "0.2", "--workers", "1",
                 "--out", str(out), "--no-progress"]) == 0
    assert "backend native: controller native (C), plant native (C), tracker native (C); stepping loop in C" \
        in capsys.readouterr().out
    s = _summaries(out)["rise"]
    assert (s["backend"], s["stepping_loop"], s["steps"]) == ("native", "c", 2000)
    assert s["components"] == {"controller": NATIVE, "plant": NATIVE, "tracker": NATIVE} and s["safe"]


@needs_tools
def test_matrix_native_subset(tmp_path):
    """matrix --backend native over robot x {rise, model} x fmi2-cs: every run native and stepped in C."""
    out = tmp_path / "m"
    assert main(["matrix", "--backend", "native", "--scenarios", "robot", "--modes", "rise,model", "--variants",
                 "fmi2-cs", "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    rows = _summaries(out, "matrix.json")
    assert set(rows) == {"robot_rise_fmi2_cs", "robot_model_fmi2_cs"}
    for s in rows.values():
        assert s["components"] == {"controller": NATIVE, "plant": NATIVE} and s["stepping_loop"] == "c"
        assert s["backend"] == "native" and s["completed"]
    assert rows["robot_rise_fmi2_cs"]["safe"]
    # the modes differ (model mode ignores the disturbance): the rows are not copies of each other
    assert rows["robot_rise_fmi2_cs"]["max_barrier"] != rows["robot_model_fmi2_cs"]["max_barrier"]


@pytest.mark.slow
@needs_tools
def test_matrix_native_fmi3_plant(tmp_path):
    """matrix --backend native with fmi3-cs and fmi3-me: the native FMI 3 controller with the native
    FMI 3 plant (co-simulation, stepped in Python: the C loop is FMI 2 only) and with the Python
    FMI 3 plant (model exchange)."""
    out = tmp_path / "m"
    assert main(["matrix", "--backend", "native", "--scenarios", "robot", "--modes", "rise", "--variants",
                 "fmi2-cs,fmi3-cs,fmi3-me", "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    rows = _summaries(out, "matrix.json")
    fmi2, fmi3, me3 = rows["robot_rise_fmi2_cs"], rows["robot_rise_fmi3_cs"], rows["robot_rise_fmi3_me-rk4"]
    assert fmi2["components"] == {"controller": NATIVE, "plant": NATIVE} and fmi2["stepping_loop"] == "c"
    assert fmi3["components"] == {"controller": NATIVE, "plant": NATIVE} and fmi3["stepping_loop"] == "python"
    assert "not an FMI 2 co-simulation instance" in fmi3["stepping_loop_reason"]
    assert me3["components"] == {"controller": NATIVE, "plant": PYTHON} and me3["stepping_loop"] == "python"
    for s in (fmi2, fmi3, me3):
        assert s["backend"] == "native" and s["completed"] and s["safe"]
    assert fmi2["identified"] == fmi3["identified"] == me3["identified"]


# the only test of sweep --backend native: not slow (CI skips the slow tests)
@needs_tools
def test_sweep_native_two_points(tmp_path, capsys):
    """sweep --backend native, robot, beta {0, 1}: both points stepped in C; beta = 0 is the negative control."""
    from rise_cbf.harness.sweep.run import start_local_cluster

    cluster = start_local_cluster(1)
    try:
        out = tmp_path / "sweep"
        rc = main(["sweep", "--backend", "native", "--scenarios", "robot", "--modes", "rise", "--vary", "beta=0,1",
                   "--stop-time", "2", "--scheduler", cluster.scheduler_address, "--out", str(out), "--no-progress"])
    finally:
        cluster.close()
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "robot fmi2-cs fmpy: backend native: controller native (C), plant native (C); stepping loop in C" in text
    info = json.loads((out / "sweep.json").read_text())
    assert info["spec"]["backend"] == "native" and info["failures"] == []
    import csv

    with open(out / "sweep.csv", newline="") as fh:
        rows = {float(r["beta"]): r for r in csv.DictReader(fh)}
    assert all(r["completed"] == "True" and r["backend"] == "native" and r["stepping_loop"] == "c"
               for r in rows.values())
    assert rows[0.0]["identified"] == "False" and rows[1.0]["identified"] == "True"
    assert float(rows[1.0]["dtilde_floor"]) < float(rows[0.0]["dtilde_floor"]) / 4


@needs_tools
def test_sweep_native_fmi3_cs_and_me(tmp_path, capsys):
    """sweep --backend native --fmi 3 --interfaces cs,me: the co-simulation point runs the native
    FMI 3 plant, the model-exchange point the Python one (the native plant has no ME), both
    complete with the same verdicts; the FMUs are built per interface."""
    from rise_cbf.harness.sweep.run import start_local_cluster

    cluster = start_local_cluster(1)
    try:
        out = tmp_path / "sweep"
        rc = main(["sweep", "--backend", "native", "--scenarios", "robot", "--modes", "rise", "--fmi", "3",
                   "--interfaces", "cs,me", "--vary", "beta=1", "--stop-time", "1", "--scheduler",
                   cluster.scheduler_address, "--out", str(out), "--no-progress"])
    finally:
        cluster.close()
    text = capsys.readouterr().out
    assert rc == 0, text
    import csv

    with open(out / "sweep.csv", newline="") as fh:
        rows = {r["interface"]: r for r in csv.DictReader(fh)}
    assert sorted(rows) == ["cs", "me"] and all(r["completed"] == "True" for r in rows.values())
    assert rows["cs"]["safe"] == rows["me"]["safe"] == "True"
    assert rows["cs"]["identified"] == rows["me"]["identified"]
    built = sorted(p.name for p in (out / "fmus").glob("*.fmu"))
    assert any(n.endswith("Fmi3_native.fmu") for n in built), built  # the native FMI 3 plant (cs)
    assert any("Fmi3" in n and not n.endswith("_native.fmu") and "Controller" not in n for n in built), built


@needs_tools
def test_own_c_plant_is_used_as_given_and_stepped_in_c(tmp_path, capsys):
    """run --system --plant --backend native: the native controller with the user's C plant (used as
    given); both are native FMI 2 co-simulation FMUs, so the C loop runs."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "examples"))
    try:
        from c_robot_plant import build_c_robot_plant
    finally:
        sys.path.pop(0)
    plant = build_c_robot_plant(tmp_path / "plant", compiler=c_compiler())
    out = tmp_path / "out"
    assert main(["run", "--system", str(SCENARIOS["robot"].description), "--plant", str(plant), "--stop-time", "2",
                 "--backend", "native", "--out", str(out), "--no-progress"]) == 0
    assert "backend native: controller native (C), plant yours;" in capsys.readouterr().out
    (s,) = _summaries(out).values()
    assert s["components"] == {"controller": NATIVE, "plant": f"yours, {NATIVE}"}
    assert s["stepping_loop"] == "c" and s["completed"] and s["safe"] and s["identified"]
