"""What a host sees at t0 (issue 21, part 2): every FMU we build has computed its outputs when
initialization ends, and carries a DefaultExperiment.

A host that records the outputs right after initialization as its row at t0
(``fmpy.simulate_fmu``, ecos' CSV writer, SSP tools) must read there the controller's step-0
sample (B, f_hat, u, the diagnostics), not zeros: with the inputs unchanged, the row at t0
equals the row after the first step. The plants show x0 and d_true(t0, x0, u), the tracker
u_nom(t0) and xd(t0). Every FMU is run by fmpy from outside, as such a host runs it; the
controller FMUs are the session's builds (``scenario_fmus`` for the Python ones, the build
cache shared with the native matrix and FMU tests for the native ones).
"""
from __future__ import annotations

import math
import shutil

import fmpy
import numpy as np
import pytest

from rise_cbf.harness.build.model_annotations import scenario_experiment
from rise_cbf.harness.build.native_controller import build_native_controller
from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker
from rise_cbf.harness.runs.scenario_run import RunOptions, run_scenario
from rise_cbf.plants.models.paper_example import nominal_and_desired
from rise_cbf.plants.plant_model import resolve_model
from rise_cbf.rise_cbf_filter.system import load_description
from rise_cbf.scenarios.library import SCENARIOS

HAVE_TOOLS = (shutil.which("gcc") or shutil.which("cc")) is not None
try:
    import casadi  # noqa: F401
except ImportError:
    HAVE_TOOLS = False

#: Outputs that may differ between t0 and the first step: the count of non-optimal QP steps
#: (0 at t0: no step has been taken yet).
COUNTERS = ("qp_events",)


def start_row_problems(result, names) -> list:
    """Where the row at t0 of a ``simulate_fmu`` result differs from the row after the first
    step (the inputs being the same): one "got ..., expected ..." line per output."""
    problems = []
    for name in names:
        first, second = float(result[name][0]), float(result[name][1])
        if not (first == second or (math.isnan(first) and math.isnan(second))):
            problems.append(f"{name}: got {first!r} at t0, expected {second!r} (after the first step)")
    return problems


def record_start(path, start_values=None, start_time=None):
    """``simulate_fmu`` over two of the FMU's own steps (its DefaultExperiment's), and the
    model description."""
    md = fmpy.read_model_description(str(path))
    de = md.defaultExperiment
    h = float(de.stepSize)
    t0 = float(de.startTime) if start_time is None else start_time
    result = fmpy.simulate_fmu(str(path), start_time=t0, stop_time=t0 + 2 * h, output_interval=h,
                               start_values=start_values or {})
    return result, md


def outputs(md) -> list:
    return [v.name for v in md.modelVariables if v.causality == "output" and v.name not in COUNTERS]


def experiment(md) -> tuple:
    de = md.defaultExperiment
    return (float(de.startTime), float(de.stopTime), float(de.stepSize))


def native_controller(name: str, fmi: int, out):
    """The native controller of a library scenario: through the session's build cache, which
    the native matrix and FMU tests fill with the same builds."""
    return build_native_controller(SCENARIOS[name].description, out, fmi_version=fmi)


#: The native FMI 3 controllers the suite builds anyway (tests/test_native_plant_fmi3.py): the
#: other four scenarios' would be built for this test alone (about 8 s each); their C and glue
#: are the same as these two's and as the FMI 2 builds of all six (the native matrix's).
NATIVE_FMI3 = ("paper", "robot")
CONTROLLERS = [(name, fmi, backend) for backend in ("python", "native") for fmi in (2, 3) for name in SCENARIOS
               if backend == "python" or fmi == 2 or name in NATIVE_FMI3]


@pytest.mark.parametrize("name, fmi, backend", CONTROLLERS)
def test_the_controller_records_at_t0_the_outputs_of_the_first_step(scenario_fmus, tmp_path_factory, name, fmi,
                                                                    backend):
    if backend == "native" and not HAVE_TOOLS:
        pytest.skip("the native backend needs gcc and casadi")
    path = (scenario_fmus[name, fmi]["controller"] if backend == "python"
            else native_controller(name, fmi, tmp_path_factory.mktemp("native")))
    result, md = record_start(path)
    assert experiment(md) == tuple(vars(scenario_experiment(SCENARIOS[name])).values())
    names = outputs(md)
    assert any(n.startswith("B[") for n in names) and start_row_problems(result, names) == []
    assert int(result["fault"][0]) == 0 and int(result["qp_status"][0]) >= 1  # computed, not start values


def test_the_barrier_at_t0_is_the_issues_figure(scenario_fmus):
    """B at t0 with x = 0: -1 (paper), -1.25 (robot), -0.785 (pendulum), as after the first step."""
    for name, expected in (("paper", -1.0), ("robot", -1.25), ("pendulum", -0.785)):
        result, _ = record_start(scenario_fmus[name, 2]["controller"])
        assert float(result["B[1]"][0]) == pytest.approx(expected, abs=1e-3)


def test_negative_control_a_record_whose_row_0_is_zeroed_fails(scenario_fmus):
    result, md = record_start(scenario_fmus["robot", 2]["controller"])
    names = outputs(md)
    assert start_row_problems(result, names) == []
    zeroed = result.copy()
    for n in names:
        zeroed[n][0] = 0
    problems = start_row_problems(zeroed, names)
    assert any(p.startswith("B[1]: got 0.0 at t0, expected -1.25") for p in problems)


@pytest.mark.parametrize("backend", ["python", "native"])
def test_with_a_one_sample_delay_u_at_t0_is_the_held_zero(scenario_fmus, tmp_path_factory, backend):
    """u at t0 is the input applied over the first step: 0 under input_delay = 1 (the filter's
    assumption before its first step); B is still the first step's, u after it is not 0."""
    if backend == "native" and not HAVE_TOOLS:
        pytest.skip("the native backend needs gcc and casadi")
    path = (scenario_fmus["robot", 2]["controller"] if backend == "python"
            else native_controller("robot", 2, tmp_path_factory.mktemp("native")))
    start = {"input_delay": 1, "p1": 0.5, "p2": -0.25}
    result, _ = record_start(path, start_values=start)
    inputs = load_description(SCENARIOS["robot"].description).input_names
    assert inputs and [float(result[u][0]) for u in inputs] == [0.0] * len(inputs)
    assert any(float(result[u][1]) != 0.0 for u in inputs)
    assert float(result["B[1]"][0]) == float(result["B[1]"][1]) != 0.0


def _plant_fmus(scenario_fmus, tmp_path_factory):
    ref = SCENARIOS["robot"].plant_ref
    fmus = {"python2": scenario_fmus["robot", 2]["plant"], "python3": scenario_fmus["robot", 3]["plant"]}
    if HAVE_TOOLS:
        out = tmp_path_factory.mktemp("native_plants")
        fmus.update(native2=build_native_plant(ref, out), native3=build_native_plant(ref, out, fmi_version=3))
    return ref, fmus


def test_a_plant_shows_x0_and_d_true_at_t0(scenario_fmus, tmp_path_factory):
    """The x0 set before initialization, and d_true(t0, x0, u), at t0 (and at a start time != 0)."""
    ref, fmus = _plant_fmus(scenario_fmus, tmp_path_factory)
    model = resolve_model(ref)
    x0, t0 = (0.7, -0.2), 0.25
    want = np.asarray(model.disturbance(t0, np.array(x0), np.zeros(model.m), dict(model.params)), dtype=float)
    for kind, path in fmus.items():
        result, md = record_start(path, start_values={"x0[1]": x0[0], "x0[2]": x0[1]}, start_time=t0)
        assert experiment(md) == tuple(vars(scenario_experiment(SCENARIOS["robot"])).values()), kind
        assert float(result["time"][0]) == t0
        assert [float(result[s][0]) for s in model.state_names] == list(x0), kind
        assert np.array_equal([float(result[f"d_true[{i + 1}]"][0]) for i in range(model.n)], want), kind


def test_the_tracker_shows_u_nom_and_xd_at_t0(paper_scenario_fmus, tmp_path_factory):
    fmus = {"python": paper_scenario_fmus["tracker"]}
    if HAVE_TOOLS:
        fmus["native"] = build_native_tracker(tmp_path_factory.mktemp("native_tracker"))
    x, t0 = np.array([0.3, -0.1]), 0.5
    u_nom, xd = nominal_and_desired(t0, x, 5.0)
    for kind, path in fmus.items():
        result, md = record_start(path, start_values={"x[1]": x[0], "x[2]": x[1]}, start_time=t0)
        assert experiment(md) == tuple(vars(scenario_experiment(SCENARIOS["paper"])).values()), kind
        got = [float(result[n][0]) for n in ("u_nom[1]", "u_nom[2]", "xd[1]", "xd[2]")]
        assert got == [*u_nom.tolist(), *xd.tolist()], kind
        assert start_row_problems(result, outputs(md)) == [], kind


def test_the_harness_reads_the_values_at_t0_and_a_jacobi_step_hands_them_on(scenario_fmus):
    """The harness initializes the plant first and sets the controller's inputs from it before
    the controller's initialization ends: the outputs it reads after initialization
    (``Record.initial``) are the step-0 values, the u a Jacobi step hands the plant for the
    first step; Gauss-Seidel records the same row 0."""
    scenario = SCENARIOS["robot"]
    inputs = load_description(scenario.description).input_names
    rows = {}
    for coupling in ("gauss-seidel", "jacobi"):
        record, _ = run_scenario(scenario, scenario_fmus["robot", 2], RunOptions(stop_time=0.01, coupling=coupling))
        assert record.completed and record.initial is not None
        at_t0 = dict(zip(record.columns, record.initial))
        assert [at_t0[f"plant.{s}"] for s in ("p1", "p2")] == list(scenario.x0)
        rows[coupling] = [at_t0[f"controller.{u}"] for u in inputs], \
            [record.column(f"controller.{u}")[0] for u in inputs]
    assert rows["gauss-seidel"][0] == rows["gauss-seidel"][1] == rows["jacobi"][0] == rows["jacobi"][1]
    assert any(v != 0.0 for v in rows["jacobi"][0])  # negative control: not the start values
