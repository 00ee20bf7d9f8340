"""The plant library: every plant's ground truth against its description, d_bar, validation,
short in-process closed loops (safe in 'rise', negative controls flagged), broken
descriptions, and the linear factories.

The closed loops are pure numpy (:mod:`rise_cbf.scenarios.closed_loop`): the description's filter and
nominal law, the plant integrated by RK4 at the scenario's step. Horizons are shortened
where the constraint is already active well before the scenario's stop time.
"""
from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from rise_cbf.harness.runs.verdicts import identification_verdict, qp_health, safety_verdict
from rise_cbf.scenarios.closed_loop import ClosedLoopRecord, resolve_plant, simulate, simulate_scenario, split_overrides
from rise_cbf.scenarios.library import EXPECTED_FLAGS, SCENARIOS
from rise_cbf.rise_cbf_filter.config import FilterConfig
from rise_cbf.rise_cbf_filter.system import DescriptionError, load_description, sample_safe_set, validate_description

LIBRARY = ("acc", "robot", "timevarying", "linear", "pendulum")
ALL = ("paper",) + LIBRARY

#: Test horizons (s): each still has the constraint active for a good part of the run.
HORIZON = {"acc": 40.0, "robot": 7.0, "timevarying": 6.0, "linear": 8.0, "pendulum": 4.5}

#: Description parameters under which the plant's ground truth is the description's d
#: (the paper's plant reports f_k itself, the residual when the DNN is off).
GROUND_TRUTH_PARAMS = {"paper": {"secondary_model": False}}

NEGATIVE_CASES = [(name, label) for name in LIBRARY for label in SCENARIOS[name].negative_controls]


@functools.lru_cache(maxsize=None)
def _loaded(name):
    scenario = SCENARIOS[name]
    return resolve_plant(scenario.plant_ref), load_description(scenario.description)


@functools.lru_cache(maxsize=None)
def _run(name: str, label: str = "rise") -> ClosedLoopRecord:
    scenario = SCENARIOS[name]
    overrides = {} if label == "rise" else scenario.negative_controls[label]
    return simulate_scenario(scenario, overrides, stop_time=HORIZON[name])


def _random_inputs(system, rng, count):
    lo = np.where(np.isfinite(system.input_lower), system.input_lower, -10.0)
    hi = np.where(np.isfinite(system.input_upper), system.input_upper, 10.0)
    return rng.uniform(lo, hi, size=(count, system.m))


# --- scenario records --------------------------------------------------------------
def test_library_has_every_scenario():
    assert set(SCENARIOS) == set(ALL), f"got {sorted(SCENARIOS)}, expected {sorted(ALL)}"
    paper = SCENARIOS["paper"]
    assert (paper.stop_time, paper.step) == (50.0, 1e-4)
    assert paper.plant_ref == "rise_cbf.plants.models.paper:PAPER_PLANT" and paper.description.name == "paper.py"


@pytest.mark.parametrize("name", ALL)
def test_scenario_is_consistent(name):
    scenario = SCENARIOS[name]
    plant, system = _loaded(name)
    assert scenario.name == name and scenario.summary
    assert scenario.stop_time > 0 and 0 < scenario.step < scenario.stop_time
    assert (system.n, system.m) == (plant.n, plant.m)
    assert list(system.state_names) == list(plant.state_names), "controller inputs must match plant outputs"
    assert list(system.input_names) == list(plant.input_names)
    if name != "paper":
        assert system.nominal is not None, "a library scenario's nominal is the description's built-in law"
    x0 = np.array(scenario.x0 if scenario.x0 is not None else plant.x0, dtype=float)
    assert np.all(system.barrier_value(x0, system.params) <= 0.0), f"x0 = {x0} is outside S"
    assert all(isinstance(v, float) for v in plant.params.values()), "plant parameters are FMU Reals"
    reserved = {"alpha", "k_d", "beta", "d_bar", "d_ub_floor", "k_b", "mode", "bound_form"}
    assert not reserved & set(system.params), "description parameters must not shadow the gains"
    for label, overrides in scenario.negative_controls.items():
        assert label in EXPECTED_FLAGS, f"negative control {label!r}: expected one of {sorted(EXPECTED_FLAGS)}"
        cfg, params = split_overrides(system, overrides)
        assert isinstance(cfg, FilterConfig)
        system.bound_params(params)


# --- ground truth, d_bar, validation --------------------------------------------------
@pytest.mark.parametrize("name", ALL)
def test_disturbance_is_dynamics_minus_known_part(name):
    plant, system = _loaded(name)
    p = system.bound_params(GROUND_TRUTH_PARAMS.get(name))
    rng = np.random.default_rng(1)
    xs = rng.uniform(system.sample_lower - 1.0, system.sample_upper + 1.0, size=(200, system.n))
    us = _random_inputs(system, rng, 200)
    ts = rng.uniform(0.0, 20.0, size=200)
    for t, x, u in zip(ts, xs, us):
        known = system.known_drift(t, x, p) + system.gain(t, x, p) @ u
        residual = plant.dynamics(t, x, u, plant.params) - known
        truth = plant.disturbance(t, x, u, plant.params)
        np.testing.assert_allclose(residual, truth, rtol=0, atol=1e-12,
                                   err_msg=f"{name}: dynamics - (f + g u) != disturbance at x = {x}, u = {u}")


@pytest.mark.parametrize("name", ALL)
def test_d_bar_bounds_the_unknown_part_on_S(name):
    plant, system = _loaded(name)
    p = system.params  # the description as deployed (the paper: with its DNN)
    samples = sample_safe_set(system, p, 2000, seed=3)
    u = np.zeros(system.m)
    d = np.array([plant.dynamics(0.0, x, u, plant.params) - system.known_drift(0.0, x, p) - system.gain(0.0, x, p) @ u
                  for x in samples])
    if name == "paper":
        # the calibrated DNN's residual is about -2.5 per component (docs/secondary_model.md):
        # each component stays below d_bar, which is what chi uses for the box barriers
        # (grad B_i = +-e_j), its norm (3.6) does not
        worst = float(np.max(np.abs(d)))
        assert 2.4 < worst <= system.config.d_bar, f"paper: got max |d_j| = {worst:.4g} on S, expected <= d_bar"
        assert np.max(np.linalg.norm(d, axis=1)) > system.config.d_bar  # the stated caveat, so it is not lost
        return
    worst = float(np.max(np.linalg.norm(d, axis=1)))
    assert worst <= system.config.d_bar, f"{name}: got max ||d|| = {worst:.4g} on S, expected <= d_bar"


def test_acc_d_bar_covers_the_operating_region_beyond_the_sample_box():
    from rise_cbf.scenarios.descriptions.acc import V_MAX_OPERATING

    plant, system = _loaded("acc")
    wide = dataclasses.replace(system, sample_upper=(V_MAX_OPERATING, 300.0))
    samples = sample_safe_set(wide, system.params, 2000, seed=4)
    assert samples[:, 0].max() > 0.95 * V_MAX_OPERATING
    d = np.array([plant.disturbance(0.0, x, np.zeros(1), plant.params) for x in samples])
    worst = float(np.max(np.linalg.norm(d, axis=1)))
    assert worst <= system.config.d_bar, f"got max ||d|| = {worst:.4g} for v <= {V_MAX_OPERATING}, expected <= d_bar"


@pytest.mark.parametrize("name", ALL)
def test_description_validates_with_a_positive_remark7_margin(name):
    _, system = _loaded(name)
    report = validate_description(system, n_samples=300)
    assert report.jacobian_max_error <= 1e-6
    assert report.feasibility_margin > 0.1, f"{name}: Remark 7 margin {report.feasibility_margin:.4g}"


# --- closed loops -------------------------------------------------------------------------
@pytest.mark.parametrize("name", LIBRARY)
def test_rise_closed_loop_is_safe_with_the_constraint_active(name):
    rec = _run(name)
    _, system = _loaded(name)
    v = safety_verdict(rec.t, rec.b)
    assert v.safe and v.max_barrier <= 0.0, f"{name}: got max B = {v.max_barrier:.4g}, expected <= 0"
    assert v.max_barrier > -0.1, f"{name}: got max B = {v.max_barrier:.4g}, expected the constraint to become active"
    health = qp_health(rec.status, rec.residual, rec.slack)
    assert health.qp_failures == 0 and health.max_slack == 0.0, health
    assert np.all(rec.u >= system.input_lower - 1e-9) and np.all(rec.u <= system.input_upper + 1e-9)
    ident = identification_verdict(rec.t, rec.d_tilde, rec.x_tilde_norm, rec.config.rate)
    assert ident.identified, f"{name}: d_tilde floor {ident.dtilde_floor:.4g}, settle {ident.settle_time}"


def test_acc_input_bound_is_active_and_remark7_holds_along_the_run():
    rec = _run("acc")
    _, system = _loaded("acc")
    p, cfg = system.params, system.config
    assert np.any(np.isclose(rec.u[:, 0], system.input_upper[0])), "the acceleration bound must become active"
    v, z = rec.x[:, 0], rec.x[:, 1]
    u_max = system.input_upper[0]
    # K_UB(x) nonempty with u = -u_max: -T_h u_max - (v_lead - v) + d_bar ||grad B|| <= k_b (z - T_h v)
    lhs = -p["headway"] * u_max - (p["v_lead"] - v) + cfg.d_bar * np.hypot(p["headway"], 1.0)
    margin = cfg.k_b * (z - p["headway"] * v) - lhs
    assert margin.min() > 0.0, f"Remark 7 fails along the run: min margin {margin.min():.4g}"


@pytest.mark.parametrize("name,label", NEGATIVE_CASES)
def test_negative_control_is_flagged(name, label):
    rec = _run(name, label)
    flag = EXPECTED_FLAGS[label]
    v = safety_verdict(rec.t, rec.b)
    if flag == "unsafe":
        assert not v.safe and v.max_barrier > 0.0, f"{name}/{label}: got max B = {v.max_barrier:.4g}, expected > 0"
    elif flag == "unidentified":
        ident = identification_verdict(rec.t, rec.d_tilde, rec.x_tilde_norm, rec.config.rate)
        assert not ident.identified and ident.dtilde_floor > 2.0 * ident.tolerance, ident
    else:
        rise_rec = _run(name)
        rise = safety_verdict(rise_rec.t, rise_rec.b)
        assert v.safe, f"{name}/{label}: the robust filter must stay safe, got max B = {v.max_barrier:.4g}"
        bound = min(rise.max_barrier - 0.05, 5.0 * rise.max_barrier)
        assert v.max_barrier <= bound, (f"{name}/{label}: got max B = {v.max_barrier:.4g}, expected <= {bound:.4g} "
                                       f"(rise: {rise.max_barrier:.4g})")


# --- broken descriptions -------------------------------------------------------------------
def test_wrong_jacobian_is_rejected():
    _, system = _loaded("robot")
    broken = dataclasses.replace(system, barrier_jacobian=lambda t, x, p: np.array([[2.0 * x[0], 2.0 * x[1]]]))
    with pytest.raises(DescriptionError, match="barrier Jacobian.*central differences"):
        validate_description(broken, n_samples=50)


def test_nan_barrier_inside_S_is_rejected():
    _, system = _loaded("timevarying")

    def barrier(t, x, p):
        b = system.barrier(t, x, p)
        return b + (np.nan if x[1] > 10.0 else 0.0)

    broken = dataclasses.replace(system, barrier=barrier, barrier_jacobian="finite-difference")
    with pytest.raises(DescriptionError, match="barrier at x = .*expected finite values"):
        validate_description(broken, n_samples=300)


def test_infeasible_input_bounds_are_rejected_by_remark7():
    _, system = _loaded("acc")
    broken = dataclasses.replace(system, input_lower=(-0.01,), input_upper=(0.01,))
    with pytest.raises(DescriptionError, match="Remark 7 feasibility: K_UB\\(x\\) is empty"):
        validate_description(broken, n_samples=100)


# --- the linear factories -----------------------------------------------------------------
def test_linear_factories_accept_a_user_state_space():
    import control

    from rise_cbf.plants.models.linear import make_linear_plant
    from rise_cbf.scenarios.linear_description import ecbf_position_rows, make_linear_description

    sys = control.ss([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.eye(2), np.zeros((2, 1)))  # double integrator

    def drag(t, x, params):
        return np.array([0.0, -params["c"] * x[1] * abs(x[1])])

    plant = make_linear_plant(sys, drag, name="DoubleIntegrator", params={"c": 0.1})
    rows, offsets = ecbf_position_rows(2, 0, 1, k=1.0, limit=2.0)
    system = make_linear_description(sys, np.eye(2), 1.0, rows, offsets, x_ref=(3.0, 0.0), d_bar=0.5,
                                     sample_lower=(-2.0, -4.0), sample_upper=(2.0, 4.0),
                                     config=FilterConfig(alpha=16.0, beta=0.5, k_b=2.0), name="DoubleIntegrator")
    x, u = np.array([0.5, -1.0]), np.array([0.3])
    # drag -c x2 |x2| = +0.1 at x2 = -1
    np.testing.assert_allclose(plant.dynamics(0.0, x, u, plant.params), [-1.0, 0.3 + 0.1])
    np.testing.assert_allclose(system.nominal(0.0, np.zeros(2), {}), -system.lqr_gain @ np.array([-3.0, 0.0]))
    assert validate_description(system, n_samples=100).feasibility_margin > 0.0
    rec = simulate(plant, system, (0.0, 0.0), 6.0, 1e-3)
    assert safety_verdict(rec.t, rec.b).safe and rec.x[:, 0].max() <= 2.0
    with pytest.raises(DescriptionError, match="relative degree one"):
        make_linear_description(sys, np.eye(2), 1.0, [[1.0, 0.0]], [2.0], (3.0, 0.0), 0.5, (-2, -4), (2, 4))
    with pytest.raises(ValueError, match="continuous-time"):
        make_linear_plant(control.c2d(sys, 0.1), drag, params={"c": 0.1})
    with pytest.raises(ValueError, match="model_error at x0"):
        make_linear_plant(sys, lambda t, x, p: np.zeros(3))
