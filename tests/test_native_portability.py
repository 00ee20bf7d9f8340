"""The native (C) FMUs run in a Python that has nothing but fmpy (issue 14, item 4).

The native controller (the paper's description, FMI 2 and FMI 3), the native paper plant and
the native spiral tracker are built into a temporary folder with the project's builders.
A fresh venv is made (``python -m venv``) and only ``fmpy==<the version of this
environment>`` is installed into it (pip, from the configured index: numpy and fmpy's other
requirements come with it; no osqp, scipy, pythonfmu, casadi or this project). The same
script (:data:`RUNS`, fmpy and numpy only) is then run by that venv and by this
environment, and every array it records must be identical, bit for bit (NaN patterns and
signed zeros included): the FMUs' results must not depend on the host's Python stack.

What the script runs:

* ``gs2`` / ``gs3``: a plain ``FMU2Slave`` / ``FMU3Slave`` Gauss-Seidel loop, tracker ->
  controller -> plant, 2000 steps of h = 2^-13 s (a power of two: every t_k = k h is exact,
  so fmpy's own time grid and the loop's agree to the bit);
* ``sim2`` / ``sim3``: ``fmpy.simulate_fmu`` of the controller alone (FMI 2 and FMI 3)
  with the inputs it read in ``gs2`` as a structured input array (an ``_in.csv``-like
  table): it must also reproduce ``gs2``'s controller outputs exactly;
* ``ssp``: ``fmpy.ssp.simulation.simulate_ssp`` of the SSP the harness writes for the
  all-native paper loop. fmpy's SSP simulation runs it (FMI 2 CS, our annotations are
  ignored); it is Jacobi (every FMU steps from the values of the previous step), starts
  every connector at 0.0 instead of the outputs after initialization, advances time by
  ``time += step_size`` and ignores ParameterBindings (the ``dnn-rise`` preset binds only
  start values, so that changes nothing here). Hence it is compared between the two venvs
  only, not with the harness's Jacobi master.

libcosim (in this environment: libcosimpy is not fmpy) runs the same SSP through the
harness's engine and must equal the harness's fmpy master with Jacobi coupling bit for
bit (docs/engines.md), on an SSP at the paper's h = 1e-4 s (libcosim counts time in integer
nanoseconds: 2^-13 s is not one).
"""
from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi")
if shutil.which("gcc") is None and shutil.which("cc") is None:
    pytest.skip("no C compiler", allow_module_level=True)


H = 2.0 ** -13
STEPS = 2000
#: What must not be importable in the fmpy-only venv (top-level names in site-packages).
FORBIDDEN = ("osqp", "scipy", "pythonfmu", "pythonfmu3", "casadi", "rise_cbf_filter", "rise_cbf_fmu", "plants",
             "harness", "scenarios", "libcosimpy", "torch", "daqp", "control")

#: The script both interpreters run: argv[1] the JSON of FMU paths, argv[2] the .npz to write.
RUNS = textwrap.dedent(r'''
    import json, sys
    import numpy as np
    import fmpy
    from fmpy import extract, read_model_description, simulate_fmu
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave
    from fmpy.ssp.simulation import simulate_ssp

    paths = json.loads(sys.argv[1])
    H, N = paths["h"], paths["steps"]
    out = {}
    report = {"python": sys.version.split()[0], "numpy": np.__version__, "fmpy": fmpy.__version__}
    for module in ("osqp", "scipy", "pythonfmu", "pythonfmu3", "casadi", "rise_cbf_filter", "plants", "harness"):
        try:
            __import__(module)
            report.setdefault("importable", []).append(module)
        except ImportError:
            pass


    class Slave:
        """One FMU instance addressed by variable names (plain fmpy, no harness)."""

        def __init__(self, path, name):
            md = read_model_description(path, validate=False)
            self.fmi = int(md.fmiVersion[0])
            self.vars = {v.name: v for v in md.modelVariables}
            cls = FMU2Slave if self.fmi == 2 else FMU3Slave
            self.fmu = cls(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                           instanceName=name)
            self.fmu.instantiate()
            self.reals = [v.name for v in md.modelVariables if v.causality == "output" and v.type in ("Real", "Float64")]
            self.ints = [v.name for v in md.modelVariables if v.causality == "output" and v.type in ("Integer", "Int32")]
            if self.fmi == 2:
                self.fmu.setupExperiment(startTime=0.0)
                self.fmu.enterInitializationMode()
            else:
                self.fmu.enterInitializationMode(startTime=0.0)
            self.fmu.exitInitializationMode()

        def set(self, values):
            vrs = [self.vars[n].valueReference for n in values]
            (self.fmu.setReal if self.fmi == 2 else self.fmu.setFloat64)(vrs, [float(v) for v in values.values()])

        def get(self):
            vr = [self.vars[n].valueReference for n in self.reals]
            vi = [self.vars[n].valueReference for n in self.ints]
            reals = (self.fmu.getReal if self.fmi == 2 else self.fmu.getFloat64)(vr)
            ints = (self.fmu.getInteger if self.fmi == 2 else self.fmu.getInt32)(vi) if vi else []
            return dict(zip(self.reals, reals)), dict(zip(self.ints, ints))

        def close(self):
            self.fmu.terminate()
            self.fmu.freeInstance()


    def table(rows, names, ints=()):
        dtype = [("time", np.float64)] + [(n, np.int32 if n in ints else np.float64) for n in names]
        return np.array([tuple(r) for r in rows], dtype=dtype)


    def loop(controller_path):
        """Gauss-Seidel, tracker -> controller -> plant; row k: the values of the step from t_k."""
        tr, ct, pl = Slave(paths["tracker"], "tracker"), Slave(controller_path, "controller"), Slave(paths["plant"], "plant")
        x = pl.get()[0]
        rows, inputs = [], []
        for k in range(N):
            t = k * H
            tr.set({"x[1]": x["x[1]"], "x[2]": x["x[2]"]})
            tr.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=H)
            u_nom = tr.get()[0]
            cin = {"x[1]": x["x[1]"], "x[2]": x["x[2]"], "u_nom[1]": u_nom["u_nom[1]"], "u_nom[2]": u_nom["u_nom[2]"]}
            inputs.append([t] + list(cin.values()))
            ct.set(cin)
            ct.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=H)
            c_real, c_int = ct.get()
            pl.set({"u[1]": c_real["u[1]"], "u[2]": c_real["u[2]"]})
            pl.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=H)
            x = pl.get()[0]
            rows.append([t] + [u_nom[n] for n in tr.reals] + [c_real[n] for n in ct.reals]
                        + [c_int[n] for n in ct.ints] + [x[n] for n in pl.reals])
        names = ([f"tracker.{n}" for n in tr.reals] + [f"controller.{n}" for n in ct.reals]
                 + [f"controller.{n}" for n in ct.ints] + [f"plant.{n}" for n in pl.reals])
        result = table(rows, names, ints=[f"controller.{n}" for n in ct.ints])
        inp = table(inputs, list(cin))
        for s in (tr, ct, pl):
            s.close()
        return result, inp


    out["gs2"], out["in2"] = loop(paths["controller2"])
    if paths.get("controller3"):
        out["gs3"], _ = loop(paths["controller3"])
    # the controller alone, from the inputs it read in the loop (an _in.csv-like table)
    for key, path in (("sim2", paths["controller2"]), ("sim3", paths.get("controller3"))):
        if path:
            out[key] = simulate_fmu(path, start_time=0.0, stop_time=N * H, step_size=H, output_interval=H,
                                    fmi_type="CoSimulation", input=out["in2"])
    out["ssp"] = simulate_ssp(paths["ssp"], start_time=0.0, stop_time=N * H, step_size=H)
    np.savez(sys.argv[2], **out)
    print("REPORT " + json.dumps(report))
''')


def _bitwise_equal(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _run(python: str, paths: dict, out: Path, script: Path) -> tuple:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    t0 = time.perf_counter()
    done = subprocess.run([python, "-I", str(script), json.dumps(paths), str(out)], capture_output=True, text=True,
                          timeout=600, env=env, cwd=str(out.parent))
    assert done.returncode == 0, f"{python}: returncode {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-5000:]}"
    report = json.loads(next(ln for ln in done.stdout.splitlines() if ln.startswith("REPORT "))[7:])
    with np.load(out, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    return arrays, report, time.perf_counter() - t0


@pytest.fixture(scope="session")
def fmpy_only_venv(tmp_path_factory) -> Path:
    """A fresh venv with ``fmpy==<this environment's version>`` and what pip brings with it."""
    version = importlib.metadata.version("fmpy")
    root = tmp_path_factory.mktemp("fmpy_only_venv") / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(root)], check=True, capture_output=True, timeout=300)
    python = root / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    done = subprocess.run([str(python), "-m", "pip", "install", "--disable-pip-version-check", "-q",
                           f"fmpy=={version}"], capture_output=True, text=True, timeout=900, env=env)
    assert done.returncode == 0, (
        f"pip install fmpy=={version} into a fresh venv failed (this test needs the package index, as CI "
        f"has):\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}")
    return python


@pytest.fixture(scope="module")
def native(tmp_path_factory) -> dict:
    from rise_cbf.harness.build.native_controller import build_native_controller
    from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker
    from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION
    from rise_cbf.harness.runs.scenario_run import RunOptions, coupled_system
    from rise_cbf.harness.ssp.writer import write_ssp
    from rise_cbf.scenarios.library import SCENARIOS

    out = tmp_path_factory.mktemp("native_portable")
    paths = {"controller2": build_native_controller(PAPER_DESCRIPTION, out),
             "controller3": build_native_controller(PAPER_DESCRIPTION, out, fmi_version=3),
             "plant": build_native_plant(SCENARIOS["paper"].plant_ref, out),
             "tracker": build_native_tracker(out)}
    fmus = {"controller": paths["controller2"], "plant": paths["plant"], "tracker": paths["tracker"]}
    spec = coupled_system(SCENARIOS["paper"], fmus, RunOptions(preset="dnn-rise", stop_time=STEPS * H, step=H))
    paths["ssp"] = write_ssp(spec, out / "paper_native.ssp")
    # libcosim counts time in integer ns: the paper's h = 1e-4 s for it
    spec = coupled_system(SCENARIOS["paper"], fmus, RunOptions(preset="dnn-rise", stop_time=STEPS * 1e-4, step=1e-4))
    paths["ssp_ns"] = write_ssp(spec, out / "paper_native_ns.ssp")
    return {k: str(v) for k, v in paths.items()}


@pytest.fixture(scope="module")
def runs(native, fmpy_only_venv, tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("native_portable_runs")
    script = root / "runs.py"
    script.write_text(RUNS)
    paths = dict(native, h=H, steps=STEPS)
    here, here_report, here_s = _run(sys.executable, paths, root / "here.npz", script)
    there, there_report, there_s = _run(str(fmpy_only_venv), paths, root / "venv.npz", script)
    print(f"\nthis environment: {here_report} {here_s:.1f} s; fmpy-only venv: {there_report} {there_s:.1f} s")
    return {"here": here, "venv": there, "here_report": here_report, "venv_report": there_report}


def test_the_venv_has_fmpy_and_its_requirements_only(fmpy_only_venv, runs):
    site = next((fmpy_only_venv.parent.parent / "lib").glob("python3*/site-packages"))
    top = {p.name.split("-")[0].split(".")[0].lower() for p in site.iterdir()}
    assert "fmpy" in top and "numpy" in top     # numpy comes with fmpy (one of its requirements)
    assert not top & set(FORBIDDEN), sorted(top & set(FORBIDDEN))
    assert "importable" not in runs["venv_report"], runs["venv_report"]
    assert runs["venv_report"]["fmpy"] == importlib.metadata.version("fmpy")


def test_every_run_is_bit_identical_in_the_fmpy_only_venv(runs):
    here, there = runs["here"], runs["venv"]
    assert sorted(here) == sorted(there) == ["gs2", "gs3", "in2", "sim2", "sim3", "ssp"]
    for key in here:
        assert _bitwise_equal(here[key], there[key]), (key, here[key].dtype.names)
    assert len(here["gs2"]) == STEPS and len(here["sim2"]) == STEPS + 1 and len(here["ssp"]) == STEPS


def test_the_runs_are_closed_loops_that_agree_with_each_other(runs):
    r = runs["venv"]
    gs2, gs3 = r["gs2"], r["gs3"]
    assert np.all(gs2["controller.qp_status"] == 1) and np.all(gs2["controller.fault"] == 0)
    assert np.all(np.isfinite(np.array(gs2.tolist(), dtype=float)))
    assert np.ptp(gs2["plant.x[1]"]) > 1e-3            # the plant moved: a real closed loop
    # the FMI 3 controller is the FMI 2 one's twin, bit for bit
    assert _bitwise_equal(gs2, gs3)
    # simulate_fmu of the controller from the inputs it read: row k + 1 holds the outputs of the
    # step from t_k (the controller is sampled), identical to the loop's row k
    for key in ("sim2", "sim3"):
        sim = r[key]
        assert np.array_equal(sim["time"], H * np.arange(STEPS + 1))
        for name in sim.dtype.names[1:]:
            assert np.array_equal(sim[name][1:], gs2[f"controller.{name}"]), (key, name)
    # simulate_ssp (Jacobi, connectors start at 0) is another loop: finite and safe-looking
    ssp = r["ssp"]
    assert np.all(np.isfinite(ssp["controller.u[1]"])) and np.ptp(ssp["plant.x[1]"]) > 1e-3


def test_libcosim_runs_the_native_ssp_like_the_fmpy_jacobi_master(native):
    from rise_cbf.harness.engines.dispatch import run_ssp

    lc, _ = run_ssp(Path(native["ssp_ns"]), "libcosim")
    fj, _ = run_ssp(Path(native["ssp_ns"]), "fmpy", coupling="jacobi")
    assert lc.completed and fj.completed and len(lc.t) == len(fj.t) == STEPS
    assert lc.columns == fj.columns
    np.testing.assert_array_equal(lc.t, fj.t)
    assert lc.data.tobytes() == fj.data.tobytes()
    # negative control: Gauss-Seidel is another loop
    gs, _ = run_ssp(Path(native["ssp_ns"]), "fmpy")
    assert np.abs(gs.column("plant.x[1]") - lc.column("plant.x[1]")).max() > 0.0
