"""The library's scenarios: plant model, controller description, horizon, negative controls.

``SCENARIOS[name]`` is a :class:`~rise_cbf.scenarios.scenario.Scenario` (``RUNNABLE`` adds the
large ones, :data:`LARGE_SCENARIOS`: the swarm). Every description except the
paper's has a built-in nominal law, which is the scenario's nominal controller. Each
negative control is a set of controller-parameter overrides that must be flagged; the
label says how (:data:`EXPECTED_FLAGS`):

* ``model-only`` ({"mode": "model"}, no observer, chi = 0): unsafe, max B > 0;
* ``beta-zero`` ({"beta": 0.0}, a linear observer): not identified (||d_tilde|| stays
  above the 0.01 tolerance);
* ``robust`` ({"mode": "robust"}, chi = d_bar ||grad B||): conservative, its closest
  approach max B clearly below that of 'rise'.

They are listed only where they are meaningful: for the ACC and the pendulum the
unknown part (rolling resistance, friction) always opposes the motion towards the
boundary, so 'model' mode is safe there; beta = 0 converges wherever d drifts slowly
(ACC, linear, pendulum).
"""
from __future__ import annotations

from rise_cbf.scenarios.scenario import DESCRIPTIONS_DIR, Preset, Scenario
from rise_cbf.scenarios.swarm import swarm_scenario

#: How each negative-control label must be flagged.
EXPECTED_FLAGS = {"model-only": "unsafe", "beta-zero": "unidentified", "robust": "conservative"}

MODEL_ONLY = {"mode": "model"}
BETA_ZERO = {"beta": 0.0}
ROBUST = {"mode": "robust"}

#: The paper's step (its dt) and a horizon long enough for the spiral to saturate (r = 5
#: at 50 s): the ``paper`` scenario's, and the defaults of ``rise-cbf paper``.
PAPER_STEP = 1e-4
PAPER_STOP_TIME = 50.0

#: The paper's explicit Euler plant step (the generic plant FMU's ``integrator``).
_EULER = {"integrator": "euler"}

#: The four closed loops of Sec. V as presets of the ``paper`` scenario (``rise-cbf paper``),
#: with the figures the paper reports beside which ours are shown. Gains not given here
#: are the controller FMU's start values (the description's ``FilterConfig``).
PAPER_PRESETS = {
    "dnn-rise": Preset("dnn-rise", "DNN + RISE observer bound", {"mode": "rise", "secondary_model": True, "beta": 1.5},
                       dict(_EULER), {"max_barrier": -0.001, "c1": 0.54, "c2": 4.02, "beta_required": 1.19}, 0.01),
    "rise": Preset("rise", "RISE observer alone (f_hat = 0)", {"mode": "rise", "secondary_model": False, "beta": 6.0},
                   dict(_EULER), {"max_barrier": None, "c1": 2.2, "c2": 15.0, "beta_required": 4.7}, 0.01),
    "dnn-only": Preset("dnn-only", "DNN alone, no RISE terms", {"mode": "model", "secondary_model": True, "beta": 1.5},
                       dict(_EULER), {"max_barrier": 0.26}, 0.01),
    "robust": Preset("robust", "worst-case bound d_bar, no observer",
                     {"mode": "robust", "secondary_model": False, "beta": 6.0}, dict(_EULER), {"max_barrier": -0.2},
                     0.01),
}

SCENARIOS: dict[str, Scenario] = {
    # The paper's Sec. V example. Its description has no built-in nominal: the nominal
    # comes from the spiral tracker FMU (plants/fmu/spiral_tracker.py), which the runner
    # connects to the controller's u_nom inputs.
    "paper": Scenario(
        name="paper", plant_ref="rise_cbf.plants.models.paper:PAPER_PLANT", description=DESCRIPTIONS_DIR / "paper.py",
        stop_time=PAPER_STOP_TIME, step=PAPER_STEP, x0=(0.0, 0.0),
        summary="Sec. V of the paper: xdot = f_k(x) + u, square |x_i| <= 1, DNN + RISE, spiral tracker nominal",
        negative_controls={"model-only": dict(MODEL_ONLY), "robust": dict(ROBUST)},
        presets=PAPER_PRESETS,
    ),
    "acc": Scenario(
        name="acc", plant_ref="rise_cbf.plants.models.acc:ACC_PLANT", description=DESCRIPTIONS_DIR / "acc.py",
        stop_time=40.0, step=5e-3, x0=(10.0, 80.0),
        summary="Adaptive cruise control (Ames et al. 2014): unknown rolling resistance, headway 1.8 s, |u| <= 0.3 g; "
                "accelerates at the bound from 10 m/s, closes in on the 14 m/s lead",
        negative_controls={"robust": dict(ROBUST)},
    ),
    "robot": Scenario(
        name="robot", plant_ref="rise_cbf.plants.models.robot:ROBOT_PLANT", description=DESCRIPTIONS_DIR / "robot.py",
        stop_time=10.0, step=1e-3, x0=(-3.0, 1.5),
        summary="Planar single integrator in an unknown wind, go-to-goal through a disc obstacle",
        negative_controls={"model-only": dict(MODEL_ONLY), "beta-zero": dict(BETA_ZERO), "robust": dict(ROBUST)},
    ),
    "timevarying": Scenario(
        name="timevarying", plant_ref="rise_cbf.plants.models.timevarying:TIMEVARYING_PLANT",
        description=DESCRIPTIONS_DIR / "timevarying.py", stop_time=12.0, step=5e-4, x0=(0.0, 0.0),
        summary="Time as a state: p_dot = u + 0.5 sin(tau), |p| <= 1, nominal pushes to p = 2",
        negative_controls={"model-only": dict(MODEL_ONLY), "beta-zero": dict(BETA_ZERO), "robust": dict(ROBUST)},
    ),
    "linear": Scenario(
        name="linear", plant_ref="rise_cbf.plants.models.linear:LINEAR_PLANT", description=DESCRIPTIONS_DIR / "linear.py",
        stop_time=8.0, step=1e-3, x0=(0.0, 0.0),
        summary="Mass-spring-damper with a softening spring, LQR nominal to x1 = 1.5, ECBF limit |x1| <= 1",
        negative_controls={"model-only": dict(MODEL_ONLY), "robust": dict(ROBUST)},
    ),
    "pendulum": Scenario(
        name="pendulum", plant_ref="rise_cbf.plants.models.pendulum:PENDULUM_PLANT", description=DESCRIPTIONS_DIR / "pendulum.py",
        stop_time=6.0, step=5e-4, x0=(0.0, 0.0),
        summary="Torque-limited pendulum with unknown damping and tanh Coulomb friction, |theta| <= pi/4, "
                "PD swing to pi/2",
        negative_controls={"robust": dict(ROBUST)},
    ),
}

#: Scenarios too large for the per-scenario sweeps of the suite and of ``rise-cbf build``
#: (each build validates Remark 7 over a 40-dimensional S: about 2 minutes on 2 cores):
#: ``rise-cbf run`` and ``rise-cbf matrix`` run them (the matrix by default), the suite runs
#: them at N = 5 (tests/test_swarm.py). The swarm has N = 20 agents; scenarios/swarm.py
#: writes the description for another N.
LARGE_SCENARIOS: dict[str, Scenario] = {"swarm": swarm_scenario()}

#: Every scenario ``rise-cbf run NAME`` and ``rise-cbf matrix`` accept.
RUNNABLE: dict[str, Scenario] = {**SCENARIOS, **LARGE_SCENARIOS}
