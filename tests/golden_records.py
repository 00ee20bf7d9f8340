"""How the stored in-process records of ``tests/data/paper_forms_golden.npz`` are made.

The golden test (``test_sampled_bound.py``) and the reproducibility study
(``bench/study_reproducibility.py``) compute them with these functions, so the study
measures exactly what the test compares.

* ``paper_form_rows``: 3000 steps (h = 1e-3) of the paper's filter in one of its forms,
  with version 0.1's DNN, every output of every step (recorded before the sampled-data
  extension; the paper's forms must still give it).
* ``scenario_rows``: 1 s of a library scenario's in-process loop
  (:func:`rise_cbf.scenarios.closed_loop.simulate_scenario`).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from rise_cbf.plants.models.paper_example import euler_step, nominal_tracker
from rise_cbf.rise_cbf_filter.system import load_description
from rise_cbf.scenarios.closed_loop import simulate_scenario
from rise_cbf.scenarios.library import SCENARIOS

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "descriptions" / "paper.py"
GOLDEN = Path(__file__).parent / "data" / "paper_forms_golden.npz"
#: The DNN of version 0.1 (noise mean 0.5), with which GOLDEN was recorded: the golden test
#: pins the code independently of the shipped DNN's calibration.
WEIGHTS_V0_1 = Path(__file__).parent / "data" / "secondary_model_v0_1.npz"

#: The paper's forms in GOLDEN: name -> (mode, secondary model, beta, bound form).
PAPER_FORMS = {"dnn-rise": ("rise", True, 1.5, "floored"), "rise": ("rise", False, 6.0, "floored"),
               "theorem": ("rise", True, 1.5, "theorem"), "robust": ("robust", False, 6.0, "floored"),
               "dnn-only": ("model", True, 1.5, "floored")}
#: The columns of a paper-form row (widths for the paper's 2 states and 4 barriers).
PAPER_COLUMNS = (("u", 2), ("x_hat", 2), ("d_hat", 2), ("d_ub", 1), ("b", 4), ("du_norm", 1), ("residual", 1),
                 ("x_tilde_norm", 1))
#: The library scenarios in GOLDEN (key ``scenario-<name>``) and their row widths.
SCENARIO_WIDTHS = {"acc": 7, "robot": 8, "pendulum": 8}


def paper_filter(resources=None, **changes):
    """The paper's filter from its description, with FilterConfig fields changed."""
    system = load_description(PAPER, resources)
    secondary = changes.pop("secondary_model", True)
    cfg = dataclasses.replace(system.config, **changes)
    return system.build_filter({"secondary_model": secondary}, cfg)


def v0_1_resources(folder: Path, output_scale: float = 1.0) -> Path:
    """A resources folder holding version 0.1's DNN where the paper's description looks
    (``output_scale`` scales its output layer: a changed DNN, for a negative control)."""
    data = folder / "rise_cbf" / "rise_cbf_filter" / "data"
    data.mkdir(parents=True, exist_ok=True)
    if output_scale == 1.0:
        (data / "secondary_model.npz").write_bytes(WEIGHTS_V0_1.read_bytes())
        return folder
    with np.load(WEIGHTS_V0_1, allow_pickle=False) as weights:
        arrays = {k: weights[k] for k in weights.files}
    arrays["W4"], arrays["b4"] = arrays["W4"] * output_scale, arrays["b4"] * output_scale
    np.savez(data / "secondary_model.npz", **arrays)
    return folder


def paper_form_rows(name: str, resources=None, changes=None, tracker_gain: float = 5.0) -> np.ndarray:
    """The record of one paper form: shape (3000, 14), columns :data:`PAPER_COLUMNS`.

    Parameters
    ----------
    name : str
        A key of :data:`PAPER_FORMS`.
    resources : Path, optional
        Where the description finds its DNN (:func:`v0_1_resources` for the golden's).
    changes : dict, optional
        FilterConfig fields changed on top of the form's (the golden's negative controls).
    tracker_gain : float
        The nominal tracker's K (5 in the record).
    """
    mode, secondary, beta, form = PAPER_FORMS[name]
    fields = dict(mode=mode, beta=beta, bound_form=form, secondary_model=secondary)
    fields.update(changes or {})
    filt = paper_filter(resources, **fields)
    x, h, rows = np.array([0.3, -0.2]), 1e-3, []
    for k in range(3000):
        t = k * h
        st = filt.step(t, x, nominal_tracker(t, x, tracker_gain), h)
        rows.append(np.r_[st.u, st.x_hat, st.d_hat, st.d_ub, st.b, st.du_norm, st.residual, st.x_tilde_norm])
        x = euler_step(x, st.u, h)
    return np.array(rows)


def scenario_rows(name: str, overrides=None) -> np.ndarray:
    """The record of 1 s of a library scenario: x, u, d_hat, ||x_tilde||, B per step
    (``overrides``: controller parameters changed, for the negative controls)."""
    rec = simulate_scenario(SCENARIOS[name], overrides, stop_time=1.0)
    return np.c_[rec.x, rec.u, rec.d_hat, rec.x_tilde_norm, rec.b]


def all_records(folder: Path) -> dict:
    """Every record of GOLDEN, recomputed here: ``{key: rows}``, keys as in GOLDEN."""
    resources = v0_1_resources(Path(folder))
    records = {name: paper_form_rows(name, resources) for name in PAPER_FORMS}
    records.update({f"scenario-{name}": scenario_rows(name) for name in SCENARIO_WIDTHS})
    return records
