"""The paper loop with no Python FMU: native tracker + native controller + native plant.

Run through the harness exactly like the Python FMUs (rise_cbf.harness.runs.scenario_run.run_scenario,
the 'rise' preset, 2 s at h = 1e-4): the verdicts must be the Python FMUs' and the figures
agree under the reproducibility contract (docs/developers.md#reproducibility-contract): a
native build against the Python one differs like another machine (another libm and order of
operations), so each figure stays within the tolerance measured for this run across machines
and backends (``bench/study_reproducibility.py``, part ``paper2fine``); the last ||d_tilde||
sample and the time of max B follow the sign term's chatter and are compared through their
verdicts only.
"""
from __future__ import annotations

import shutil

import pytest


import contract

pytest.importorskip("casadi")
if shutil.which("gcc") is None and shutil.which("cc") is None:
    pytest.skip("no C compiler", allow_module_level=True)

from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION, build_all  # noqa: E402
from rise_cbf.harness.build.native_controller import build_native_controller  # noqa: E402
from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker  # noqa: E402
from rise_cbf.harness.fmi.output_timing import fmu_outputs_are_sampled  # noqa: E402
from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario  # noqa: E402
from rise_cbf.scenarios.library import SCENARIOS  # noqa: E402

#: Verdicts (booleans and counts) that must be equal (the C loop against the Python loop).
VERDICTS = contract.VERDICT_KEYS
#: Figures: within the same run on one machine, the C loop gives the Python loop's bit for bit.
FIGURES = contract.FIGURE_KEYS + contract.CHATTER_KEYS


def native_paper_fmus(out_dir):
    """The paper's FMUs, all native (FMI 2 co-simulation, no Python at run time)."""
    controller = build_native_controller(PAPER_DESCRIPTION, out_dir)
    assert fmu_outputs_are_sampled(controller)  # kept from the Python FMU's model description
    return {"controller": controller,
            "plant": build_native_plant(SCENARIOS["paper"].plant_ref, out_dir),
            "tracker": build_native_tracker(out_dir)}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return {"python": build_all(tmp_path_factory.mktemp("fmus")), "native": native_paper_fmus(tmp_path_factory.mktemp("fmus"))}


def test_native_fmus_need_no_python(fmus):
    import zipfile

    for role, path in fmus["native"].items():
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            xml = z.read("modelDescription.xml").decode()
        assert not any(n.startswith("resources/") and n.endswith(".py") for n in names), role
        assert 'needsExecutionTool="false"' in xml, role
        assert "RuntimeRequirements" not in xml, role
    assert fmu_outputs_are_sampled(fmus["native"]["controller"])
    assert fmu_outputs_are_sampled(fmus["native"]["tracker"])
    assert not fmu_outputs_are_sampled(fmus["native"]["plant"])


@pytest.mark.record
@pytest.mark.parametrize("preset", ["rise"])
def test_all_native_paper_loop_verdicts(fmus, preset):
    options = RunOptions(preset=preset, stop_time=2.0, step=1e-4)
    _, py = run_scenario(SCENARIOS["paper"], fmus["python"], options)
    _, nat = run_scenario(SCENARIOS["paper"], fmus["native"], options)
    assert py["completed"] and nat["completed"]
    worst = contract.worst_of("paper2fine_figures", "paper2fine_figures_native")
    assert contract.summary_problems(nat, py, worst) == []
    # negative control: the same comparison catches a 1 % change of beta
    _, changed = run_scenario(SCENARIOS["paper"], fmus["native"],
                              RunOptions(preset=preset, stop_time=2.0, step=1e-4, controller_parameters={"beta": 6.06}))
    assert contract.summary_problems(changed, py, worst)


def test_c_loop_gives_the_python_loops_record(fmus, monkeypatch):
    """rise_cbf.harness.engines.c_loop.run_master_c: the same FMI calls in the same order, so the same record."""
    import numpy as np

    import rise_cbf.harness.engines.master as master
    from rise_cbf.harness.engines.c_loop import run_master_c

    options = RunOptions(preset="rise", stop_time=0.5, step=1e-4)
    for label in ("native", "python"):
        rec_py, sum_py = run_scenario(SCENARIOS["paper"], fmus[label], options)
        with monkeypatch.context() as m:
            m.setattr(master.CoSimulation, "run", lambda self, *a, **kw: run_master_c(self, *a, **kw))
            rec_c, sum_c = run_scenario(SCENARIOS["paper"], fmus[label], options)
        assert rec_c.completed and rec_c.columns == rec_py.columns, label
        np.testing.assert_array_equal(rec_c.t, rec_py.t)
        np.testing.assert_array_equal(rec_c.data, rec_py.data)
        for key in VERDICTS + FIGURES:
            assert sum_c[key] == sum_py[key], (label, key)


def test_c_loop_refuses_what_it_does_not_do():
    from types import SimpleNamespace

    from rise_cbf.harness.engines.c_loop import run_master_c, supports

    assert "Jacobi" in supports(SimpleNamespace(coupling="jacobi", noise=None, components=[]))
    assert supports(SimpleNamespace(coupling="gauss-seidel", noise=object(), components=[])) == "sensor noise"
    with pytest.raises(ValueError, match="cannot run"):
        run_master_c(SimpleNamespace(coupling="jacobi", noise=None, components=[]), 1.0, 0.1)
