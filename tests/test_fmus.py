"""Real FMUs built into tmp_path, validated with fmpy and run in the fmpy master loop."""
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from rise_cbf.harness.engines.dispatch import run_spec
from rise_cbf.harness.fmi.errors import FmuCallError
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.harness.runs.scenario_run import RunOptions, coupled_system
from rise_cbf.plants.models.paper_example import euler_step, f_k, nominal_tracker
from rise_cbf.scenarios.library import SCENARIOS
from rise_cbf.rise_cbf_filter import FilterConfig


from rise_cbf.scenarios.paper_filter import build_paper_filter
@pytest.mark.parametrize("role", ["controller", "plant", "tracker"])
def test_fmu_passes_fmpy_validate(fmus, role):
    assert validate_fmu(str(fmus[role])) == []


def test_controller_variables_and_start_values(fmus):
    with FmuInstance(fmus["controller"], "c") as c:
        for name, value in {"alpha": 8.0, "k_d": 2.0, "beta": 1.5, "d_bar": 3.0, "d_ub_floor": 0.01,
                            "k_b": 10.0, "c": 1.0, "mode": "rise", "bound_form": "floored"}.items():
            assert c.get_value(name) == value
        assert c.get_value("secondary_model") is True
        for name in ("x[1]", "u_nom[2]", "u[1]", "x_hat[2]", "d_hat[1]", "d_ub", "B[4]", "qp_status", "n_active",
                     "du_norm"):
            assert c.variable(name).description


def test_fmu_loop_equals_in_process_filter(fmus):
    """The co-simulated loop (the paper scenario's dnn-rise preset) reproduces the pure-numpy
    Euler loop to rounding."""
    h, stop = 1e-3, 1.0
    options = RunOptions(preset="dnn-rise", stop_time=stop, step=h)
    rec = run_spec(coupled_system(SCENARIOS["paper"], fmus, options))[0]
    flt = build_paper_filter(FilterConfig(beta=1.5), secondary_model=True)
    x = np.zeros(2)
    u = []
    for k in range(int(round(stop / h))):
        t = k * h
        s = flt.step(t, x, nominal_tracker(t, x), h)
        u.append(s.u)
        x = euler_step(x, s.u, h)
    np.testing.assert_allclose(rec.columns_like("controller.u", 2), np.array(u), rtol=0, atol=1e-12)


def test_plant_rk4_matches_reference_solution(fmus):
    from scipy.integrate import solve_ivp

    with FmuInstance(fmus["plant"], "p", {"integrator": "rk4", "substeps": 4, "x0[1]": 0.3, "x0[2]": -0.4}) as p:
        out = p.real_port(["x[1]", "x[2]"])
        for k in range(100):
            p.do_step(k * 0.01, 0.01)
        x_fmu = out.get().copy()
    ref = solve_ivp(lambda t, x: f_k(x), (0, 1.0), [0.3, -0.4], rtol=1e-11, atol=1e-12).y[:, -1]
    np.testing.assert_allclose(x_fmu, ref, atol=1e-9)


def test_invalid_parameter_rejected_at_initialization(fmus):
    with pytest.raises(FmuCallError) as info:
        FmuInstance(fmus["controller"], "bad", {"alpha": 0.5})
    err = info.value
    assert err.function == "fmi2ExitInitializationMode"
    assert any("parameter 'alpha': got 0.5, expected alpha > 1" in line for line in err.log)


@pytest.mark.parametrize("name, value, text", [
    ("mode", "adaptive", "parameter 'mode': got 'adaptive'"), ("k_d", -1.0, "parameter 'k_d': got -1.0"),
    ("d_bar", -0.5, "parameter 'd_bar': got -0.5"), ("c", 0.0, "parameter 'c': got 0.0"),
])
def test_other_invalid_parameters(fmus, name, value, text):
    with pytest.raises(FmuCallError) as info:
        FmuInstance(fmus["controller"], "bad", {name: value})
    assert any(text in line for line in info.value.log), info.value.log


def test_nan_input_is_an_fmi_error_naming_the_input(fmus):
    with FmuInstance(fmus["controller"], "c") as c:
        inp = c.real_port(["x[1]", "x[2]", "u_nom[1]", "u_nom[2]"])
        inp.values[:] = [0.0, np.nan, 0.0, 0.0]
        inp.set()
        with pytest.raises(FmuCallError) as info:
            c.do_step(0.0, 1e-3)
    # pythonfmu 0.7 maps a failed do_step to fmi2Discard (its only non-fatal failure status);
    # the message itself is logged with fmi2Error status, and the harness stops on either
    assert info.value.function == "fmi2DoStep" and info.value.status == "discard"
    assert any(line.startswith("[error]") and "input 'x[2]' is nan at t = 0" in line for line in info.value.log)


def test_infeasible_qp_is_reported_not_silent(fmus):
    """k_b c < d_bar in robust mode makes the paper's QP infeasible (Remark 7 fails)."""
    with FmuInstance(fmus["controller"], "c", {"mode": "robust", "k_b": 1.0, "d_bar": 3.0, "secondary_model": False}) as c:
        inp = c.real_port(["x[1]", "x[2]", "u_nom[1]", "u_nom[2]"])
        out = c.real_port(["u[1]", "u[2]", "slack", "qp_residual"])
        status = c.integer_port(["qp_status"])
        inp.values[:] = [0.5, 0.0, 1.0, 1.0]
        inp.set()
        c.do_step(0.0, 1e-3)
        u1, u2, slack, residual = out.get()
        assert status.get()[0] == 2                      # INFEASIBLE, relaxed
        assert slack > 0.1 and residual > 0.1
        assert not (u1 == 1.0 and u2 == 1.0)            # not the nominal input
        assert any("QP infeasible" in line and "t = 0" in line for line in c.log.lines)


def test_missing_fmu_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such file"):
        FmuInstance(tmp_path / "nope.fmu", "x")


def test_wrong_variable_name_lists_known_ones(fmus):
    with FmuInstance(fmus["tracker"], "t") as t:
        with pytest.raises(KeyError, match="has no variable 'x\\[3\\]'; it has: .*gain"):
            t.real_port(["x[3]"])


BROKEN_SLAVE = '''
import os
from pythonfmu import Fmi2Slave, Fmi2Causality, Real


class BrokenSlave(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        if os.environ.get("RISE_CBF_BREAK"):
            import a_module_that_is_not_installed  # noqa: F401
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        return True
'''


def test_missing_dependency_inside_fmu_shows_its_real_cause(tmp_path, monkeypatch):
    """fmpy alone says only "Failed to instantiate model"; the harness must show why."""
    from pythonfmu.builder import FmuBuilder

    script = tmp_path / "broken_slave.py"
    script.write_text(BROKEN_SLAVE)
    path = FmuBuilder.build_FMU(script, dest=tmp_path)
    monkeypatch.setenv("RISE_CBF_BREAK", "1")
    with pytest.raises(FmuCallError) as info:
        FmuInstance(path, "broken")
    assert info.value.function == "fmi2Instantiate"
    assert "No module named 'a_module_that_is_not_installed'" in str(info.value)
