"""System descriptions: validation with got/expected messages, and the controller FMU built from one."""
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from rise_cbf.harness.build.controller import build_controller_fmu
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.harness.runs.verdicts import safety_verdict
from rise_cbf.rise_cbf_filter.config import FilterConfig
from rise_cbf.rise_cbf_filter.system import (DescriptionError, SystemDescription, complex_step_jacobian, load_description,
                                    validate_description)

ROOT = Path(__file__).resolve().parents[1]
TANK = ROOT / "examples" / "tank_level.py"
PAPER = ROOT / "scenarios" / "descriptions" / "paper.py"


def circle(**overrides):
    """A planar single integrator avoiding the unit disc; fields overridable."""
    fields = dict(name="Circle", n=2, m=2, barrier=lambda t, x, p: np.array([1.0 - x @ x]),
                  config=FilterConfig(), sample_lower=(-3, -3), sample_upper=(3, 3))
    fields.update(overrides)
    return SystemDescription(**fields)


def test_paper_description_validates():
    report = validate_description(load_description(PAPER), n_samples=100)
    assert report.r == 4 and report.n_samples == 100
    assert report.jacobian_max_error < 1e-8 and report.feasibility_margin > 0


def test_complex_step_jacobian_is_exact():
    x = np.array([0.3, -1.2])
    jac = complex_step_jacobian(lambda z: np.array([1.0 - z @ z, np.sin(z[0]) * z[1]]), x)
    np.testing.assert_allclose(jac, [[-0.6, 2.4], [np.cos(0.3) * -1.2, np.sin(0.3)]], rtol=0, atol=1e-15)


def test_automatic_jacobian_of_circle_validates():
    report = validate_description(circle(), n_samples=50)
    assert report.r == 1 and report.jacobian_max_error < 1e-6


@pytest.mark.parametrize("overrides, message", [
    (dict(name="bad name"), "name: got 'bad name', expected a Python identifier"),
    (dict(n=0), "n: got 0, expected an integer >= 1"),
    (dict(m=1), "input_gain: got None with n = 2, m = 1"),
    (dict(input_lower=(1, 0), input_upper=(0, 1)), "input bounds of u[1]: got lower 1.0 > upper 0.0"),
    (dict(sample_lower=(0, 0), sample_upper=(0, 1)), "got lower 0.0 >= upper 0.0"),
    (dict(barrier_jacobian="magic"), "barrier_jacobian: got 'magic'"),
])
def test_bad_fields_rejected_when_built(overrides, message):
    with pytest.raises(DescriptionError) as info:
        circle(**overrides)
    assert message in str(info.value)


def test_wrong_jacobian_shape():
    with pytest.raises(DescriptionError, match=r"barrier_jacobian at x = .*got shape \(2, 2\), expected \(1, 2\)"):
        validate_description(circle(barrier_jacobian=lambda t, x, p: np.eye(2)), n_samples=10)


def test_wrong_jacobian_values_named_with_the_point():
    with pytest.raises(DescriptionError, match="expected the central differences"):
        validate_description(circle(barrier_jacobian=lambda t, x, p: np.atleast_2d(2 * x)), n_samples=10)


def test_nan_barrier_at_a_sampled_point():
    def barrier(t, x, p):
        return np.array([1.0 - x @ x if x[0] < 2.0 else np.nan])
    with pytest.raises(DescriptionError, match=r"barrier at x = \[.*\]: got \[nan\], expected finite values"):
        validate_description(circle(barrier=barrier, barrier_jacobian="finite-difference"), n_samples=200)


def test_non_differentiable_barrier_is_caught():
    # |x1| + |x2| >= 1: a kink on the axes; complex step differentiates abs() wrongly
    with pytest.raises(DescriptionError):
        validate_description(circle(barrier=lambda t, x, p: np.array([1.0 - np.abs(x[0]) - np.abs(x[1])])),
                             n_samples=200)


def test_remark_7_infeasible_names_the_worst_point():
    """A pump that can only fill cannot hold the top mark against a symmetric d_bar."""
    system = load_description(TANK)
    system.input_lower = np.array([0.0])
    # the worst point is the top mark itself, h = h_max = 2 (the search reaches B = 0; random samples stop short)
    with pytest.raises(DescriptionError, match=r"Remark 7 feasibility: K_UB\(x\) is empty at x = \[(2|1\.9\d*)\]"):
        validate_description(system, n_samples=200)


def test_unknown_parameter_name():
    with pytest.raises(DescriptionError, match="parameter 'h_mx': got an unknown name"):
        load_description(TANK).build_filter({"h_mx": 3.0})


def test_description_file_without_describe(tmp_path):
    f = tmp_path / "empty.py"
    f.write_text("x = 1\n")
    with pytest.raises(DescriptionError, match="got no function describe"):
        load_description(f)


@pytest.fixture(scope="module")
def tank_fmu(tmp_path_factory):
    return build_controller_fmu(TANK, tmp_path_factory.mktemp("tank"), n_samples=100)


def test_tank_controller_fmu_is_named_from_the_description(tank_fmu):
    assert tank_fmu.name == "TankLevelController.fmu"
    assert validate_fmu(str(tank_fmu)) == []
    with FmuInstance(tank_fmu, "tank") as c:
        for name in ("level", "pump", "pump_nom", "h_max", "h_set", "alpha", "B[1]", "B[2]", "qp_status"):
            c.variable(name)
        assert c.variable("level").causality == "input"
        assert c.variable("pump_nom").causality == "output"      # built-in nominal law
        assert "level below h_max" in c.variable("B[1]").description


def test_tank_closed_loop_safe_and_limits_held(tank_fmu):
    h, n = 1e-3, 6000
    level = 1.0
    b = np.empty((n, 2))
    with FmuInstance(tank_fmu, "tank") as c:
        inp = c.real_port(["level"])
        out = c.real_port(["pump", "pump_nom", "B[1]", "B[2]", "d_hat[1]"])
        status = c.integer_port(["qp_status"])
        for k in range(n):
            inp.values[0] = level
            inp.set()
            c.do_step(k * h, h)
            u, u_nom, b1, b2, d_hat = out.get()
            assert status.get()[0] == 1
            assert -0.5 - 1e-8 <= u <= 0.5 + 1e-8
            b[k] = (b1, b2)
            level += h * (u - 0.2 * np.sqrt(level))
    verdict = safety_verdict(np.arange(n) * h, b)
    assert verdict.safe and verdict.max_barrier > -0.05     # it does approach h_max
    assert d_hat == pytest.approx(-0.2 * np.sqrt(level), abs=0.02)   # identified the outflow


def test_parameter_out_of_range_in_description_check(tmp_path):
    with pytest.raises(Exception) as info:
        FmuInstance(build_controller_fmu(PAPER, tmp_path, n_samples=20), "c", {"c": -1.0})
    assert any("parameter 'c': got -1.0" in line for line in info.value.log)
