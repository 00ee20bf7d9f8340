"""Every library plant through real FMUs: FMI 2 CS, FMI 3 CS and FMI 3 ME agree, open and
closed loop; verdicts and negative controls hold through the FMUs; bad couplings are
refused before any step."""
import numpy as np
import pytest

from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.harness.engines.model_exchange3 import ModelExchangePlant
from rise_cbf.harness.runs.scenario_run import CouplingError, RunOptions, run_scenario
from rise_cbf.plants.plant_model import resolve_model
from rise_cbf.scenarios.library import SCENARIOS
from session_results import computed_once

NAMES = list(SCENARIOS)
#: Short horizons for the agreement checks (the constraint is active in each but the
#: paper's, whose spiral reaches the boundary only at 10 s: there it checks the coupling
#: with the tracker FMU).
SHORT = {"paper": 0.5, "acc": 20.0, "robot": 4.0, "timevarying": 3.0, "linear": 3.0, "pendulum": 2.0}
#: Stated tolerances. CS (FMI 2 vs 3) run the same Python code: identical. ME is
#: integrated by the harness with the same RK4 substeps from the FMU's derivatives:
#: the same arithmetic up to the order of operations, so 1e-9 relative.
ME_RTOL = 1e-9


@pytest.fixture(scope="module")
def fmus(scenario_fmus):
    """The scenarios' FMUs, built once per session (tests/conftest.py)."""
    return scenario_fmus


class ScenarioRuns(dict):
    """{(name, fmi, interface): (record, summary)} of each scenario's closed loop in FMI 2 CS,
    FMI 3 CS and FMI 3 ME, run when a test first asks for the scenario, once per session
    (tests/session_results.py: the other pytest-xdist worker gets the same results)."""

    def __init__(self, fmus):
        super().__init__()
        self._fmus = fmus

    def __missing__(self, key):
        name = key[0]

        def run_all():
            return {(name, fmi, iface): run_scenario(SCENARIOS[name], self._fmus[name, fmi],
                                                     RunOptions(fmi=fmi, interface=iface, stop_time=SHORT[name]))
                    for fmi, iface in VARIANTS}

        results = computed_once(f"scenario_runs_{name}", run_all)
        if key not in results:
            raise KeyError(key)
        self.update(results)
        return results[key]


VARIANTS = ((2, "cs"), (3, "cs"), (3, "me"))


@pytest.fixture(scope="module")
def runs(fmus):
    return ScenarioRuns(fmus)


@pytest.mark.parametrize("name", NAMES)
def test_closed_loop_variants_agree(runs, name):
    (r2, s2), (r3, s3), (rm, sm) = runs[name, 2, "cs"], runs[name, 3, "cs"], runs[name, 3, "me"]
    assert s2["completed"] and s3["completed"] and sm["completed"], (s2["error"], s3["error"], sm["error"])
    np.testing.assert_array_equal(r2.data, r3.data)                      # FMI 2 CS == FMI 3 CS
    np.testing.assert_allclose(rm.data, r2.data, rtol=ME_RTOL, atol=1e-9)  # FMI 3 ME ~ CS
    for s in (s2, s3, sm):
        assert s["safe"] and s["qp_failures"] == 0 and s["qp_max_residual"] <= 1e-8


#: Steps of the open-loop replay.
OPEN_LOOP_STEPS = 1500


@pytest.mark.parametrize("name", NAMES)
def test_open_loop_me_matches_cs(fmus, runs, name):
    """Replay the closed loop's input into the plants alone: ME and CS states agree (over the
    first OPEN_LOOP_STEPS steps: the integrators' agreement does not depend on the horizon, and
    the whole replay cost 5 to 15 s a scenario)."""
    model = resolve_model(SCENARIOS[name].plant_ref)
    record = runs[name, 2, "cs"][0]
    u = np.stack([record.column(f"controller.{v}") for v in model.input_names], axis=1)[:OPEN_LOOP_STEPS]
    step = SCENARIOS[name].step
    params = {f"x0[{i + 1}]": v for i, v in enumerate(SCENARIOS[name].x0 or model.x0)}
    states = {}
    plant_fmu = fmus[name, 3]["plant"]
    for label, make in (("cs", lambda: Fmu3Instance(plant_fmu, "p", dict(params, integrator="rk4", substeps=4))),
                        ("me", lambda: ModelExchangePlant(plant_fmu, "p", params, solver="rk4", substeps=4))):
        with make() as p:
            inp, out = p.real_port(list(model.input_names)), p.real_port(list(model.state_names))
            rows = []
            for k in range(len(u)):
                inp.values[:] = u[k]
                inp.set()
                p.do_step(k * step, step)
                rows.append(out.get().copy())
        states[label] = np.array(rows)
    np.testing.assert_allclose(states["me"], states["cs"], rtol=ME_RTOL, atol=1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_every_fmu_passes_fmpy_validate(fmus, name):
    from fmpy.validation import validate_fmu

    import zipfile

    from fmpy import read_model_description

    for fmi in (2, 3):
        for role, path in fmus[name, fmi].items():
            assert validate_fmu(str(path)) == [], (name, fmi, role)
            page = zipfile.ZipFile(path).read("documentation/index.html").decode()
            md = read_model_description(str(path))
            for v in md.modelVariables:
                assert v.description, (path.name, v.name)          # every variable is described
                if v.causality in ("input", "output", "parameter"):
                    assert f"<code>{v.name}</code>" in page, (path.name, v.name)


def test_cvode_model_exchange_close_to_rk4(fmus):
    name = "robot"
    _, s_rk4 = run_scenario(SCENARIOS[name], fmus[name, 3], RunOptions(fmi=3, interface="me", stop_time=2.0))
    _, s_cv = run_scenario(SCENARIOS[name], fmus[name, 3], RunOptions(fmi=3, interface="me", stop_time=2.0,
                                                                      me_solver="cvode"))
    assert s_cv["completed"] and s_cv["safe"]
    assert abs(s_cv["max_barrier"] - s_rk4["max_barrier"]) < 1e-6


def test_negative_controls_through_fmus(fmus):
    robot = SCENARIOS["robot"]
    _, rise = run_scenario(robot, fmus["robot", 2], RunOptions(fmi=2))
    _, model_only = run_scenario(robot, fmus["robot", 2], RunOptions(fmi=2, mode="model"))
    _, robust = run_scenario(robot, fmus["robot", 2], RunOptions(fmi=2, mode="robust"))
    _, beta0 = run_scenario(robot, fmus["robot", 2], RunOptions(fmi=2, controller_parameters={"beta": 0.0}))
    assert rise["safe"] and rise["identified"]
    assert not model_only["safe"] and model_only["max_barrier"] > 0.05
    assert robust["safe"] and robust["closest_approach"] > 5 * rise["closest_approach"]
    assert not beta0["identified"]


def test_mismatched_coupling_refused_before_simulation(fmus):
    robot, acc = SCENARIOS["robot"], SCENARIOS["acc"]
    mixed = {"controller": fmus["robot", 2]["controller"], "plant": fmus["acc", 2]["plant"]}
    with pytest.raises(CouplingError, match=r"state 'p1': plant FMU \S+ has no output 'p1'; candidates: "):
        run_scenario(robot, mixed, RunOptions(fmi=2))
