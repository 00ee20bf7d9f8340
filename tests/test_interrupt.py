"""Ctrl-C during a run: the command stops, says so (exit 130) and leaves complete files
for what it recorded, as a terminal's SIGINT to the whole process group would."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _interrupt_when(args, ready, timeout=180.0, delay=2.0):
    env = dict(os.environ)
    # preexec: a terminal's default SIGINT (a test run started in the background inherits it
    # ignored, and the CLI would never see the Ctrl-C)
    proc = subprocess.Popen([sys.executable, "-m", "rise_cbf.harness.cli", *args], cwd=str(ROOT), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + timeout
    while not ready():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            out, err = proc.communicate()
            pytest.fail(f"the run ended or stalled before it could be interrupted:\n{out}\n{err}")
        time.sleep(0.2)
    time.sleep(delay)  # well inside the loop
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def test_ctrl_c_in_run_writes_the_partial_run(tmp_path):
    out = tmp_path / "res"
    code, stdout, stderr = _interrupt_when(["run", "robot", "--stop-time", "600", "--out", str(out), "--no-progress"],
                                           lambda: any((out / "ssp").glob("*.ssp")))
    assert code == 130, stderr
    assert "interrupted by the user" in stderr
    (summary,) = json.loads((out / "summary.json").read_text())
    assert summary["completed"] is False and summary["error"].startswith("interrupted by the user at t = ")
    rows = (out / summary["csv"]).read_text().splitlines()
    assert summary["steps"] > 100 and len(rows) > 10
    assert all((out / png).read_bytes()[:4] == b"\x89PNG" for png in summary["plots"])


def test_ctrl_c_in_paper_keeps_finished_work_and_names_what_did_not_start(tmp_path):
    out = tmp_path / "paper"
    code, stdout, stderr = _interrupt_when(
        ["paper", "--stop-time", "50", "--cases", "rise,robust,dnn-only", "--workers", "2", "--out", str(out),
         "--no-progress"], lambda: all((out / "ssp" / f"paper-{c}.ssp").is_file() for c in ("rise", "robust")),
        delay=5.0)   # the SSPs exist before the two worker processes have started and stepped
    assert code == 130, stderr
    rise, robust, dnn_only = json.loads((out / "summary.json").read_text())
    for s in (rise, robust):  # running when interrupted: partial, verdicts on what was recorded
        assert s["completed"] is False and s["error"].startswith("interrupted by the user at t = ")
        assert s["steps"] > 0 and (out / s["csv"]).is_file() and "max_barrier" in s
    # queued: cancelled, or (when the pool had already handed it to a worker) stopped at t = 0
    assert dnn_only["error"] in ("interrupted by the user before this run started", "interrupted by the user at t = 0")



def test_ctrl_c_in_sweep_writes_the_points_that_finished(tmp_path):
    import csv

    out = tmp_path / "sweep"
    betas = ",".join(str(0.25 * (i + 1)) for i in range(16))
    code, stdout, stderr = _interrupt_when(
        ["sweep", "--scenarios", "robot", "--vary", f"beta={betas}", "--stop-time", "10", "--workers", "1",
         "--out", str(out), "--no-progress"], lambda: _journal_lines(out) >= 1, delay=0.5)
    assert code == 130, stderr
    assert "interrupted by the user" in stderr
    with open(out / "sweep.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 16
    done = [r for r in rows if r["completed"] == "True"]
    stopped = [r for r in rows if r["completed"] != "True"]
    assert done and stopped  # some finished (with their verdicts), the rest reported as not run
    assert all(r["safe"] in ("True", "False") for r in done)
    assert all(r["error"] == "interrupted by the user before this point finished" for r in stopped)
    # the journal holds the points that finished, one JSON line each, as they finished
    journal = [json.loads(line) for line in (out / "points.jsonl").read_text().splitlines()]
    assert sorted(r["point"] for r in journal) == sorted(int(r["point"]) for r in done)


def _journal_lines(out: Path) -> int:
    # ready once a point has finished (a fixed delay raced the cluster's start on a slow machine)
    try:
        return len((out / "points.jsonl").read_text().splitlines())
    except FileNotFoundError:
        return 0
