"""The controller FMU's lifecycle through real FMUs (FMI 2 and FMI 3): reset, several
instances, get/set and serialize/deserialize of the FMU state, capability flags.

The loops run the paper's plant near the boundary of the square with a nominal input
that pushes out, so the QP is solved (and its warm start and rho matter) in most steps.
Every equality is bitwise; each has a negative control showing that the compared runs
are different when they should be.
"""
import json
import math

import numpy as np
import pytest

from fmpy import read_model_description
from fmpy.validation import validate_fmu

from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION
from rise_cbf.harness.build.controller import build_controller_fmu
from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.rise_cbf_fmu.controller_core import STATE_VERSION
from rise_cbf.harness.runs.controller_outputs import CONTROLLER_INTEGERS, CONTROLLER_REALS
from rise_cbf.plants.models.paper_example import euler_step
from rise_cbf.rise_cbf_filter import FilterConfig
from rise_cbf.scenarios.paper_filter import build_paper_filter
from rise_cbf.rise_cbf_filter.config import TUNABLE

H = 1e-3
INPUTS = ["x[1]", "x[2]", "u_nom[1]", "u_nom[2]"]
REALS = list(CONTROLLER_REALS)
INTS = list(CONTROLLER_INTEGERS)
CLASSES = {2: FmuInstance, 3: Fmu3Instance}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return {2: build_controller_fmu(PAPER_DESCRIPTION, tmp_path_factory.mktemp("fmus"), n_samples=20),
            3: build_controller_fmu(PAPER_DESCRIPTION, tmp_path_factory.mktemp("fmus"), n_samples=20, fmi_version=3)}


def nominal(t, x):
    return 5.0 * (2.0 * np.array([math.cos(t), math.sin(t)]) - x)


class Loop:
    """Closed loop (explicit Euler plant) around one controller instance; its plant state
    is part of what a test saves and restores together with the FMU state."""

    def __init__(self, c, x0=(0.9, 0.0)):
        self.c = c
        self.inp, self.out, self.ints = c.real_port(INPUTS), c.real_port(REALS), c.integer_port(INTS)
        self.x = np.array(x0, dtype=float)

    def step(self, k):
        t = k * H
        self.inp.values[:] = [*self.x, *nominal(t, self.x)]
        self.inp.set(t)
        self.c.do_step(t, H)
        row = np.r_[self.out.get(), self.ints.get()]
        self.x = euler_step(self.x, row[:2], H)
        return row

    def run(self, k0, n):
        return np.array([self.step(k) for k in range(k0, k0 + n)])


def solved_steps(rows):
    """Steps whose QP was solved by OSQP with an active constraint (not the nominal shortcut)."""
    return int(np.sum(rows[:, len(REALS) + 1] > 0))


@pytest.mark.parametrize("version", [2, 3])
def test_capability_flags_and_variability_in_the_model_description(fmus, version):
    md = read_model_description(str(fmus[version]), validate=False)
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and cs.canHandleVariableCommunicationStepSize
    variability = {v.name: v.variability for v in md.modelVariables if v.causality == "parameter"}
    assert {name for name, v in variability.items() if v == "tunable"} == set(TUNABLE)
    assert variability["alpha"] == variability["mode"] == variability["c"] == variability["qp_max_iter"] == "fixed"
    assert validate_fmu(str(fmus[version])) == []


@pytest.mark.parametrize("version", [2, 3])
def test_reset_then_rerun_is_bit_identical(fmus, version):
    with CLASSES[version](fmus[version], "c") as c:
        first = Loop(c).run(0, 400)
        c.set_start("beta", 4.0)                      # a tunable change, undone by the reset
        Loop(c).run(400, 10)
        c.reset()
        assert c.get_value("beta") == 1.5
        again = Loop(c).run(0, 400)
        c.reset(parameters={"beta": 6.0})             # negative control: another beta differs
        other = Loop(c).run(0, 400)
    assert solved_steps(first) > 300
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first[:, :2], other[:, :2])


def test_several_instances_in_one_process_equal_each_alone(fmus):
    """Four instances (FMI 2 and 3, different parameters) stepped in turn, each equal to
    itself run alone. Negative control: the parameter sets give different runs."""
    setups = [(2, {}), (3, {"mode": "robust"}), (2, {"beta": 6.0, "secondary_model": False}),
              (3, {"k_b": 5.0, "d_bar": 2.0})]
    alone = []
    for version, params in setups:
        with CLASSES[version](fmus[version], "alone", params) as c:
            alone.append(Loop(c).run(0, 300))
    instances = [CLASSES[v](fmus[v], f"c{i}", p) for i, (v, p) in enumerate(setups)]
    try:
        loops = [Loop(c) for c in instances]
        together = [[] for _ in setups]
        for k in range(300):
            for rows, loop in zip(together, loops):
                rows.append(loop.step(k))
    finally:
        for c in instances:
            c.close()
    for a, b in zip(alone, together):
        np.testing.assert_array_equal(a, np.array(b))
    for i in range(len(setups)):
        for j in range(i):
            assert not np.array_equal(alone[i][:, :2], alone[j][:, :2])


@pytest.mark.parametrize("version", [2, 3])
def test_get_set_state_restores_everything(fmus, version):
    """Save at step 300, run 300 (with a tunable change), restore, run the 300 again:
    identical, and beta back at its saved value."""
    with CLASSES[version](fmus[version], "c") as c:
        loop = Loop(c)
        loop.run(0, 300)
        state, x_saved = c.get_state(), loop.x.copy()
        first = loop.run(300, 150)
        c.set_start("beta", 6.0)
        first = np.r_[first, loop.run(450, 150)]
        for _ in range(2):                            # the same state restored twice
            c.set_state(state)
            assert c.get_value("beta") == 1.5
            loop.x = x_saved.copy()
            again = loop.run(300, 150)
            c.set_start("beta", 6.0)
            again = np.r_[again, loop.run(450, 150)]
        c.free_state(state)
    assert solved_steps(first) > 250
    np.testing.assert_array_equal(first, again)


@pytest.mark.parametrize("source, target", [(2, 2), (3, 3), (2, 3)])
def test_serialized_state_restored_into_a_fresh_instance(fmus, source, target):
    """The bytes are JSON (never pickle); deserialized into a fresh instance initialised
    with other parameters (even of the other FMI version), it continues bit for bit,
    with the saved parameters."""
    with CLASSES[source](fmus[source], "orig", {"beta": 3.0, "d_bar": 2.5}) as c:
        loop = Loop(c)
        loop.run(0, 300)
        state = c.get_state()
        data = c.serialize_state(state)
        c.free_state(state)
        x_saved = loop.x.copy()
        reference = loop.run(300, 300)
    assert data[:1] == b"{" and json.loads(data.decode("utf-8"))["rise_cbf_controller"]["version"] == STATE_VERSION
    with CLASSES[target](fmus[target], "fresh", {"mode": "robust", "secondary_model": False}) as fresh:
        fresh.set_state(fresh.deserialize_state(data))
        assert fresh.get_value("mode") == "rise" and fresh.get_value("beta") == 3.0
        assert fresh.get_value("secondary_model") is True
        loop = Loop(fresh, x_saved)
        restored = loop.run(300, 300)
    np.testing.assert_array_equal(reference, restored)
    with CLASSES[target](fmus[target], "control", {"beta": 3.0, "d_bar": 2.5}) as control:
        Loop(control).run(0, 300)                       # negative control: the same history without
        control.reset({"beta": 3.0, "d_bar": 2.5})      # the state (reset instead) does not continue it
        cold = Loop(control, x_saved).run(300, 1)
    assert not np.array_equal(cold[0, :8], reference[0, :8])


def test_state_without_the_solver_warm_start_would_not_do(fmus):
    """Negative control of the whole state business, in process: the registered variables
    alone (pythonfmu's default FMU state) or the filter state without OSQP's warm start
    and rho restore a different run; the full state restores the same one."""
    flt = build_paper_filter(FilterConfig(), secondary_model=True)
    x = np.array([0.9, 0.0])
    for k in range(300):
        x = euler_step(x, flt.step(k * H, x, nominal(k * H, x), H).u, H)
    saved, x_saved = json.loads(json.dumps(flt.get_state(), allow_nan=False)), x.copy()

    def continue_from(state, cold_qp=False):
        g = build_paper_filter(FilterConfig(), secondary_model=True)
        g.set_state(state)
        if cold_qp:
            g.qp.reset()
        y, us = x_saved.copy(), []
        for k in range(300, 600):
            s = g.step(k * H, y, nominal(k * H, y), H)
            us.append(s.u)
            y = euler_step(y, s.u, H)
        return np.array(us)

    full = continue_from(saved)
    np.testing.assert_array_equal(full, continue_from(json.loads(json.dumps(saved))))
    ref, y = [], x_saved.copy()
    for k in range(300, 600):
        s = flt.step(k * H, y, nominal(k * H, y), H)
        ref.append(s.u)
        y = euler_step(y, s.u, H)
    np.testing.assert_array_equal(full, np.array(ref))
    assert not np.array_equal(continue_from(saved, cold_qp=True), full)


def test_pythonfmu_default_state_misses_the_observer(tmp_path):
    """The FMI 2 facade in process: pythonfmu's own _get_fmu_state (registered variables
    as JSON) loses the observer's integral and the filter; ours does not."""
    import zipfile

    from pythonfmu import Fmi2Slave

    from rise_cbf.rise_cbf_fmu.fmi2_controller import SystemControllerSlave

    fmu = build_controller_fmu(PAPER_DESCRIPTION, tmp_path, n_samples=20)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp_path / "x")
    resources = str(tmp_path / "x" / "resources")

    def slave():
        s = SystemControllerSlave(instance_name="s", resources=resources)
        s.exit_initialization_mode()
        return s

    a = slave()
    x = np.array([0.9, 0.0])
    for k in range(200):
        a.set_real([_vr(a, n) for n in INPUTS], [*x, *nominal(k * H, x)])
        assert a.do_step(k * H, H)
        x = euler_step(x, np.array(a.get_real([_vr(a, "u[1]"), _vr(a, "u[2]")])), H)
    ours = Fmi2Slave._fmu_state_from_bytes(Fmi2Slave._fmu_state_to_bytes(a._get_fmu_state()))
    default = Fmi2Slave._fmu_state_from_bytes(Fmi2Slave._fmu_state_to_bytes(Fmi2Slave._get_fmu_state(a)))
    outputs = {}
    for label, state, restore in (("ours", ours, SystemControllerSlave._set_fmu_state),
                                  ("default", default, Fmi2Slave._set_fmu_state)):
        b = slave()
        restore(b, state)
        b.set_real([_vr(b, n) for n in INPUTS], [*x, *nominal(200 * H, x)])
        ok = b.do_step(200 * H, H)
        outputs[label] = (ok, b.get_real([_vr(b, n) for n in REALS]))
    a.set_real([_vr(a, n) for n in INPUTS], [*x, *nominal(200 * H, x)])
    assert a.do_step(200 * H, H)
    expected = a.get_real([_vr(a, n) for n in REALS])
    assert outputs["ours"] == (True, expected)
    assert outputs["default"] != (True, expected)


def _vr(slave, name):
    return next(vr for vr, v in slave.vars.items() if v.name == name)


def test_incompatible_state_refused_with_a_clear_message(tmp_path):
    from rise_cbf.harness.build.controller import build_controller_fmu as build
    from rise_cbf.scenarios.scenario import DESCRIPTIONS_DIR
    from rise_cbf.rise_cbf_fmu.controller_core import ControllerCore
    import zipfile

    cores = {}
    for name, desc in (("paper", PAPER_DESCRIPTION), ("acc", DESCRIPTIONS_DIR / "acc.py")):
        with zipfile.ZipFile(build(desc, tmp_path / name, n_samples=20)) as z:
            z.extractall(tmp_path / name / "x")
        cores[name] = ControllerCore(tmp_path / name / "x" / "resources")
        cores[name].initialize()
    with pytest.raises(ValueError, match=r"FMU state: got system 'Acc' with \(n, m, r\) = \[2, 1, 1\], "
                                         r"expected 'RiseCbf' with \[2, 2, 4\]"):
        cores["paper"].set_state(cores["acc"].get_state())
    with pytest.raises(ValueError, match=f"FMU state: got version None, expected {STATE_VERSION}"):
        cores["paper"].set_state({"x_hat[1]": 0.0})
    json.dumps(cores["paper"].get_state(), allow_nan=False)     # strict JSON
