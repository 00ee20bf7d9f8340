"""ecos (PyPI ecospy) as the third engine: its coupling measured with a probe FMU, the
parameter bindings applied and read back, refusals and failures detected although ecos
ignores FMI statuses, and the same verdicts as fmpy under the same (Jacobi) coupling.

Tolerances: ecos adds the step to its time in floating point (t_{k+1} = t_k + h) where our
master computes t_k from integer nanoseconds, so the FMUs see times that differ in the last
bits; records then agree to round-off amplified by the controller (measured 3.7e-12 on the
robot over 5 s), not bit for bit: 1e-9 leaves that margin and is 1e6 times smaller than
the one-step coupling delay it must tell apart (h = 1e-3).
"""
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest

from rise_cbf.harness.commands.user_errors import user_error
from rise_cbf.harness.engines import ecos_engine
from rise_cbf.harness.engines.ecos_engine import EcosError
from rise_cbf.harness.engines.dispatch import run_spec, run_ssp
from rise_cbf.harness.engines.tools import resolve_coupling
from rise_cbf.harness.fmi.parameters import ParameterMismatch
from rise_cbf.harness.runs.loop_settings import input_delay_for
from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario
from rise_cbf.harness.ssp.writer import SSD_NAME, write_ssp
from rise_cbf.harness.ssp.system_structure import ComponentSpec, ConnectionSpec, CoupledSystem
from rise_cbf.scenarios.library import SCENARIOS

PROBE = '''
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class Probe(Fmi2Slave):
    """seen: the input u when doStep(t, h) starts; y = offset + t + h after it (offset after
    initialization): which values a step sees, and which parameters arrived."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.y, self.seen, self.offset = 0.0, 0.0, -1.0, 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input, start=0.0))
        self.register_variable(Real("offset", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, start=0.0))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))
        self.register_variable(Real("seen", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))

    def exit_initialization_mode(self):
        self.y = self.offset

    def do_step(self, t, h):
        self.seen = self.u
        self.y = self.offset + t + h
        return True
'''

H = 1e-3


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    """Two probes feeding each other (a.y -> b.u, b.y -> a.u), offsets 100 and 200 bound."""
    tmp = tmp_path_factory.mktemp("probe")
    (tmp / "Probe.py").write_text(textwrap.dedent(PROBE))
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(tmp / "Probe.py"), "-d", str(tmp)],
                   check=True, capture_output=True)
    fmu = tmp / "Probe.fmu"
    spec = CoupledSystem("probe", (ComponentSpec("a", fmu, {"offset": 100.0}), ComponentSpec("b", fmu, {"offset": 200.0})),
                         (ConnectionSpec("a", "y", "b", "u"), ConnectionSpec("b", "y", "a", "u")), stop_time=0.01, step=H)
    return spec, write_ssp(spec, tmp / "probe.ssp")


def _renamed_sets(path, tmp_path, names):
    """A copy of the SSP whose components' ParameterSets carry ``names`` (another tool's style)."""
    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    parts = members[SSD_NAME].decode().split('name="parameters"')
    assert len(parts) == len(names) + 1
    members[SSD_NAME] = (parts[0] + "".join(f'name="{n}"' + rest for n, rest in zip(names, parts[1:]))).encode()
    out = tmp_path / "renamed.ssp"
    with zipfile.ZipFile(out, "w") as zf:
        for n, data in members.items():
            zf.writestr(n, data)
    return out


def test_ecos_couples_jacobi_and_applies_every_binding(probe, tmp_path):
    """Measured: in ecos every step sees the other's output of the previous step (Jacobi),
    like our master's coupling="jacobi"; the bound offsets arrive, read back."""
    _, path = probe
    ec, _ = run_ssp(path, "ecos")
    fj, _ = run_ssp(path, "fmpy", coupling="jacobi")
    gs, _ = run_ssp(path, "fmpy", coupling="gauss-seidel")
    assert ec.completed and len(ec.t) == 10 and ec.columns == fj.columns == ["a.y", "a.seen", "b.y", "b.seen"]
    assert ec.parameters_read == {"a": {"offset": 100.0}, "b": {"offset": 200.0}}
    # step k (from t_k) sees the other probe's y after step k - 1: offset + t_k (after initialization: offset)
    t = ec.t
    np.testing.assert_allclose(ec.column("b.seen"), 100.0 + t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ec.column("a.seen"), 200.0 + t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ec.data, fj.data, rtol=0, atol=1e-9)
    # negative control: Gauss-Seidel (a steps first) hands b the y of the same step, h later in value
    assert np.abs(gs.column("b.seen") - ec.column("b.seen")).min() == pytest.approx(H, abs=1e-9)
    # so the sampled bound is told the input acts one step late under ecos, as under fmpy's Jacobi
    assert input_delay_for(resolve_coupling("ecos", None)) == input_delay_for("jacobi") == 1
    assert input_delay_for(resolve_coupling("fmpy", None)) == 0
    # a file with one set per component (another tool's style): ecos applies one named set, the
    # engine sets the other's values itself; both arrive
    renamed = _renamed_sets(path, tmp_path, ["a-parameters", "b-parameters"])
    assert run_ssp(renamed, "ecos")[0].parameters_read == {"a": {"offset": 100.0}, "b": {"offset": 200.0}}


def test_a_binding_ecos_did_not_apply_stops_the_run(probe, tmp_path, monkeypatch):
    """Negative control of the read-back: an engine that trusted ecos to apply b's set
    (named otherwise) would run b with the FMU's start value; the read-back says so."""
    _, path = probe
    renamed = _renamed_sets(path, tmp_path, ["parameters", "b-parameters"])
    monkeypatch.setattr(ecos_engine, "parameter_sets", lambda folder: {"a": ["parameters"], "b": ["parameters"]})
    with pytest.raises(ParameterMismatch, match="component 'b'.*'offset' set to 200.0, read back 0.0"):
        run_ssp(renamed, "ecos")


def test_robot_gives_the_fmpy_jacobi_verdicts(scenario_fmus, tmp_path):
    """robot, 1 s in FMI 2 and 0.5 s in FMI 3: the verdicts of fmpy under the same
    coupling, the records within round-off."""
    sc = SCENARIOS["robot"]
    for fmi, stop in ((2, 1.0), (3, 0.5)):
        fmus = scenario_fmus["robot", fmi]
        ec, s_ec = run_scenario(sc, fmus, RunOptions(fmi=fmi, stop_time=stop, tool="ecos"),
                                ssp_path=tmp_path / f"ecos{fmi}.ssp")
        fj, s_fj = run_scenario(sc, fmus, RunOptions(fmi=fmi, stop_time=stop, coupling="jacobi"))
        assert s_ec["tool"] == "ecos" and s_ec["coupling"] == "jacobi" and s_ec["stepping_loop"] == "ecos"
        for key in ("completed", "safe", "identified", "gain_condition_met", "qp_failures", "max_barrier"):
            assert s_ec[key] == pytest.approx(s_fj[key], rel=1e-9, abs=1e-12), (fmi, key)
        assert ec.columns == fj.columns and len(ec.t) == len(fj.t) == round(stop / sc.step)
        np.testing.assert_allclose(ec.data, fj.data, rtol=0, atol=1e-9)
        read = ec.parameters_read["plant"]
        assert read == {k: v for k, v in fj.parameters_read["plant"].items() if k in read}
    # ecos reads FMI 3 Strings as '', so the plant's integrator = 'rk4' is not read back: the
    # record shows it arrived. Negative control: the same SSP bound to 'euler' is 1e-4 away.
    euler = tmp_path / "euler.ssp"
    with zipfile.ZipFile(tmp_path / "ecos3.ssp") as src, zipfile.ZipFile(euler, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            dst.writestr(name, data.replace(b'<ssv:String value="rk4"', b'<ssv:String value="euler"')
                         if name == SSD_NAME else data)
    assert "integrator" not in read and fj.parameters_read["plant"]["integrator"] == "rk4"
    assert np.abs(run_ssp(euler, "ecos")[0].data - fj.data).max() > 1e-6


def test_refused_initialization_fails_with_the_fmus_message(scenario_fmus):
    """ecos steps on past a refused initialization: the harness stops at once, with the
    FMU's message (``rise-cbf run robot --tool ecos --set beta=-1`` prints it, exit code 1);
    negative control: a valid value runs."""
    sc, fmus = SCENARIOS["robot"], scenario_fmus["robot", 2]
    with pytest.raises(EcosError, match=r"^FMU 'controller' refused its initialization under ecos \(error\): invalid "
                                        r"parameter 'beta': got -1.0, expected beta >= 0"):
        run_scenario(sc, fmus, RunOptions(tool="ecos", stop_time=0.02, controller_parameters={"beta": -1.0}))
    assert user_error(EcosError("x")) == ("x", 1)  # the command line: one line, exit code 1
    _, summary = run_scenario(sc, fmus, RunOptions(tool="ecos", stop_time=0.02, controller_parameters={"beta": 1.0}))
    assert summary["completed"] and summary["tool"] == "ecos"


def test_a_refused_step_stops_the_run_where_ecos_would_step_on(scenario_fmus):
    """A controller fed a NaN measurement refuses its step (fault = 1, an error logged);
    ecos ignores the status and would step on, the harness stops there with the FMU's
    message and no row. Negative control: the same system with a finite measurement."""
    fmus = scenario_fmus["robot", 2]

    def system(p1):
        return CoupledSystem("nan", (ComponentSpec("controller", fmus["controller"], {"p1": p1, "p2": 0.5}),), (),
                             stop_time=0.01, step=H)

    record, _ = run_spec(system(float("nan")), "ecos")
    assert not record.completed and len(record.t) == 0
    assert record.error.startswith("FMU 'controller': the step at t = 0 failed under ecos (error): ")
    assert "p1" in record.error or "x[1]" in record.error or "non-finite" in record.error, record.error
    good, _ = run_spec(system(0.5), "ecos")
    assert good.completed and len(good.t) == 10 and good.error is None


def test_the_matrix_pairs_each_ecos_row_with_fmpy_of_its_fmi_version(tmp_path):
    """matrix.json: an ecos row gets the fmpy row of the same scenario, mode and FMI version
    (Jacobi when there is one) as its reference, with the gap of its CSV."""
    from rise_cbf.harness.runs.jobs import compare_engines

    def csv(name, b):
        (tmp_path / name).write_text("time,plant.x[1],controller.B[1]\n0,1.0,%r\n0.001,1.5,%r\n" % (b, b))
        return name

    base = dict(scenario="robot", mode="rise", interface="cs", completed=True, safe=True, identified=True,
                gain_condition_met=True, qp_failures=0)
    rows = [dict(base, label="gs3", tool="fmpy", fmi=3, coupling="gauss-seidel", csv=csv("gs3.csv", -0.5)),
            dict(base, label="j3", tool="fmpy", fmi=3, coupling="jacobi", csv=csv("j3.csv", -0.25)),
            dict(base, label="j2", tool="fmpy", fmi=2, coupling="jacobi", csv=csv("j2.csv", -2.0)),
            dict(base, label="ecos3", tool="ecos", fmi=3, coupling="jacobi", csv=csv("e3.csv", -0.125)),
            dict(base, label="ecos2", tool="ecos", fmi=2, coupling="jacobi", safe=False, csv=csv("e2.csv", -2.0))]
    compare_engines(rows, tmp_path)
    e3, e2 = rows[3], rows[4]
    assert e3["engine_reference"] == {"label": "j3", "coupling": "jacobi"} and e3["verdicts_agree"]
    assert e3["engine_gap"] == 0.125
    # negative control: a verdict that differs is reported
    assert e2["engine_reference"]["label"] == "j2" and not e2["verdicts_agree"] and e2["engine_gap"] == 0.0


def test_what_ecos_cannot_do_is_refused_before_anything_runs():
    from rise_cbf.harness.runs.loop_settings import LoopSettings, SettingError

    with pytest.raises(ValueError, match="with tool ecos, expected 'jacobi'"):
        RunOptions(tool="ecos", coupling="gauss-seidel")
    with pytest.raises(ValueError, match="tool ecos: got fmi 3 interface 'me', expected fmi 2 or 3 interface 'cs'"):
        RunOptions(tool="ecos", fmi=3, interface="me")
    with pytest.raises(SettingError, match="--sensor-noise 1e-05 with --tool ecos"):
        LoopSettings(None, 1e-5).check_tool("ecos")
    assert RunOptions(tool="ecos", fmi=3).fmi == 3  # negative control: FMI 3 co-simulation runs
