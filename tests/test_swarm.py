"""The swarm scenario at N = 5 agents (the library's has 20; the large N are in bench/bench_swarm.py).

The description's vectorized barrier and Jacobian; Remark 7's refusals; the closed loop in
process (no collision, the wind identified) against its negative control (the nominal law
alone collides, flagged unsafe); the relaxed QP by DAQP's Newton path against OSQP's lifted
one; and one run through real FMUs with the swarm's verdicts and plot.
"""
from __future__ import annotations

import functools
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from rise_cbf.harness.runs.plot_swarm import plot_swarm
from rise_cbf.harness.runs.scenario_run import RunOptions, build_scenario_fmus, run_scenario
from rise_cbf.harness.runs.swarm_verdicts import collision_verdict, nominal_alone, pairwise_distances
from rise_cbf.harness.runs.verdicts import identification_verdict, safety_verdict
from rise_cbf.plants.plant_model import resolve_model
from rise_cbf.rise_cbf_filter.config import ConfigError
from rise_cbf.rise_cbf_filter.qp import QPStatus, SafetyQP
from rise_cbf.rise_cbf_filter.system import central_difference_jacobian, load_description
from rise_cbf.scenarios.closed_loop import simulate_scenario
from rise_cbf.scenarios.library import RUNNABLE
from rise_cbf.scenarios.swarm import swarm_scenario, write_swarm_description

AGENTS = 5


@pytest.fixture(scope="module")
def swarm5(tmp_path_factory):
    scenario = swarm_scenario(AGENTS, tmp_path_factory.mktemp("swarm5"), stop_time=4.5)
    return scenario, load_description(scenario.description), resolve_model(scenario.plant_ref)


@functools.lru_cache(maxsize=None)
def _closed_loop(path_text: str, stop: float):
    scenario = swarm_scenario(AGENTS, Path(path_text).parent, stop_time=stop)
    return simulate_scenario(scenario)


def test_library_swarm_has_twenty_agents_and_every_pair():
    scenario = RUNNABLE["swarm"]
    system = load_description(scenario.description)
    assert (system.n, system.m) == (40, 40) and scenario.kind == "swarm"
    b = system.barrier_value(np.asarray(scenario.x0), system.params)
    assert b.shape == (20 * 19 // 2 + 40,) and np.all(b <= 0.0)
    assert len(system.barrier_names) == len(b) and system.barrier_names[0].startswith("pair 1-2")


def test_vectorized_jacobian_is_the_derivative(swarm5):
    _, system, _ = swarm5
    x = np.random.default_rng(3).uniform(-4.0, 4.0, 2 * AGENTS)
    jac = system.jacobian(x, system.params)
    fd = central_difference_jacobian(lambda z: system.barrier_value(z, system.params), x)
    assert jac.shape == (AGENTS * (AGENTS - 1) // 2 + 2 * AGENTS, 2 * AGENTS)
    assert np.max(np.abs(jac - fd)) < 1e-6
    assert np.all(np.count_nonzero(jac[:10], axis=1) == 4)  # each pair row: 4 nonzeros


@pytest.mark.parametrize("params, match", [
    ({"circle": 0.3}, r"'circle': got 0.3, expected a start circle on which 5 agents are at least r0 = 0.5 apart"),
    ({"circle": 6.0}, r"'circle': got 6.0, expected a start circle inside the arena"),
])
def test_infeasible_configuration_is_refused_with_the_reason(swarm5, params, match):
    _, system, _ = swarm5
    with pytest.raises(ConfigError, match=match):
        system.bound_params(params)
        system.build_filter(params)


def test_remark7_refuses_a_d_bar_the_box_cannot_beat(swarm5):
    spec = importlib.util.spec_from_file_location("swarm5_description", swarm5[0].description)
    desc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(desc)
    assert desc.remark7_limits(0.2)["pair_ok"] and desc.remark7_limits(0.2)["longest_chain"] == 10
    with pytest.raises(ConfigError, match=r"'d_bar': got 2.5, expected d_bar <= u_max / sqrt\(2\) = 2.121 \(Remark 7: a pair touching along an axis"):
        desc.check_configuration(AGENTS, dict(desc.PARAMS), d_bar=2.5)


def test_closed_loop_avoids_collisions_and_identifies_the_wind(swarm5):
    scenario, system, plant = swarm5
    rec = _closed_loop(str(scenario.description), 4.5)
    r0 = system.params["radius"]
    verdict = collision_verdict(rec.t, rec.x, AGENTS, r0)
    assert verdict.collision_free and r0 < verdict.min_distance < r0 + 0.1, verdict  # the filter was needed
    assert safety_verdict(rec.t, rec.b).safe
    ident = identification_verdict(rec.t, rec.d_tilde, rec.x_tilde_norm, rec.config.rate)
    assert ident.identified, ident
    # negative control: the nominal law alone drives the agents through each other
    t0, x0 = nominal_alone(plant, system, rec.x[0], 4.5, scenario.step, system.params, {})
    alone = collision_verdict(t0, x0, AGENTS, r0)
    assert not alone.collision_free and alone.min_distance < 0.5 * r0, alone
    b_alone = np.array([system.barrier_value(x, system.params) for x in x0[::10]])
    assert not safety_verdict(t0[::10], b_alone).safe


def _infeasible_swarm_qp(seed: int, k_rows: int = 0):
    """QP data of 5 crowded agents whose barrier rows cannot all be met in the box."""
    rng = np.random.default_rng(seed)
    pos = np.array([[0.0, 0.0], [0.52, 0.0], [0.0, 0.52], [0.52, 0.52], [1.04, 0.1]]) + rng.uniform(-0.01, 0.01, (5, 2))
    iu, ju = np.triu_indices(5, 1)
    e = pos[iu] - pos[ju]
    jac = np.zeros((10, 10))
    rows = np.arange(10)
    jac[rows, 2 * iu], jac[rows, 2 * iu + 1] = -2 * e[:, 0], -2 * e[:, 1]
    jac[rows, 2 * ju], jac[rows, 2 * ju + 1] = 2 * e[:, 0], 2 * e[:, 1]
    b_bar = -4.0 * (0.25 - np.sum(e * e, axis=1)) - 2.5 * np.linalg.norm(jac, axis=1)
    a_u = rng.standard_normal((k_rows, 10))
    return jac, b_bar, rng.uniform(-1, 1, 10), a_u, np.ones(k_rows)


@pytest.mark.parametrize("seed, k_rows", [(0, 0), (1, 0), (2, 3)])
def test_relaxed_qp_by_newton_matches_osqp_lifted(seed, k_rows):
    jac, b_bar, u_nom, a_u, b_u = _infeasible_swarm_qp(seed, k_rows)
    lo, hi = -np.ones(10), np.ones(10)
    results = {}
    for solver in ("daqp", "osqp"):
        qp = SafetyQP(m=10, r=10, k=k_rows, box=True, solver=solver)
        results[solver] = qp.solve(u_nom, jac, b_bar, a_u if k_rows else None, b_u if k_rows else None, lo, hi)
    fast, ref = results["daqp"], results["osqp"]
    assert fast.status == ref.status == QPStatus.INFEASIBLE
    assert np.max(np.abs(fast.u - ref.u)) < 1e-6, (fast.u, ref.u)
    assert fast.slack > 0.1 and abs(fast.slack - ref.slack) < 1e-6
    assert abs(fast.residual - ref.residual) < 1e-6
    # the input rows stay hard in both
    assert np.all(fast.u <= hi + 1e-9) and np.all(fast.u >= lo - 1e-9)
    if k_rows:
        assert np.all(a_u @ fast.u <= b_u + 1e-8)


def test_swarm_through_fmus_has_its_verdicts_and_plot(swarm5, tmp_path):
    # 4 s (the agents meet near the centre at about 3 s) at a coarser step than the scenario's
    scenario = swarm_scenario(AGENTS, swarm5[0].description.parent, stop_time=4.0, step=1e-2)
    fmus = build_scenario_fmus(scenario, tmp_path / "fmus", 2)
    record, summary = run_scenario(scenario, fmus, RunOptions(fmi=2))
    assert summary["completed"] and summary["agents"] == AGENTS
    assert summary["collision_free"] and summary["min_distance"] >= summary["r0"] == 0.5
    assert summary["unfiltered_collides"] and summary["unfiltered_min_distance"] < 0.5  # the negative control
    assert summary["remark7_holds"] and summary["remark7_min_margin"] > 0.0
    x = np.stack([record.column(f"plant.{v}") for v in swarm5[1].state_names], axis=1)
    d, _, _ = pairwise_distances(x, AGENTS)
    assert abs(d.min() - summary["min_distance"]) < 1e-12
    path = plot_swarm(record.t, x, summary, tmp_path / "swarm.png", arena=5.0, r0=0.5)
    assert path.stat().st_size > 10000


# --- the native backend: numpy's vectorized idioms trace -------------------------------------
def test_vectorized_swarm_description_traces_natively(tmp_path):
    from rise_cbf.native_controller.generate import trace_system

    system = load_description(write_swarm_description(3, tmp_path))  # 3 agents: 3 pairs + 6 arena rows
    traced = trace_system(system)  # verify_trace inside: every function against the Python callbacks
    x = np.random.default_rng(5).uniform(-4.0, 4.0, 6)
    p = [system.params[k] for k in traced.real_params]
    jac = np.array(traced.functions["J", 0](0.0, x, p)).reshape(9, 6)  # row-major
    assert np.max(np.abs(jac - system.jacobian(x, system.params))) < 1e-12
    nom = np.array(traced.functions["NOM", 0](0.0, x, p)).ravel()
    assert np.max(np.abs(nom - system.nominal(0.0, x, system.params))) < 1e-12


def test_an_idiom_the_tracer_cannot_follow_is_named_with_the_alternative(tmp_path):
    from rise_cbf.native_controller.generate import TraceError, trace_system

    path = tmp_path / "norms.py"
    path.write_text(
        "import numpy as np\n"
        "from rise_cbf.rise_cbf_filter.config import FilterConfig\n"
        "from rise_cbf.rise_cbf_filter.system import SystemDescription\n\n"
        "def describe(resources):\n"
        "    def barrier(t, x, p):\n"
        "        pos = x.reshape(2, 2)\n"
        "        return np.array([0.25 - np.sum(np.maximum(pos[0] - pos[1], 0.0) ** 2)])\n"
        "    def jacobian(t, x, p):\n"
        "        e = x[:2] - x[2:]\n"
        "        jac = np.zeros((1, 4))\n"
        "        jac[0, :2], jac[0, 2:] = -2.0 * e, 2.0 * e\n"
        "        return jac\n"
        "    return SystemDescription(name='Norms', n=4, m=4, barrier=barrier, barrier_jacobian=jacobian,\n"
        "                             config=FilterConfig(), sample_lower=(-1.0,) * 4, sample_upper=(1.0,) * 4)\n")
    with pytest.raises(TraceError, match=r"cannot trace barrier B\(t, x, params\) with CasADi SX symbols: a Python "
                                         r"branch on a traced value.*docs/native_controller.md, section "
                                         r"'Vectorized descriptions'"):
        trace_system(load_description(path))


def test_run_and_matrix_accept_the_swarm():
    from rise_cbf.harness.commands import matrix, run

    # the names `rise-cbf run` and `rise-cbf matrix` accept (the matrix's default: all of them)
    assert "swarm" in run.SCENARIOS and "swarm" in matrix.SCENARIOS
    assert run.SCENARIOS["swarm"] is RUNNABLE["swarm"]
