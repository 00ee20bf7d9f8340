"""Errors that reach the user (issue 11, item 5): exceptions that cross the process pool
keep their type and message, a failed run writes nothing and says so, ``--out`` folders
holding another run's results and ``--workers`` below 1 are refused."""
import json
import pickle
import threading

import pytest

from rise_cbf.harness.cli import main
from rise_cbf.harness.fmi.fmi2_instance import FmuCallError
from rise_cbf.harness.runs.processes import TaskError, error_text, portable_error, run_in_processes


class _Unpicklable(RuntimeError):
    """An exception that cannot cross a process boundary as itself: it holds a lock
    (whatever else patches exception pickling, as tblib does once dask is imported)."""

    def __init__(self, name, value):
        self.lock = threading.Lock()
        super().__init__(f"invalid parameter '{name}': got {value}")


def _raise_unpicklable(slot, name):
    raise _Unpicklable(name, -1.0)


def _raise_fmu_call_error(slot, name):
    raise FmuCallError("controller", "fmi2ExitInitializationMode", "error", 0.5, [f"[error] bad {name}"])


def _through_a_pipe(obj):
    """``obj`` sent through a multiprocessing pipe, the transport of a process pool (it
    pickles on one end and rebuilds on the other)."""
    from multiprocessing import Pipe

    sender, receiver = Pipe()
    try:
        sender.send(obj)
        return receiver.recv()
    finally:
        sender.close()
        receiver.close()


def test_fmu_call_error_survives_a_pickle_round_trip():
    err = FmuCallError("controller", "fmi2DoStep", "error", 1.25, ["[error] invalid parameter 'beta'"],
                       detail=" (detail)")
    back = _through_a_pipe(err)
    assert type(back) is FmuCallError and str(back) == str(err)
    assert (back.instance, back.function, back.status, back.time, back.log) == \
        ("controller", "fmi2DoStep", "error", 1.25, ["[error] invalid parameter 'beta'"])
    assert portable_error(err) is err


def test_negative_control_an_unpicklable_exception_is_sent_as_text():
    err = _Unpicklable("beta", -1.0)
    with pytest.raises(TypeError):
        pickle.dumps(err)
    portable = portable_error(err)
    assert isinstance(portable, TaskError) and portable is not err
    back = _through_a_pipe(portable)
    assert error_text(back) == "_Unpicklable: invalid parameter 'beta': got -1.0"


def test_a_worker_exception_reaches_the_parent_with_its_message():
    outcomes = run_in_processes(_raise_unpicklable, [("beta",)], 1, workers=1, show_progress=False)
    (result, error), = outcomes
    assert result is None and isinstance(error, TaskError), error
    assert "invalid parameter 'beta': got -1.0" in error_text(error)
    outcomes = run_in_processes(_raise_fmu_call_error, [("k_b",)], 1, workers=1, show_progress=False)
    (result, error), = outcomes
    assert isinstance(error, FmuCallError) and "bad k_b" in str(error) and error.time == 0.5


@pytest.mark.parametrize("workers", [0, -2, "x"])
def test_run_in_processes_refuses_workers_below_one(workers):
    with pytest.raises(ValueError, match="expected an integer >= 1"):
        run_in_processes(_raise_unpicklable, [("beta",)], 1, workers=workers, show_progress=False)


def test_run_with_an_out_of_range_parameter_fails_with_the_fmu_message(tmp_path, capsys):
    out = tmp_path / "r"
    code = main(["run", "robot", "--set", "beta=-1", "--stop-time", "0.1", "--out", str(out), "--no-progress"])
    captured = capsys.readouterr()
    assert code == 1
    assert "invalid parameter 'beta': got -1.0, expected beta >= 0" in captured.err
    assert "BrokenProcessPool" not in captured.err + captured.out
    assert "wrote" not in captured.out
    assert not (out / "summary.json").exists() and not list(out.glob("*.csv")) and not list(out.glob("*.png"))


def test_wrote_lists_what_was_written_and_out_with_results_is_refused(tmp_path, capsys):
    out = tmp_path / "r"
    argv = ["run", "robot", "--stop-time", "0.05", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary[0]["csv"] and len(summary[0]["plots"]) == 4    # states, d_tilde, barrier, x-y
    assert f"wrote {out / 'summary.json'}, 1 CSV and 4 PNG plots into {out}" in printed
    before = (out / "summary.json").read_bytes()
    assert main(argv) == 2                                   # another run's results are there
    assert "pass --force" in capsys.readouterr().err and (out / "summary.json").read_bytes() == before
    for command in (["paper", "--cases", "rise"], ["matrix", "--scenarios", "robot"]):
        assert main(command + ["--out", str(out), "--no-progress"]) == 2
        assert "holding another run's results (summary.json)" in capsys.readouterr().err
    assert main(argv + ["--force", "--set", "beta=0.5"]) == 0
    assert json.loads((out / "summary.json").read_text())[0]["beta"] == 0.5


@pytest.mark.parametrize("command", [["run", "robot"], ["paper"], ["matrix"]])
@pytest.mark.parametrize("workers", ["0", "-1"])
def test_workers_below_one_is_refused(tmp_path, capsys, command, workers):
    with pytest.raises(SystemExit) as info:
        main(command + ["--workers", workers, "--out", str(tmp_path)])
    assert info.value.code == 2
    assert f"got '{workers}', expected an integer >= 1" in capsys.readouterr().err
