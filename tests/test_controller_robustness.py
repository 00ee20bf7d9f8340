"""The controller FMU under bad input and faults, through real FMUs (FMI 2 and FMI 3).

Every case checks the three ways an event must show (the policy is
:mod:`rise_cbf.rise_cbf_fmu.controller_core`'s): a status output (``fault``, ``qp_status``),
an FMI log message with the time and the offending values, and something the harness
detects (a failed ``doStep``, or ``set_start`` raising because the FMU logged an error).
No output is ever NaN, and a refused step leaves the state as it was: the run that
continues after it equals, bit for bit, a run that never saw the bad input.
"""
import math

import numpy as np
import pytest

from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION
from rise_cbf.harness.build.controller import build_controller_fmu
from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance
from rise_cbf.harness.fmi.errors import FmuCallError
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.harness.runs.controller_outputs import CONTROLLER_INTEGERS, CONTROLLER_REALS
from rise_cbf.plants.models.acc import ACC_PLANT
from rise_cbf.scenarios.descriptions.acc import U_MAX
from rise_cbf.plants.models.paper_example import euler_step
from rise_cbf.scenarios.scenario import DESCRIPTIONS_DIR
from rise_cbf.rise_cbf_filter import FilterConfig

from rise_cbf.scenarios.paper_filter import build_paper_filter
H = 1e-3
INPUTS = ["x[1]", "x[2]", "u_nom[1]", "u_nom[2]"]
REALS = list(CONTROLLER_REALS)
INTS = list(CONTROLLER_INTEGERS)
CLASSES = {2: FmuInstance, 3: Fmu3Instance}

SINGULAR = '''
"""A 1-D test system whose drift is NaN for x < -2, raises for x <= -5, and whose
nominal law is NaN for x > 0.5 (to exercise the controller's computed-value checks)."""
import math
import numpy as np
from rise_cbf.rise_cbf_filter.config import FilterConfig
from rise_cbf.rise_cbf_filter.system import SystemDescription


def describe(resources):
    def drift(t, x, p):
        v = float(x[0])
        return np.array([0.0 * math.log(v + 5.0) + (math.nan if v < -2.0 else 0.1)])

    return SystemDescription(
        name="Singular", n=1, m=1, barrier=lambda t, x, p: np.array([x[0] - 1.0]),
        barrier_jacobian=lambda t, x, p: np.array([[1.0]]), config=FilterConfig(), drift=drift,
        nominal=lambda t, x, p: np.array([math.nan if x[0] > 0.5 else 0.5 - x[0]]),
        sample_lower=(-1.0,), sample_upper=(0.4,))
'''


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    out = tmp_path_factory.mktemp("robust")
    singular = out / "singular.py"
    singular.write_text(SINGULAR)
    return {("paper", 2): build_controller_fmu(PAPER_DESCRIPTION, out, n_samples=20),
            ("paper", 3): build_controller_fmu(PAPER_DESCRIPTION, out, n_samples=20, fmi_version=3),
            ("acc", 2): build_controller_fmu(DESCRIPTIONS_DIR / "acc.py", out, n_samples=20),
            ("acc", 3): build_controller_fmu(DESCRIPTIONS_DIR / "acc.py", out, n_samples=20, fmi_version=3),
            ("singular", 2): build_controller_fmu(singular, out, n_samples=20),
            ("singular", 3): build_controller_fmu(singular, out, n_samples=20, fmi_version=3)}


def open_fmu(fmus, system, version, params=None, name="c"):
    return CLASSES[version](fmus[(system, version)], f"{name}{version}", params)


class Loop:
    """The paper's closed loop (explicit Euler plant) around a controller instance.

    The nominal input drives the state to a target circling outside the square, so the
    QP is active in most steps from about t = 0.05 on.
    """

    def __init__(self, c, x0=(0.9, 0.0)):
        self.c = c
        self.inp = c.real_port(INPUTS)
        self.out = c.real_port(REALS)
        self.ints = c.integer_port(INTS)
        self.x = np.array(x0, dtype=float)

    @staticmethod
    def nominal(t, x):
        return 5.0 * (2.0 * np.array([math.cos(t), math.sin(t)]) - x)

    def outputs(self):
        return np.r_[self.out.get(), self.ints.get()]

    def run(self, k0, n, h=H):
        rows = []
        for k in range(k0, k0 + n):
            t = k * h
            self.inp.values[:] = [*self.x, *self.nominal(t, self.x)]
            self.inp.set(t)
            self.c.do_step(t, h)
            rows.append(self.outputs())
            self.x = euler_step(self.x, rows[-1][:2], h)
        return np.array(rows)


def error_lines(c):
    return [line for line in c.log.lines if line.startswith("[error]")]


# --------------------------------------------------------------------------- bad inputs

BAD_INPUTS = [("x[1]", math.nan, 1, "input 'x[1]' is nan at t = 0.05: expected a finite number"),
              ("x[2]", math.inf, 1, "input 'x[2]' is inf at t = 0.05"),
              ("u_nom[1]", -math.inf, 1, "input 'u_nom[1]' is -inf at t = 0.05"),
              ("x[1]", 1e300, 2, "input 'x[1]' is 1e+300 at t = 0.05: expected |x[1]| <= 1e+100"),
              ("u_nom[2]", -1e300, 2, "input 'u_nom[2]' is -1e+300 at t = 0.05: expected |u_nom[2]| <= 1e+100"),
              ("x[2]", 1e50, 6, "expected |b_bar[3]| <= 1e+20"),
              ("u_nom[1]", 1e50, 6, "QP data u_nom[1] = 1e+50 at x = [0."),
              ("x[1]", 1e99, 6, "expected |b_bar[1]| <= 1e+20")]


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("name, value, fault, text", BAD_INPUTS)
def test_bad_input_refuses_the_step_and_changes_nothing(fmus, version, name, value, fault, text):
    with open_fmu(fmus, "paper", version, name="bad") as c, open_fmu(fmus, "paper", version, name="ref") as ref:
        loop, ref_loop = Loop(c), Loop(ref)
        before = loop.run(0, 50)
        np.testing.assert_array_equal(before, ref_loop.run(0, 50))
        loop.inp.values[:] = [*loop.x, *Loop.nominal(0.05, loop.x)]
        loop.inp.values[INPUTS.index(name)] = value
        loop.inp.set()
        with pytest.raises(FmuCallError) as info:
            c.do_step(0.05, H)
        assert info.value.function.endswith("DoStep") and info.value.status == "discard"
        assert any(text in line for line in error_lines(c)), error_lines(c)
        refused = loop.outputs()
        assert refused[-2] == fault                                     # the fault output says why
        np.testing.assert_array_equal(refused[:-2], before[-1][:-2])    # every other output as it was
        assert np.all(np.isfinite(refused))
        # the same step with good inputs, and on: as if the bad input had never come
        after, ref_after = loop.run(50, 50), ref_loop.run(50, 50)
        np.testing.assert_array_equal(after, ref_after)
        assert after[0][-2] == 0 and not np.array_equal(after[0], before[-1])   # outputs do move


@pytest.mark.parametrize("version", [2, 3])
def test_non_finite_drift_nominal_and_exception_in_the_description(fmus, version):
    """A NaN from the description's drift or nominal law, or an exception it raises, is a
    refused step naming the culprit (FMI 3 included, where an exception escaping the
    Python code would leave the instance unusable)."""
    with open_fmu(fmus, "singular", version) as c:
        x = c.real_port(["x[1]"])
        ints = c.integer_port(["fault"])
        u = c.real_port(["u[1]", "u_nom[1]"])
        cases = [(-3.0, 6, "f(t, x), the known drift[1] = nan at x = [-3.0]"),
                 (0.7, 6, "u_nom[1] (the description's nominal law) = nan at x = [0.7]"),
                 (-6.0, 7, "ValueError in the controller step (system description Singular): math domain error")]
        for k, (value, fault, text) in enumerate(cases):
            x.values[:] = [value]
            x.set()
            with pytest.raises(FmuCallError):
                c.do_step(0.0, H)
            assert ints.get()[0] == fault
            assert any(text in line for line in error_lines(c)), error_lines(c)
            assert np.all(np.isfinite(u.get()))
        x.values[:] = [0.0]                      # the instance is still alive and well
        x.set()
        c.do_step(0.0, H)
        assert ints.get()[0] == 0
        np.testing.assert_allclose(u.get(), [0.5, 0.5])


# --------------------------------------------------------------------------- parameters

@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("name, value, text", [
    ("beta", -1.0, "parameter 'beta': got -1.0, expected beta >= 0"),
    ("k_b", 0.0, "parameter 'k_b': got 0.0, expected k_b > 0"),
    ("beta", math.nan, "parameter 'beta': got nan, expected a finite real number"),
    ("d_ub_floor", -0.01, "parameter 'd_ub_floor': got -0.01, expected d_ub_floor >= 0"),
    ("qp_max_iter", 0, "parameter 'qp_max_iter': got 0, expected an integer qp_max_iter >= 1"),
])
def test_bad_parameter_fails_initialization_naming_it(fmus, version, name, value, text):
    with pytest.raises(FmuCallError) as info:
        open_fmu(fmus, "paper", version, {name: value}, name="badinit")
    assert info.value.function.endswith("ExitInitializationMode")
    assert any(text in line for line in info.value.log), info.value.log


@pytest.mark.parametrize("version", [2, 3])
def test_bad_tunable_value_refused_old_value_kept(fmus, version):
    with open_fmu(fmus, "paper", version, name="bad") as c, open_fmu(fmus, "paper", version, name="ref") as ref:
        loop, ref_loop = Loop(c), Loop(ref)
        loop.run(0, 50)
        ref_loop.run(0, 50)
        with pytest.raises(FmuCallError) as info:         # the harness sees the logged error
            c.set_start("beta", -1.0)
        assert info.value.status == "ok, but the FMU logged an error"
        assert "t = 0.05: parameter 'beta': got -1.0, expected beta >= 0: set refused, value 1.5 kept" \
            in error_lines(c)[-1]
        assert c.get_value("beta") == 1.5
        assert loop.ints.get()[INTS.index("fault")] == 3
        loop.inp.values[:] = [*loop.x, *Loop.nominal(0.05, loop.x)]
        loop.inp.set()
        with pytest.raises(FmuCallError) as step:          # the next doStep fails once, not taken
            c.do_step(0.05, H)
        assert step.value.status == "discard"
        assert "doStep at t = 0.05 refused (not taken; retry it): 1 parameter set(s) refused" in error_lines(c)[-1]
        after = loop.run(50, 100)                         # the retry and on: beta = 1.5 throughout
        np.testing.assert_array_equal(after, ref_loop.run(50, 100))
        assert after[0][INTS.index("fault") - len(INTS)] == 0


@pytest.mark.parametrize("version", [2, 3])
def test_tunable_gain_changed_mid_run_acts_from_the_next_step(fmus, version):
    """beta 1.5 -> 6 and k_b 10 -> 5 at t = 0.1: the FMU equals the in-process filter
    changed the same way (and differs from the unchanged run: the change is real)."""
    with open_fmu(fmus, "paper", version) as c, open_fmu(fmus, "paper", version, name="ref") as ref:
        loop, ref_loop = Loop(c), Loop(ref)
        loop.run(0, 100)
        ref_loop.run(0, 100)
        c.set_start("beta", 6.0)
        c.set_start("k_b", 5.0)
        assert c.get_value("beta") == 6.0 and "parameter 'k_b' set to 5.0 (was 10.0)" in c.log.lines[-1]
        changed, unchanged = loop.run(100, 200), ref_loop.run(100, 200)
        assert not np.allclose(changed[:, :2], unchanged[:, :2], atol=1e-6)
    flt = build_paper_filter(FilterConfig(), secondary_model=True)
    x = np.array([0.9, 0.0])
    u = []
    for k in range(300):
        if k == 100:
            flt.set_gains(beta=6.0, k_b=5.0)
        s = flt.step(k * H, x, Loop.nominal(k * H, x), H)
        u.append(s.u)
        x = euler_step(x, s.u, H)
    np.testing.assert_array_equal(changed[:, :2], np.array(u[100:]))


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("name, value", [("mode", "robust"), ("alpha", 3.0), ("bound_form", "theorem"),
                                         ("c", 0.5), ("secondary_model", False), ("qp_max_iter", 5)])
def test_fixed_parameter_set_after_initialization_refused(fmus, version, name, value):
    with open_fmu(fmus, "paper", version) as c:
        loop = Loop(c)
        loop.run(0, 20)
        old = c.get_value(name)
        with pytest.raises(FmuCallError):
            c.set_start(name, value)
        assert f"t = 0.02: parameter '{name}' is fixed: set to {value!r} after initialization refused, " \
               f"value {old!r} kept" in error_lines(c)[-1]
        assert c.get_value(name) == old
        assert loop.ints.get()[INTS.index("fault")] == 3
        with pytest.raises(FmuCallError):
            loop.run(20, 1)
        loop.run(20, 5)                                  # the retry works
        n_errors = len(error_lines(c))
        c.set_start(name, old)                           # its own value: accepted, nothing logged
        assert len(error_lines(c)) == n_errors
        loop.run(25, 5)


# --------------------------------------------------------------------------- the QP

@pytest.mark.parametrize("version", [2, 3])
def test_acc_braking_too_weak_for_the_headway_gain_is_infeasible_and_reported(fmus, version):
    """ACC with k_b = 2 (the description warns: it needs 3.6 m/s^2 > 0.3 g): the QP is
    infeasible at about t = 8.1 s; the relaxed u brakes at the bound, never the nominal.
    Negative control: the scenario's k_b = 0.3 stays optimal throughout."""
    h, n = 5e-3, 1900
    results = {}
    for k_b in (2.0, 0.3):
        c = open_fmu(fmus, "acc", version, {"k_b": k_b}, name=f"acc{k_b}")
        with c:
            inp = c.real_port(["v", "z"])
            out = c.real_port(["accel", "accel_nom", "slack", "qp_residual", "B[1]"])
            ints = c.integer_port(["qp_status", "qp_events", "fault"])
            x = np.array([10.0, 80.0])
            rows, statuses = [], []
            for k in range(n):
                t = k * h
                inp.values[:] = x
                inp.set(t)
                statuses.append(c.do_step(t, h))
                rows.append(np.r_[out.get(), ints.get()])
                x = ACC_PLANT.rk4_step(t, x, out.values[:1], h, ACC_PLANT.params)
        results[k_b] = (np.array(rows), np.array(statuses), list(c.log.lines))   # after close: with terminate
    rows, statuses, log = results[2.0]
    bad = rows[:, 5] == 2                                                # qp_status INFEASIBLE
    assert 20 < bad.sum() < 200 and np.all(rows[~bad, 5] == 1)
    assert 8.0 < np.flatnonzero(bad)[0] * h < 8.3
    assert np.all(rows[bad, 2] > 0.0)                                    # slack > 0
    assert np.all(rows[bad, 0] >= -U_MAX - 1e-8)                         # the input bound is kept hard,
    assert np.sum(np.abs(rows[bad, 0] + U_MAX) > 1e-7) <= 2              # braking at it but when entering/leaving
    assert np.all(np.abs(rows[bad, 0] - rows[bad, 1]) > 1.0)             # not the nominal input
    assert rows[-1, 6] == bad.sum() and np.all(rows[:, 7] == 0)          # qp_events counts each, no fault
    warnings = [line for line in log if "QP infeasible" in line]
    assert warnings[0].startswith("[warning] t = 8.") and "x = [" in warnings[0] and "slack = " in warnings[0]
    assert len(warnings) == 10 and "further events are logged every 1000th" in warnings[-1]
    first = np.flatnonzero(bad)[0] * h
    assert f"{bad.sum()} QP steps were not optimal (infeasible: {bad.sum()}, inaccurate: 0, failed: 0) between " \
           f"t = {first:.6g} and t = " in log[-1]                       # terminate sums up every event
    assert np.all(np.isfinite(rows))
    # FMI 2 can only say OK here (pythonfmu's doStep is a bool); FMI 3 says fmi3Warning
    assert np.all(statuses[bad] == (1 if version == 3 else 0)) and np.all(statuses[~bad] == 0)
    rows, statuses, log = results[0.3]
    assert np.all(rows[:, 5] == 1) and np.all(rows[:, 2] == 0.0) and not any("QP" in line for line in log)


@pytest.mark.parametrize("version", [2, 3])
def test_solver_that_does_not_converge_holds_u_and_fails_the_step(fmus, version):
    """qp_max_iter = 1: OSQP stops before converging, the relaxed QP (5 iterations) too:
    the previous u is held, qp_status = fault = 4, doStep fails. Negative control: the
    default budget solves the same QP to u1 = -k_b (x1 - c) - d_bar = -2.5."""
    for budget, expected in ((1, None), (20000, -2.5)):
        params = {"mode": "robust", "secondary_model": False, "qp_max_iter": budget}
        with open_fmu(fmus, "paper", version, params, name=f"it{budget}") as c:
            inp = c.real_port(INPUTS)
            out = c.real_port(["u[1]", "u[2]", "slack", "qp_residual"])
            ints = c.integer_port(["qp_status", "fault", "qp_events"])
            inp.values[:] = [0.0, 0.0, 0.5, 0.2]          # nominal feasible: u = u_nom, no solver call
            inp.set()
            c.do_step(0.0, H)
            np.testing.assert_array_equal(out.get()[:2], [0.5, 0.2])
            inp.values[:] = [0.95, 0.0, 5.0, 0.0]
            inp.set()
            if expected is None:
                with pytest.raises(FmuCallError) as info:
                    c.do_step(H, H)
                assert info.value.status == "discard"
                u1, u2, slack, residual = out.get()
                assert (u1, u2) == (0.5, 0.2)             # held: neither the nominal nor NaN
                assert slack > 0 and math.isfinite(slack) and math.isfinite(residual)
                assert list(ints.get()) == [4, 4, 1]
                assert "t = 0.001: QP failed (event 1); x = [0.95, 0.0], u_nom = [5.0, 0.0]" in error_lines(c)[-1]
                assert "previous u held and applied" in error_lines(c)[-1]
                inp.values[:] = [0.0, 0.0, 0.1, 0.1]       # the step was taken: the next one follows it
                inp.set()
                c.do_step(2 * H, H)
                assert list(ints.get()) == [1, 0, 1]
            else:
                c.do_step(H, H)
                assert list(ints.get()) == [1, 0, 0]
                np.testing.assert_allclose(out.get()[:2], [expected, 0.0], atol=1e-8)


# --------------------------------------------------------------------------- step size and time

@pytest.mark.parametrize("version", [2, 3])
def test_step_size_that_changes_is_integrated_with_the_h_given(fmus, version):
    """From the outputs alone: x_hat(k+1) = x_hat(k) + h_k (f_hat + u + d_hat + alpha x_tilde)(k)
    and the integral of (6) I = d_hat - k_d x_tilde grows by h_k ((k_d alpha + 1) x_tilde + beta
    dir(x_tilde)). Negative control: the same check with the mean step fails."""
    rng = np.random.default_rng(5)
    steps = rng.uniform(2e-4, 3e-3, 400)
    alpha, k_d, beta = 8.0, 2.0, 1.5
    with open_fmu(fmus, "paper", version) as c:
        loop = Loop(c)
        t, rows, xs = 0.0, [], []
        for h in steps:
            xs.append(loop.x.copy())
            loop.inp.values[:] = [*loop.x, *Loop.nominal(t, loop.x)]
            loop.inp.set()
            c.do_step(t, h)
            rows.append(loop.outputs())
            loop.x = euler_step(loop.x, rows[-1][:2], h)
            t += h
    rows, xs = np.array(rows), np.array(xs)
    assert np.all(rows[:, REALS.index("qp_residual")] <= 1e-8) and np.any(rows[:, INTS.index("n_active") - 4] > 0)
    u, x_hat, d_hat, f_hat = rows[:, 0:2], rows[:, 2:4], rows[:, 4:6], rows[:, 6:8]
    x_tilde = xs - x_hat
    integral = d_hat - k_d * x_tilde
    norms = np.linalg.norm(x_tilde, axis=1, keepdims=True)
    direction = np.divide(x_tilde, norms, out=np.zeros_like(x_tilde), where=norms > 0)
    rate_x = f_hat + u + d_hat + alpha * x_tilde
    rate_i = (k_d * alpha + 1.0) * x_tilde + beta * direction
    for h, tol_ok in ((steps[:-1, None], True), (np.mean(steps), False)):
        err_x = np.max(np.abs(x_hat[1:] - (x_hat[:-1] + h * rate_x[:-1])))
        err_i = np.max(np.abs(integral[1:] - (integral[:-1] + h * rate_i[:-1])))
        assert bool(err_x < 1e-13 and err_i < 1e-12) is tol_ok, (err_x, err_i)


@pytest.mark.parametrize("version", [2, 3])
def test_bad_step_size_or_time_refused(fmus, version):
    with open_fmu(fmus, "paper", version) as c:
        loop = Loop(c)
        loop.run(0, 10)                                   # ends at t = 0.01
        before = loop.outputs()
        cases = [(0.01, 0.0, "step size: got 0.0 at t = 0.01, expected a finite h > 0"),
                 (0.01, -H, "step size: got -0.001"),
                 (0.01, math.nan, "step size: got nan"),
                 (0.015, H, "sample time: got t = 0.015, expected t = 0.01"),
                 (0.0, H, "sample time: got t = 0.0, expected t = 0.01")]
        for t, h, text in cases:
            with pytest.raises(FmuCallError) as info:
                c.do_step(t, h)
            assert info.value.status == "discard"
            assert any(text in line for line in error_lines(c)[-1:]), (text, error_lines(c)[-1])
            refused = loop.outputs()
            assert refused[-2] == 5
            np.testing.assert_array_equal(refused[:-2], before[:-2])
        loop.run(10, 5)                                   # t = 0.01 continues
        assert loop.outputs()[-2] == 0
