"""The portability mode (docs/developers.md#reproducibility-contract): every test marked
``record`` (a comparison with a stored record or across backends) runs a second time in a
numeric environment whose last bits differ, the way another machine's do:

* ``RISE_CBF_PERTURB_ULPS=1``: every library plant's derivative moves by one ulp
  (plants/numeric_perturbation.py), as another libm would make it;
* ``OPENBLAS_CORETYPE``: another OpenBLAS kernel than the one picked for this CPU (the DNN's
  matrix products round differently), as another CPU would.

A test that passes only where its record was made fails here on every machine
(``test_golden_records.py`` shows that an exact comparison does). The second run is a child
pytest of the same suite, so the README's one test command runs both.
"""
from __future__ import annotations

import os
import platform
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Variables of the outer run that must not reach the child run.
CLEARED = ("PYTEST_ADDOPTS", "PYTEST_XDIST_WORKER", "PYTEST_XDIST_WORKER_COUNT", "PYTEST_XDIST_TESTRUNUID",
           "PYTEST_CURRENT_TEST")


def other_blas_kernel(environ) -> str | None:
    """An OpenBLAS kernel every CPU of this architecture runs, other than the one in force:
    Prescott (SSE3) on x86-64, ARMV8 on ARM64; None elsewhere."""
    machine = platform.machine().lower()
    current = environ.get("OPENBLAS_CORETYPE", "")
    if machine in ("x86_64", "amd64"):
        return "Nehalem" if current.lower() == "prescott" else "Prescott"
    if machine in ("aarch64", "arm64"):
        return "NEOVERSEN1" if current.upper() == "ARMV8" else "ARMV8"
    return None


def portability_environment(environ) -> dict:
    env = {k: v for k, v in environ.items() if k not in CLEARED}
    env["RISE_CBF_PERTURB_ULPS"] = "1"
    kernel = other_blas_kernel(environ)
    if kernel:
        env["OPENBLAS_CORETYPE"] = kernel
    return env


def test_record_tests_pass_in_the_portability_mode(tmp_path):
    # RISE_CBF_BUILD_CACHE passes on: the child reuses this worker's builds while it waits
    env = portability_environment(os.environ)
    cmd = [sys.executable, "-m", "pytest", "-m", "record and not slow", "-p", "no:cacheprovider", "-o", "addopts=",
           "-n", "0", "-q", "-rfEs", "--basetemp", str(tmp_path / "run"), str(ROOT / "tests")]
    # no stdin: under pytest-xdist this worker's stdin is its channel to the controller
    proc = subprocess.run(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                          timeout=1500)
    tail = "\n".join(proc.stdout.splitlines()[-150:]) + proc.stderr[-4000:]
    print(f"portability mode: RISE_CBF_PERTURB_ULPS=1 OPENBLAS_CORETYPE={env.get('OPENBLAS_CORETYPE')}\n{tail}")
    assert proc.returncode == 0, tail
    counts = {word: int(n) for n, word in re.findall(r"(\d+) (passed|failed|skipped|error|errors)", tail)}
    assert counts.get("passed", 0) >= 10 and not counts.get("failed") and not counts.get("skipped"), counts


def test_the_portability_environment_changes_the_numbers():
    env = portability_environment({"OPENBLAS_CORETYPE": "Prescott", "PYTEST_ADDOPTS": "-x"})
    assert env["RISE_CBF_PERTURB_ULPS"] == "1" and "PYTEST_ADDOPTS" not in env
    if platform.machine().lower() in ("x86_64", "amd64"):
        assert env["OPENBLAS_CORETYPE"] == "Nehalem"
        assert portability_environment({})["OPENBLAS_CORETYPE"] == "Prescott"


def test_a_bad_perturbation_setting_is_refused_with_its_value():
    import pytest

    from rise_cbf.plants.numeric_perturbation import ENV_VAR, ulps_from_environment

    assert ulps_from_environment({}) == 0 and ulps_from_environment({ENV_VAR: " -3 "}) == -3
    for bad in ("one", "1.5", "65", "-1000"):
        with pytest.raises(ValueError, match=rf"{ENV_VAR}: got '{re.escape(bad)}', expected an integer from -64 to 64"):
            ulps_from_environment({ENV_VAR: bad})


def test_the_cli_says_when_the_hook_is_on(monkeypatch, capsys):
    import rise_cbf.plants.numeric_perturbation as perturbation
    from rise_cbf.harness.cli import main

    monkeypatch.setattr(perturbation, "ULPS", 2)
    assert main(["paper", "--cases", "nothing"]) == 2
    err = capsys.readouterr().err
    assert "warning: RISE_CBF_PERTURB_ULPS=2: every library plant's derivative is moved by 2 ulp(s)" in err
    monkeypatch.setattr(perturbation, "ULPS", 0)
    main(["paper", "--cases", "nothing"])
    assert "RISE_CBF_PERTURB_ULPS" not in capsys.readouterr().err
