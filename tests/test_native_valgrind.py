"""valgrind's memcheck over 1,000 lifecycle cycles of every native FMU (issue 20): instantiate,
initialize, set the inputs, step, get / serialize / deserialize / set the FMU state, reset,
initialize and step again, terminate, free (tests/native_lifecycle_host.c, a C host compiled
with the FMU's sources): 0 errors and no definite leak, FMI 2 and FMI 3.

The controllers' 1,000 cycles take about 30 s each under memcheck (75 KB states serialized,
checksummed and checked field by field four times a cycle): CI runs 100 of them, ``-m slow``
the 1,000; the plants and the tracker run 1,000 in CI.

Negative control: the host's ``--leak`` run leaves its last instance unfreed, and memcheck
reports it as definitely lost (the exit code of --error-exitcode).
"""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

from fmpy import read_model_description

pytest.importorskip("casadi")
if shutil.which("gcc") is None or shutil.which("valgrind") is None:
    pytest.skip("no gcc or no valgrind", allow_module_level=True)

HOST = Path(__file__).resolve().parent / "native_lifecycle_host.c"
CYCLES = 1000
#: The cycles CI runs per kind (``-m slow``: CYCLES for every kind).
CI_CYCLES = {"controller-fmi2": 100, "controller-fmi3": 100, "plant-fmi2": CYCLES, "plant-fmi3": CYCLES,
             "tracker-fmi2": CYCLES}
VALGRIND = ("valgrind", "--error-exitcode=9", "--leak-check=full", "--errors-for-leak-kinds=definite",
            "--show-leak-kinds=definite")


def lifecycle_host(fmu: Path, folder: Path) -> tuple:
    """The lifecycle host compiled with the FMU's sources: (executable, its arguments after
    CYCLES: the GUID / instantiation token and the Real inputs' value references)."""
    from rise_cbf.harness.build.native_toolchain import fmi_headers

    md = read_model_description(str(fmu), validate=False)
    version = 3 if md.fmiVersion.startswith("3") else 2
    token = md.guid if version == 2 else md.instantiationToken
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    src = folder / "sources"
    exe = folder / "lifecycle"
    cmd = ["gcc", "-std=c99", "-g", "-O1", "-ffp-contract=off", f"-I{src}", f"-I{fmi_headers()}",
           "-DCASADI_SYMBOL_EXPORT=", f'-DFG_GUID="{token}"', f"-DFUZZ_FMI={version}", "-o", str(exe), str(HOST),
           *sorted(str(p) for p in src.glob("*.c")), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-4000:]
    inputs = [str(v.valueReference) for v in md.modelVariables
              if v.causality == "input" and v.type in ("Real", "Float64")]
    assert inputs, "the FMU has Real inputs"
    return exe, [token, *inputs]


def _memcheck(fmu: Path, folder: Path, cycles: int) -> None:
    exe, args = lifecycle_host(fmu, folder)
    proc = subprocess.run([*VALGRIND, str(exe), str(cycles), *args], capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0 and f"lifecycle done: {cycles} cycles" in proc.stdout, \
        (proc.returncode, proc.stdout[-1000:], proc.stderr[-4000:])
    assert "ERROR SUMMARY: 0 errors" in proc.stderr, proc.stderr[-3000:]
    assert "All heap blocks were freed" in proc.stderr or "definitely lost: 0 bytes" in proc.stderr or \
        "definitely lost" not in proc.stderr, proc.stderr[-3000:]


@pytest.mark.parametrize("kind", sorted(CI_CYCLES))
def test_lifecycles_are_valgrind_clean(kind, native_fmus, tmp_path):
    _memcheck(native_fmus[kind], tmp_path, CI_CYCLES[kind])


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["controller-fmi2", "controller-fmi3"])
def test_a_thousand_controller_lifecycles_are_valgrind_clean(kind, native_fmus, tmp_path):
    _memcheck(native_fmus[kind], tmp_path, CYCLES)


def test_valgrind_reports_the_lifecycle_hosts_planted_leak(native_fmus, tmp_path):
    exe, args = lifecycle_host(native_fmus["tracker-fmi2"], tmp_path)
    proc = subprocess.run([*VALGRIND, str(exe), "--leak", "2", *args], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 9 and "definitely lost" in proc.stderr, (proc.returncode, proc.stderr[-3000:])
