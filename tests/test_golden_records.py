"""The stored in-process records (tests/data/paper_forms_golden.npz) under the
reproducibility contract (docs/developers.md#reproducibility-contract).

The record was made with the code before the sampled-data extension, version 0.1's DNN:
3000 steps of each of the paper's forms (every output) and 1 s of three library scenarios.
The paper's forms must still give it. It was made on another machine, so it is compared
within the tolerances that ``bench/study_reproducibility.py`` measured (tests/contract.py),
not bit for bit; a 1 % change of the method must fail every comparison, and the
portability mode (one ulp in the plants' derivative) must fail an exact one.
"""
from __future__ import annotations

import numpy as np
import pytest

import contract
from golden_records import (GOLDEN, PAPER_COLUMNS, PAPER_FORMS, SCENARIO_WIDTHS, paper_form_rows, scenario_rows,
                            v0_1_resources)
from rise_cbf.rise_cbf_filter.system import load_description
from rise_cbf.scenarios.library import SCENARIOS

TOLERANCES = contract.load_tolerances()["golden"]
PAPER_NAMES = [f"{name}[{i + 1}]" if width > 1 else name for name, width in PAPER_COLUMNS for i in range(width)]


@pytest.mark.record
@pytest.mark.parametrize("name", PAPER_FORMS)
def test_paper_forms_reproduce_version_0_1(name, tmp_path):
    golden = np.load(GOLDEN)[name]
    rows = paper_form_rows(name, v0_1_resources(tmp_path))
    assert contract.record_problems(rows, golden, TOLERANCES[name], PAPER_NAMES) == []


@pytest.mark.record
@pytest.mark.parametrize("scenario", SCENARIO_WIDTHS)
def test_library_scenarios_reproduce_version_0_1(scenario):
    golden = np.load(GOLDEN)[f"scenario-{scenario}"]
    rows = scenario_rows(scenario)
    assert rows.shape[1] == SCENARIO_WIDTHS[scenario]
    assert contract.record_problems(rows, golden, TOLERANCES[f"scenario-{scenario}"]) == []


#: A 1 % change for each paper form: beta where the observer runs, d_bar for the robust bound.
#: The DNN alone has no observer and no active constraint in these 3 s (its record is u = u_nom,
#: B and x_hat: a 1 % change of the DNN's output layer leaves it unchanged, checked below), so
#: its control changes the nominal tracker's gain by 1 %.
CHANGES = {"dnn-rise": {"beta": 1.5 * 1.01}, "rise": {"beta": 6.0 * 1.01}, "theorem": {"beta": 1.5 * 1.01},
           "robust": {"d_bar": 3.0 * 1.01}, "dnn-only": {}}


@pytest.mark.parametrize("name", PAPER_FORMS)
def test_negative_control_a_one_percent_change_fails_the_paper_golden(name, tmp_path):
    golden = np.load(GOLDEN)[name]
    gain = 5.0 * 1.01 if name == "dnn-only" else 5.0
    rows = paper_form_rows(name, v0_1_resources(tmp_path), CHANGES[name], tracker_gain=gain)
    problems = contract.record_problems(rows, golden, TOLERANCES[name], PAPER_NAMES)
    assert problems, name
    print(name, problems[0])


@pytest.mark.parametrize("scenario", SCENARIO_WIDTHS)
def test_negative_control_a_one_percent_beta_fails_the_scenario_golden(scenario):
    beta = load_description(SCENARIOS[scenario].description).config.beta
    rows = scenario_rows(scenario, {"beta": beta * 1.01})
    assert contract.record_problems(rows, np.load(GOLDEN)[f"scenario-{scenario}"],
                                    TOLERANCES[f"scenario-{scenario}"]), scenario


def test_the_dnn_alone_has_no_active_constraint_in_the_golden(tmp_path):
    """Why the DNN-alone control above changes the tracker: with the DNN's output scaled by
    1.01 its record is the same, bit for bit (the QP never activates in these 3 s)."""
    golden = np.load(GOLDEN)["dnn-only"]
    assert np.all(golden[:, 11] == 0.0)   # du_norm: u = u_nom at every step
    scaled = paper_form_rows("dnn-only", v0_1_resources(tmp_path, output_scale=1.01))
    assert np.array_equal(scaled, paper_form_rows("dnn-only", v0_1_resources(tmp_path / "plain")))


def test_the_shipped_dnn_is_not_version_0_1s():
    """The golden really runs on version 0.1's weights: with the shipped (recalibrated) DNN
    the DNN cases are outside the contract."""
    rows = paper_form_rows("dnn-rise")
    assert contract.record_problems(rows, np.load(GOLDEN)["dnn-rise"], TOLERANCES["dnn-rise"], PAPER_NAMES)


@pytest.mark.parametrize("name", ["dnn-rise", "rise", "robust"])
def test_portability_mode_fails_an_exact_comparison_and_passes_the_contract(name, tmp_path, monkeypatch):
    """What the portability mode checks: one ulp in the plant's derivative (as another machine's
    libm would give) changes the record, so a bit-for-bit comparison with a record made on
    another machine fails; the contract's comparison passes."""
    import rise_cbf.plants.numeric_perturbation as perturbation

    golden = np.load(GOLDEN)[name]
    monkeypatch.setattr(perturbation, "ULPS", 1)
    rows = paper_form_rows(name, v0_1_resources(tmp_path))
    assert not np.array_equal(rows, golden)
    assert contract.record_problems(rows, golden, TOLERANCES[name], PAPER_NAMES) == []
