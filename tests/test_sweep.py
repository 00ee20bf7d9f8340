"""``rise-cbf sweep``: the parameter-space model and its parsing, and a small sweep on a
LocalCluster of two worker processes (one cluster for the module), with points that fail
reported while the others complete."""
from __future__ import annotations

import csv
import json
import math
import os

import psutil
import pytest

from rise_cbf.harness.cli import main as cli_main
from rise_cbf.harness.runs.scenario_run import build_scenario_fmus
from rise_cbf.harness.sweep.run import run_sweep, start_local_cluster
from rise_cbf.harness.sweep.spec import (Axis, FmuParameters, SpecError, SweepSpec, build_spec, check_against_fmus,
                                parse_axis, point_run, read_spec_file)
from rise_cbf.scenarios.library import SCENARIOS


@pytest.fixture(scope="module")
def cluster():
    """Two worker processes, one thread each; closed at the end, and its processes must be gone."""
    from distributed import Client

    cl = start_local_cluster(2)
    with Client(cl) as client:
        pids = list(client.run(os.getpid).values())
    assert len(pids) == 2
    yield cl
    cl.close()
    gone, alive = psutil.wait_procs([psutil.Process(p) for p in pids if psutil.pid_exists(p)], timeout=10)
    assert not alive, f"dask worker processes left behind: {[p.pid for p in alive]}"


@pytest.fixture(scope="module")
def robot_parameters(tmp_path_factory):
    """{(scenario, fmi): FmuParameters} of the robot's and the ACC's FMI 2 FMUs (built once)."""
    out = tmp_path_factory.mktemp("sweep_fmus")
    return {(name, 2): FmuParameters.from_fmus(build_scenario_fmus(SCENARIOS[name], out, 2))
            for name in ("robot", "acc")}


# -- the parameter space ---------------------------------------------------------------------

def test_grid_is_the_cartesian_product():
    spec = build_spec(None, ["beta=0.5,1,2,4", "step=1e-3,5e-4"], scenarios="robot,acc", modes="rise,robust")
    points = spec.points()
    assert len(points) == 2 * 2 * 4 * 2
    assert {(p["beta"], p["step"]) for p in points if p["scenario"] == "acc" and p["mode"] == "robust"} == \
        {(b, s) for b in (0.5, 1.0, 2.0, 4.0) for s in (1e-3, 5e-4)}
    assert [p["point"] for p in points] == list(range(len(points)))
    assert {p["stop_time"] for p in points if p["scenario"] == "robot"} == {SCENARIOS["robot"].stop_time}
    assert spec.varied() == ["beta", "step"]


def test_linear_and_log_forms():
    assert parse_axis("beta=log:0.1:10:9").values == pytest.approx([10 ** (k / 4 - 1) for k in range(9)])
    assert parse_axis("alpha=lin:2:4:3").values == (2.0, 3.0, 4.0)
    axis = parse_axis("beta=log:0.1:10", kind="random")
    assert axis.is_range and axis.log and (axis.low, axis.high) == (0.1, 10.0)
    assert parse_axis("k_d=1:3", kind="random").is_range
    assert parse_axis("bound_form=floored,theorem").values == ("floored", "theorem")


def test_random_sweep_is_reproducible_and_within_range():
    def draw(seed):
        return build_spec(None, ["beta=log:0.1:10", "alpha=4:32", "d_bar=0.3,0.4"], kind="random", samples=12,
                          seed=seed, scenarios="robot", modes="rise,robust").points()

    a, b, c = draw(1), draw(1), draw(2)
    assert a == b and a != c
    assert len(a) == 24
    rise = [p for p in a if p["mode"] == "rise"]
    robust = [p for p in a if p["mode"] == "robust"]
    assert [(p["sample"], p["beta"]) for p in rise] == [(p["sample"], p["beta"]) for p in robust]  # paired draws
    assert all(0.1 <= p["beta"] <= 10 and 4 <= p["alpha"] <= 32 and p["d_bar"] in (0.3, 0.4) for p in a)
    betas = sorted(p["beta"] for p in rise)
    assert betas[0] < 1 < betas[-1]  # log-uniform over two decades: both sides of 1 in 12 draws (seed 1)


def test_initial_states_and_scoped_axes(robot_parameters):
    assert parse_axis("x0=0.2,0.1").values == ((0.2, 0.1),)
    assert parse_axis("x0=-3,1.5;-3,1").values == ((-3.0, 1.5), (-3.0, 1.0))
    assert parse_axis("x0=(-3,1.5),(-3,1)").values == ((-3.0, 1.5), (-3.0, 1.0))
    spec = build_spec(None, ["robot.x0[2]=1,1.5", "beta=0,1"], scenarios="robot,acc")
    points = spec.points()
    assert sum(p["scenario"] == "robot" for p in points) == 4 and sum(p["scenario"] == "acc" for p in points) == 2
    assert all("x0[2]" not in p for p in points if p["scenario"] == "acc")
    converters = check_against_fmus(spec, robot_parameters)
    run = point_run(next(p for p in points if p["scenario"] == "robot" and p["x0[2]"] == 1.0), spec, converters)
    assert run["x0"] == (SCENARIOS["robot"].x0[0], 1.0) and run["controller"] == {"beta": 0.0}
    spec = build_spec({"scenarios": ["robot"], "vary": {"x0": [[-3, 1.5], [-3, 1.0]], "plant.wind_1": [0.3, 0.4]}})
    run = point_run(spec.points()[-1], spec, check_against_fmus(spec, robot_parameters))
    assert run == {"x0": (-3.0, 1.0), "plant": {"wind_1": 0.4}, "controller": {}}


@pytest.mark.parametrize("vary, message", [
    (["betta=1"], r"got 'betta', expected a controller parameter of scenario robot \(FMI 2\): one of alpha, "),
    (["beta=abc"], r"parameter 'beta': got 'abc', expected a number"),
    (["qp_max_iter=10.5"], r"parameter 'qp_max_iter': got 10.5, expected an integer"),
    (["plant.gust=1"], r"got 'gust', expected a plant parameter of scenario robot \(FMI 2\): one of "),
    (["x0=1,2,3"], r"got 3 values \(1.0, 2.0, 3.0\) for scenario robot \(FMI 2\), expected 2"),
    (["x0[3]=1"], r"got component 3 for scenario robot \(FMI 2\), expected 1..2"),
])
def test_names_and_values_checked_against_the_fmus(robot_parameters, vary, message):
    with pytest.raises(SpecError, match=message):
        check_against_fmus(build_spec(None, vary, scenarios="robot"), robot_parameters)


def test_a_parameter_of_one_description_must_be_scoped(robot_parameters):
    """k_p is the robot's nominal gain; the ACC's controller has none."""
    with pytest.raises(SpecError, match=r"got 'k_p', expected a controller parameter of scenario acc \(FMI 2\)"):
        check_against_fmus(build_spec(None, ["k_p=0.5,1"], scenarios="robot,acc"), robot_parameters)
    spec = build_spec(None, ["robot.k_p=0.5,1"], scenarios="robot,acc")
    converters = check_against_fmus(spec, robot_parameters)
    runs = [point_run(p, spec, converters) for p in spec.points()]
    assert [r["controller"] for r in runs] == [{"k_p": 0.5}, {"k_p": 1.0}, {}]


@pytest.mark.parametrize("text, kind, message", [
    ("beta", "grid", r"got 'beta', expected NAME=VALUES"),
    ("beta=nan", "grid", r"got 'nan', expected a finite number"),
    ("beta=log:0:1:3", "grid", r"expected both > 0 for a log form"),
    ("beta=lin:0:1:x", "grid", r"got count 'x', expected an integer >= 1"),
    ("beta=0:1", "grid", r"got a range without a count in a grid sweep"),
    ("beta=log:0.1:10:5", "random", r"got a count in a random sweep, expected log:0.1:10"),
    ("beta=2:1", "random", r"got low 2 > high 1, expected low <= high"),
    ("step=-1e-3", "grid", r"got -0.001, expected a number > 0"),
    ("x0=0:1", "random", r"got a range for the whole vector"),
    ("mode=rise", "grid", r"got 'mode' as a varied parameter, expected it as --modes"),
    ("1beta=1", "grid", r"got name '1beta', expected \[SCENARIO.\]NAME"),
])
def test_bad_axes_give_clear_errors(text, kind, message):
    with pytest.raises(SpecError, match=message):
        parse_axis(text, kind)


def test_bad_specs_give_clear_errors():
    with pytest.raises(SpecError, match=r"scenarios: got 'robt', expected one of paper, acc, robot"):
        build_spec(None, [], scenarios="robt")
    with pytest.raises(SpecError, match=r"scenarios: got none, expected --scenarios"):
        build_spec(None, ["beta=1"])
    with pytest.raises(SpecError, match=r"samples: got 0, expected an integer >= 1 for a random sweep"):
        build_spec(None, ["beta=0:1"], kind="random", scenarios="robot")
    with pytest.raises(SpecError, match=r"got beta twice"):
        SweepSpec(scenarios=("robot",), axes=(Axis("beta", (1.0,)), Axis("beta", (2.0,))))
    with pytest.raises(SpecError, match=r"got no combination a tool can run .*libcosim"):
        build_spec(None, [], scenarios="robot", tools="libcosim", fmi="3")


def test_invalid_tool_combinations_are_skipped():
    spec = build_spec(None, ["beta=0,1"], scenarios="robot", tools="fmpy,libcosim", fmi="2,3")
    valid, skipped = spec.combinations()
    assert ("rise", "libcosim", 2, "cs") in valid and ("rise", "fmpy", 3, "cs") in valid
    assert [c for c, _ in skipped] == [("rise", "libcosim", 3, "cs")]
    assert "expected fmi 2" in skipped[0][1]
    assert len(spec.points()) == 3 * 2


def test_spec_files_are_parsed_as_data_never_executed(tmp_path):
    toml = tmp_path / "sweep.toml"
    toml.write_text('kind = "grid"\nscenarios = ["robot"]\nmodes = ["rise", "robust"]\nstop_time = 2.0\n'
                    '[vary]\nbeta = [0, 1]\nstep = "log:5e-4:2e-3:3"\n"robot.x0" = [[-3, 1.5], [-3, 1.0]]\n')
    spec = build_spec(read_spec_file(toml), ["beta=2"])  # the command line replaces the file's beta
    assert spec.stop_time == 2.0 and spec.modes == ("rise", "robust")
    assert len(spec.points()) == 2 * 1 * 3 * 2
    assert {p["beta"] for p in spec.points()} == {2.0}
    js = tmp_path / "sweep.json"
    js.write_text(json.dumps({"kind": "random", "samples": 5, "seed": 3, "scenarios": "robot",
                              "vary": {"alpha": {"low": 4, "high": 32, "log": True}}}))
    assert len(build_spec(read_spec_file(js)).points()) == 5
    sentinel = tmp_path / "executed"
    code = tmp_path / "evil.json"
    code.write_text(f"__import__('pathlib').Path({str(sentinel)!r}).touch()")
    with pytest.raises(SpecError, match=r"got a syntax error .*expected valid JSON"):
        read_spec_file(code)
    py = tmp_path / "sweep.py"
    py.write_text(f"__import__('pathlib').Path({str(sentinel)!r}).touch()\n")
    with pytest.raises(SpecError, match=r"got 'sweep.py', expected a .json or .toml file"):
        read_spec_file(py)
    assert not sentinel.exists()
    bad = tmp_path / "bad.toml"
    bad.write_text('scenarios = ["robot"]\nbetas = [1]\n')
    with pytest.raises(SpecError, match=r"got key\(s\) 'betas', expected some of kind, scenarios"):
        read_spec_file(bad)


# -- sweeps on the cluster ---------------------------------------------------------------------

def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_small_sweep_on_a_local_cluster(cluster, tmp_path, capsys):
    """robot, rise: beta {0, 1} x step {1e-3, 2e-3, 3e-3} over 2 s; 3e-3 does not divide 2 s."""
    out = tmp_path / "sweep"
    rc = cli_main(["sweep", "--scenarios", "robot", "--modes", "rise", "--vary", "beta=0,1",
                   "--vary", "step=1e-3,2e-3,3e-3", "--stop-time", "2", "--scheduler", cluster.scheduler_address,
                   "--out", str(out), "--no-progress"])
    text = capsys.readouterr().out
    assert rc == 1  # some points failed
    rows = _rows(out / "sweep.csv")
    assert len(rows) == 6 and [int(r["point"]) for r in rows] == list(range(6))
    failed = [r for r in rows if r["completed"] != "True"]
    assert sorted((r["beta"], r["step"]) for r in failed) == [("0.0", "0.003"), ("1.0", "0.003")]
    for r in failed:  # reported with its parameters, the error named
        assert r["error"].startswith("ValueError: ") and "not a positive multiple of step = 0.003" in r["error"]
        assert r["scenario"] == "robot" and r["mode"] == "rise" and r["stop_time"] == "2.0"
        assert f"point {r['point']} (robot rise fmpy fmi2 cs, beta={float(r['beta']):g}, step=0.003)" in text
    done = {(float(r["beta"]), float(r["step"])): r for r in rows if r["completed"] == "True"}
    assert len(done) == 4 and len({r["worker"] for r in rows}) == 2  # both workers ran points
    for step in (1e-3, 2e-3):
        beta0, beta1 = done[0.0, step], done[1.0, step]
        # negative control (EXPECTED_FLAGS "beta-zero": unidentified): the linear observer lags the wind
        assert beta0["identified"] == "False" and float(beta0["dtilde_floor"]) > 0.05
        assert float(beta1["dtilde_floor"]) < float(beta0["dtilde_floor"]) / 4
        assert beta0["safe"] == beta1["safe"] == "True"
    assert done[1.0, 1e-3]["identified"] == "True"
    assert float(done[1.0, 2e-3]["dtilde_floor"]) > float(done[1.0, 1e-3]["dtilde_floor"])  # floor grows with h
    assert (out / "sweep_beta.png").stat().st_size > 10_000 and (out / "sweep_step.png").stat().st_size > 10_000
    info = json.loads((out / "sweep.json").read_text())
    assert info["cluster"]["kind"] == "remote" and info["cluster"]["workers"] == 2
    assert info["spec"]["axes"][0] == {"name": "beta", "scenario": None, "values": [0.0, 1.0]}
    assert [f["point"] for f in info["failures"]] == [int(r["point"]) for r in failed]
    assert info["timings"]["points"] == 6 and info["timings"]["points_per_s"] > 0
    try:
        import pandas  # noqa: F401
        import pyarrow  # noqa: F401
        has_parquet = True
    except ImportError:
        has_parquet = False
    assert (out / "sweep.parquet").exists() == has_parquet == (info["files"]["parquet"] is not None)
    # the journal: every point once, failed ones included, each line the row sweep.csv holds
    journal = {r["point"]: r for r in map(json.loads, (out / info["files"]["journal"]).read_text().splitlines())}
    assert sorted(journal) == list(range(6))
    assert all(str(journal[int(r["point"])]["completed"]) == r["completed"] for r in rows)


def test_a_parameter_the_fmu_rejects_is_reported(cluster, tmp_path):
    """alpha = 0.5 fails fmi2ExitInitializationMode on the worker; the other point completes."""
    from distributed import Client

    spec = build_spec(None, ["alpha=16,0.5"], scenarios="robot", stop_time=0.5)
    with Client(cluster) as client:
        result = run_sweep(spec, tmp_path / "sweep", client=client, show_progress=False)
        assert client.status == "running"  # a client passed in is left open
    good, bad = result["rows"]
    assert good["completed"] and good["alpha"] == 16.0 and math.isfinite(good["max_barrier"])
    assert not bad["completed"] and bad["alpha"] == 0.5 and bad["max_barrier"] is None
    assert bad["error"].startswith("FmuCallError: ") and "invalid parameter 'alpha': got 0.5" in bad["error"]
    assert result["failures"] == [{"point": 1, "scenario": "robot", "mode": "rise", "tool": "fmpy", "fmi": 2,
                                   "interface": "cs", "error": bad["error"], "alpha": 0.5}]


def test_bad_spec_refused_before_any_cluster(tmp_path, capsys):
    rc = cli_main(["sweep", "--scenarios", "robot", "--vary", "beta=0:1", "--out", str(tmp_path / "s")])
    assert rc == 2
    assert "got a range without a count in a grid sweep" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()
