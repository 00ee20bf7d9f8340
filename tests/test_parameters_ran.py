"""Parameters that are what ran (issue 11, item 4): ``run robot --set beta=2 --tool
libcosim`` gives the same record as our fmpy master under Jacobi coupling, and the
summary records the values read back from the FMU."""
import json

import numpy as np

from rise_cbf.harness.cli import main
from rise_cbf.harness.fmi.parameters import check_parameters

#: Summary keys that name the engine or its timing, not the run's outcome.
#: plant_parameters_read_back: libcosim's observer reads Real and Integer parameters only (no String)
ENGINE_KEYS = {"tool", "label", "ssp", "plots", "csv", "wall_s", "us_per_step", "plant_parameters_read_back",
               "stepping_loop", "stepping_loop_reason"}
STOP = "0.2"  # robot, h = 1e-3: 200 steps


def _run(out, *extra):
    assert main(["run", "robot", "--stop-time", STOP, "--out", str(out), "--no-progress", *extra]) == 0
    summary, = json.loads((out / "summary.json").read_text())
    return summary, (out / summary["csv"]).read_bytes()


def test_set_beta_2_libcosim_gives_the_fmpy_jacobi_record(tmp_path):
    lc, lc_csv = _run(tmp_path / "lc", "--set", "beta=2", "--tool", "libcosim")
    fj, fj_csv = _run(tmp_path / "fj", "--set", "beta=2", "--coupling", "jacobi")
    assert lc["tool"] == "libcosim" and fj["tool"] == "fmpy" and lc["coupling"] == fj["coupling"] == "jacobi"
    assert lc_csv == fj_csv                               # every recorded column, bit for bit
    assert {k: v for k, v in lc.items() if k not in ENGINE_KEYS} == \
        {k: v for k, v in fj.items() if k not in ENGINE_KEYS}
    # the summary carries what each engine read back from the FMU, not the request
    assert lc["parameters_read_back"] == fj["parameters_read_back"] == {"beta": 2.0}
    assert lc["beta"] == fj["beta"] == 2.0
    assert lc["plant_parameters_read_back"].items() <= fj["plant_parameters_read_back"].items()
    assert fj["plant_parameters_read_back"]["integrator"] == "rk4"
    # negative control: the FMU's own beta (0.8) gives another record, so the comparison can fail
    default, default_csv = _run(tmp_path / "default", "--tool", "libcosim")
    assert default["beta"] != 2.0 and default["parameters_read_back"] == {}
    a = np.loadtxt((tmp_path / "lc" / lc["csv"]), delimiter=",", skiprows=1)
    b = np.loadtxt((tmp_path / "default" / default["csv"]), delimiter=",", skiprows=1)
    assert a.shape == b.shape and not np.array_equal(a, b)


def test_check_parameters_returns_what_was_read():
    assert check_parameters("c", {"beta": 2.0, "mode": "rise"}, {"beta": np.float64(2.0), "mode": "rise"}.get) == \
        {"beta": 2.0, "mode": "rise"}
    assert type(check_parameters("c", {"n": 3}, {"n": np.int32(3)}.get)["n"]) is int
