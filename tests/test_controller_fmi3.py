"""The FMI 3 controller gives the same outputs as its FMI 2 twin."""
import numpy as np
import pytest

from fmpy.validation import validate_fmu

from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION
from rise_cbf.harness.build.controller import build_controller_fmu
from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance
from rise_cbf.harness.fmi.errors import FmuCallError
from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
from rise_cbf.harness.runs.controller_outputs import CONTROLLER_REALS
from rise_cbf.plants.models.paper_example import euler_step, nominal_tracker


@pytest.fixture(scope="module")
def twins(tmp_path_factory):
    return (build_controller_fmu(PAPER_DESCRIPTION, tmp_path_factory.mktemp("fmus"), n_samples=20),
            build_controller_fmu(PAPER_DESCRIPTION, tmp_path_factory.mktemp("fmus"), n_samples=20, fmi_version=3))


def test_fmi3_controller_validates(twins):
    assert twins[1].name == "RiseCbfController_fmi3.fmu"
    assert validate_fmu(str(twins[1])) == []


@pytest.mark.parametrize("params", [{"mode": "rise", "beta": 6.0, "secondary_model": False},
                                    {"mode": "robust"}, {"mode": "model"}])
def test_same_outputs_as_fmi2_twin(twins, params):
    """Closed loop on the paper plant for 12 s at h = 1e-3 (the QP is active from ~10 s)."""
    h, n = 1e-3, 12000
    outputs = {}
    for version, (path, cls) in zip((2, 3), zip(twins, (FmuInstance, Fmu3Instance))):
        with cls(path, f"c{version}", params) as c:
            inp = c.real_port(["x[1]", "x[2]", "u_nom[1]", "u_nom[2]"])
            out = c.real_port(list(CONTROLLER_REALS))
            status = c.integer_port(["qp_status", "n_active"])
            x = np.zeros(2)
            rows = np.empty((n, len(CONTROLLER_REALS) + 2))
            for k in range(n):
                t = k * h
                inp.values[:] = [*x, *nominal_tracker(t, x)]
                inp.set(t)
                c.do_step(t, h)
                rows[k, :-2] = out.get(t)
                rows[k, -2:] = status.get(t)
                x = euler_step(x, rows[k, :2], h)
        outputs[version] = rows
    assert np.max(outputs[2][:, 8:12]) > -0.3           # B reached the region where the QP acts
    np.testing.assert_array_equal(outputs[2], outputs[3])


def test_fmi3_invalid_parameter_named(twins):
    with pytest.raises(FmuCallError) as info:
        Fmu3Instance(twins[1], "bad", {"alpha": 0.5})
    assert any("parameter 'alpha': got 0.5, expected alpha > 1" in line for line in info.value.log)
