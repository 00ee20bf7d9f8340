"""libFuzzer targets over the FMI surface of a native FMU, and their runs (issue 20).

A target is the FMU's ``sources/`` (its model, the FMI glue and the generated C) compiled by
clang with ``-fsanitize=fuzzer,address,undefined`` together with a fuzzing host built for
libFuzzer (``tests/native_fuzz_host.c`` with ``FUZZ_LIBFUZZER``: the fuzzer's input drives
FMI calls on one to three instances). :func:`run_target` runs one for a time budget from a
corpus and reads libFuzzer's figures: executions, edges covered (``cov``), features (``ft``)
and the crash files it wrote. tests/test_native_fuzz.py runs each target a few seconds in CI,
bench/fuzz_native.py a minute each.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description

from rise_cbf.harness.build.native_toolchain import NativeBuildError, fmi_headers

#: clang's flags of a target: libFuzzer, ASan and UBSan (the first finding ends the run).
FUZZ_FLAGS = ("-g", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all",
              "-fno-omit-frame-pointer", "-ffp-contract=off", "-w")
#: What installs clang's libFuzzer (Debian).
FUZZ_HINT = "apt-get install clang libfuzzer-14-dev libclang-rt-14-dev"


@dataclass(frozen=True)
class FuzzRun:
    """What one libFuzzer run reported."""

    executions: int
    edges: int        # libFuzzer's cov: edges of the instrumented code covered
    features: int     # libFuzzer's ft
    crashes: list     # the crash / leak / timeout files it wrote
    returncode: int
    log: str


def clang() -> str:
    """The clang that builds the targets; NativeBuildError saying what to install without one."""
    found = shutil.which("clang") or shutil.which("clang-14")
    if not found:
        raise NativeBuildError(f"clang not found: {FUZZ_HINT}")
    return found


def build_target(fmu: Path, folder: Path, host: Path, defines=(), optimize: str = "-O1") -> Path:
    """The libFuzzer target of ``fmu`` in ``folder`` (the FMU's sources compiled with ``host``);
    ``defines``: extra ``NAME`` or ``NAME=VALUE`` for the host; ``optimize``: "-O1" (the long
    runs) or "-O0" (a third of the compile time, for the short ones). NativeBuildError if clang
    fails."""
    md = read_model_description(str(fmu), validate=False)
    version = 3 if md.fmiVersion.startswith("3") else 2
    token = md.guid if version == 2 else md.instantiationToken
    folder = Path(folder)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder, [n for n in z.namelist() if n.startswith("sources/")])
    src = folder / "sources"
    exe = folder / "fuzz_target"
    cmd = [clang(), optimize, *FUZZ_FLAGS, f"-I{src}", f"-I{fmi_headers()}", "-DCASADI_SYMBOL_EXPORT=", "-DFUZZ_LIBFUZZER",
           f"-DFUZZ_FMI={version}", f"-DFUZZ_NVAR={len(md.modelVariables)}", f'-DFG_GUID="{token}"',
           *(f"-D{d}" for d in defines), "-o", str(exe), str(host), *sorted(str(p) for p in src.glob("*.c")), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"clang failed ({proc.returncode}) building the fuzz target of {fmu.name}:\n"
                               f"{proc.stderr[-4000:]}\n(libFuzzer: {FUZZ_HINT})")
    return exe


def _last(pattern: str, text: str) -> int:
    found = re.findall(pattern, text)
    return int(found[-1]) if found else 0


def run_target(exe: Path, corpus: Path, seconds: int, artifacts: Path, seed: int = 1, inputs=()) -> FuzzRun:
    """Run a target for ``seconds`` from ``corpus`` (a folder it adds to), its crash files into
    ``artifacts``; with ``inputs`` (files), run exactly those once instead (regressions)."""
    artifacts = Path(artifacts)
    artifacts.mkdir(parents=True, exist_ok=True)
    if not inputs:
        Path(corpus).mkdir(parents=True, exist_ok=True)
    cmd = [str(exe), f"-artifact_prefix={artifacts}/", "-print_final_stats=1"]
    if inputs:
        cmd += [str(p) for p in inputs]
    else:
        cmd += [f"-max_total_time={seconds}", f"-seed={seed}", "-max_len=4096", "-rss_limit_mb=2048", str(corpus)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 600)
    log = proc.stderr
    return FuzzRun(executions=_last(r"stat::number_of_executed_units:\s+(\d+)", log),
                   edges=_last(r"cov: (\d+)", log), features=_last(r"ft: (\d+)", log),
                   crashes=sorted(str(p) for p in artifacts.iterdir()), returncode=proc.returncode, log=log)


__all__ = ["FUZZ_FLAGS", "FUZZ_HINT", "FuzzRun", "build_target", "clang", "run_target"]
