"""The harness under faults: a plant FMU that fails mid-run, an FMU whose Python
dependency is missing. Each ends with a report naming the FMU, the time, the status and
the FMU's own words, and what was recorded up to then is kept."""
import dataclasses
import os
import subprocess
import sys
import textwrap

import pytest

from rise_cbf.harness.cli import main
from rise_cbf.harness.engines.dispatch import run_spec
from rise_cbf.harness.fmi.errors import FmuCallError
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.harness.runs.scenario_run import RunOptions, coupled_system
from rise_cbf.harness.ssp.writer import write_ssp
from rise_cbf.scenarios.library import SCENARIOS

FAULTY_PLANT = '''
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status


class FaultyPlant(Fmi2Slave):
    """A plant with the generic paper plant's variables (x, d_true, u, x0, integrator,
    substeps) whose doStep fails from fail_time on."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x, self.u, self.x0, self.fail_time = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], 0.05
        self.integrator, self.substeps = "euler", 10
        par = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        for i in range(2):
            self.register_variable(Real(f"x[{i + 1}]", causality=Fmi2Causality.output, initial=Fmi2Initial.exact,
                                        getter=lambda i=i: self.x[i]))
            self.register_variable(Real(f"d_true[{i + 1}]", causality=Fmi2Causality.output,
                                        initial=Fmi2Initial.exact, getter=lambda: 0.0))
            self.register_variable(Real(f"u[{i + 1}]", causality=Fmi2Causality.input, start=0.0,
                                        getter=lambda i=i: self.u[i], setter=lambda v, i=i: self.u.__setitem__(i, v)))
            self.register_variable(Real(f"x0[{i + 1}]", start=0.0, getter=lambda i=i: self.x0[i],
                                        setter=lambda v, i=i: self.x0.__setitem__(i, v), **par))
        self.register_variable(String("integrator", **par))
        self.register_variable(Integer("substeps", **par))
        self.register_variable(Real("fail_time", start=0.05, **par))

    def do_step(self, t, h):
        if t >= self.fail_time:
            self.log(f"t = {t:.6g}: sensor bus lost", Fmi2Status.error)
            return False
        self.x = [self.x[i] + h * self.u[i] for i in range(2)]
        return True
'''

BROKEN_DEPENDENCY = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real
import rise_cbf_missing_dependency


class BrokenDependency(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        return True
'''


def _build(tmp_path, name, source, build_path=None):
    """Build in a child process: ``pythonfmu build`` imports and instantiates the class,
    and a pythonfmu slave module imported into the test process would then be the one
    the FMU finds (pythonfmu 0.7 loses references to it: a crash, see
    rise_cbf.rise_cbf_fmu.pythonfmu_guard)."""
    script = tmp_path / f"{name}.py"
    script.write_text(textwrap.dedent(source))
    env = dict(os.environ)
    if build_path is not None:  # importable while building, absent when the FMU runs
        env["PYTHONPATH"] = os.pathsep.join([str(build_path), env.get("PYTHONPATH", "")])
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(tmp_path)], env=env,
                   check=True, capture_output=True)
    return tmp_path / f"{name}.fmu"


@pytest.fixture(scope="module")
def faulty_ssp(fmus, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("faulty")
    plant = _build(tmp, "FaultyPlant", FAULTY_PLANT)
    # the paper scenario with one more plant parameter (coupled_system sets the scenario's)
    scenario = dataclasses.replace(SCENARIOS["paper"], plant_parameters={"fail_time": 0.05})
    spec = coupled_system(scenario, dict(fmus, plant=plant), RunOptions(preset="rise", stop_time=0.1, step=1e-3))
    return write_ssp(spec, tmp / "faulty.ssp"), spec


@pytest.mark.parametrize("tool", ["fmpy", "libcosim"])
def test_plant_failing_mid_run_is_reported_and_the_record_kept(faulty_ssp, tool):
    _, spec = faulty_ssp
    record, _ = run_spec(spec, tool)
    assert not record.completed
    assert len(record.t) == 50 and record.t[-1] == pytest.approx(0.049)  # every step before the failure
    assert "sensor bus lost" in record.error and "t = 0.05" in record.error
    if tool == "fmpy":
        assert record.error.startswith("FMU 'plant': fmi2DoStep returned discard at t = 0.05")
    else:  # libcosim names the instance; its own logger carries the FMU's message
        assert "plant: Step not complete" in record.error and "last FMU log lines" in record.error


def test_ecos_cannot_see_the_failure_of_an_fmu_that_logs_only_when_asked(faulty_ssp):
    """A known limit, pinned (docs/engines.md): ecos 0.7.2 ignores every FMI status and
    instantiates FMUs with loggingOn = false, and a plain pythonfmu FMU then drops its
    messages, errors included. The failing plant's run looks complete under ecos; our own
    FMUs log errors whatever loggingOn says (fmi_guard), so their failures are seen
    (tests/test_ecos_engine.py)."""
    _, spec = faulty_ssp
    record, _ = run_spec(spec, "ecos")
    assert record.completed and len(record.t) == 100 and record.logs["plant"] == []


def test_cli_writes_the_partial_record_and_exits_nonzero(faulty_ssp, tmp_path, capsys):
    path, spec = faulty_ssp
    assert main(["ssp", str(path), "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "stopped early: FMU 'plant': fmi2DoStep returned discard at t = 0.05" in err
    assert "[error] t = 0.05: sensor bus lost" in err
    rows = (tmp_path / f"{spec.name}.csv").read_text().splitlines()
    assert len(rows) == 51 and rows[0].startswith("time,")


def test_missing_dependency_shows_the_python_traceback(tmp_path):
    stub = tmp_path / "stub"
    stub.mkdir()
    (stub / "rise_cbf_missing_dependency.py").write_text("")
    fmu = _build(tmp_path, "BrokenDependency", BROKEN_DEPENDENCY, build_path=stub)
    with pytest.raises(FmuCallError) as info:
        FmuInstance(fmu, "broken")
    text = str(info.value)
    assert "fmi2Instantiate returned NULL" in text
    assert "ModuleNotFoundError: No module named 'rise_cbf_missing_dependency'" in text
    assert 'BrokenDependency.py", line 3' in text  # the file and line of the failing import


def test_fmu_with_a_member_outside_its_folder_is_refused(fmus, tmp_path):
    import zipfile

    from rise_cbf.harness.fmi.archive import UnsafeArchiveError

    bad = tmp_path / "Escaping.fmu"
    with zipfile.ZipFile(fmus["plant"]) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            dst.writestr(item, src.read(item.filename))
        dst.writestr("../../escaped.txt", "x")
    with pytest.raises(UnsafeArchiveError, match="member '../../escaped.txt' would be written outside"):
        FmuInstance(bad, "plant")
    assert not (tmp_path.parent / "escaped.txt").exists()
