"""Short closed loops through the FMUs: safety and identification verdicts, with negative controls.

The spiral reaches the boundary of S at t = 10 s (r = 0.1 t), so 12 s at the paper's
h = 1e-4 is the shortest run in which the constraints matter.
"""
import pytest

from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario, scenario_signals
from rise_cbf.harness.runs.verdicts import gain_verdict
from rise_cbf.plants.plant_model import resolve_model
from rise_cbf.scenarios.library import SCENARIOS
from rise_cbf.rise_cbf_filter.system import load_description

STOP, STEP = 12.0, 1e-4
PAPER = SCENARIOS["paper"]


@pytest.fixture(scope="module")
def runs(paper_scenario_fmus):
    """Two of the paper's cases as ``rise-cbf paper`` runs them (presets of the paper scenario)."""
    out = {}
    for name in ("dnn-rise", "dnn-only"):
        out[name] = run_scenario(PAPER, paper_scenario_fmus, RunOptions(preset=name, stop_time=STOP, step=STEP))
    return out


def test_dnn_rise_is_safe_close_to_the_boundary(runs):
    rec, s = runs["dnn-rise"]
    assert s["completed"] and s["steps"] == 120000
    assert s["safe"] and -0.005 <= s["max_barrier"] <= 0.0
    assert s["qp_failures"] == 0 and s["qp_max_residual"] <= 1e-8


def test_dnn_rise_identifies_the_residual(runs):
    _, s = runs["dnn-rise"]
    assert s["envelope_holds"], s
    assert s["worst_envelope_ratio_to_floor"] <= 1.0 + s["envelope_rtol"]
    assert s["xtilde_bound_met"]
    assert s["dtilde_floor"] < 0.05


def test_negative_control_dnn_only_is_flagged_unsafe(runs):
    _, s = runs["dnn-only"]
    assert not s["safe"] and s["max_barrier"] > 0.0
    assert not s["identified"]          # no observer: d_tilde = d never decays


def test_negative_control_beta_too_small_fails_7(runs):
    rec, s = runs["dnn-rise"]
    d = scenario_signals(load_description(PAPER.description), resolve_model(PAPER.plant_ref), rec,
                         s["description_parameters"])["d"]
    small = gain_verdict(rec.t, d, 8.0, 2.0, beta=0.1)
    large = gain_verdict(rec.t, d, 8.0, 2.0, beta=100.0)
    assert small.gain_condition_met is False and large.gain_condition_met is True
    assert small.beta_required == pytest.approx(small.c1 + small.c2 / 6.0)
