"""clang's libFuzzer over the FMI surface of every native FMU, under ASan and UBSan (issue 20).

Each native FMU (the paper's controller FMI 2 and 3, the paper plant FMI 2 and 3, the spiral
tracker) is compiled into a libFuzzer target (harness/build/native_fuzz.py with
tests/native_fuzz_host.c): the input drives FMI calls on one to three instances at once -- set /
get with extreme and non-finite values, out-of-range and repeated value references, wrong counts
and NULL arrays, doStep at bad times and steps, calls out of the state machine, FMU states got,
set, freed, serialized, deserialized from mutated and cut bytes, and re-sealed (payload bytes
changed, the CRC-32C recomputed) so that the field checks judge them. CI runs each target
(built at -O0: a third of the compile time) for FUZZ_SECONDS from the committed seed corpus
(tests/data/fuzz_corpus/<kind>/): no finding, and the inputs of every earlier finding
(tests/data/fuzz_regressions/, a folder per kind) run clean.
bench/fuzz_native.py runs them a minute each (docs/failure_policy.md has the figures).
Negative control: a target with a planted heap overflow behind a one-byte guard is caught.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from rise_cbf.harness.build.native_fuzz import build_target, run_target
from rise_cbf.harness.build.native_toolchain import NativeBuildError

if shutil.which("clang") is None and shutil.which("clang-14") is None:
    pytest.skip("no clang (apt-get install clang libfuzzer-14-dev libclang-rt-14-dev)", allow_module_level=True)

HOST = Path(__file__).resolve().parent / "native_fuzz_host.c"
DATA = Path(__file__).resolve().parent / "data"
FUZZ_SECONDS = 2


@pytest.mark.parametrize("kind", ["controller-fmi2", "controller-fmi3", "plant-fmi2", "plant-fmi3", "tracker-fmi2"])
def test_the_fuzzer_finds_nothing_in_a_native_fmu(kind, native_fmus, tmp_path):
    try:
        exe = build_target(native_fmus[kind], tmp_path / "target", HOST, optimize="-O0")
    except NativeBuildError as err:
        pytest.fail(str(err))  # clang is there: a target that does not build is a failure
    regressions = sorted(p for p in (DATA / "fuzz_regressions" / kind).glob("*") if p.is_file())
    if regressions:
        again = run_target(exe, tmp_path / "unused", 60, tmp_path / "regressions", inputs=regressions)
        assert again.returncode == 0 and again.crashes == [], again.log[-4000:]
    seeds = DATA / "fuzz_corpus" / kind
    assert seeds.is_dir() and any(seeds.iterdir()), f"no seed corpus in {seeds}"
    corpus = tmp_path / "corpus"
    shutil.copytree(seeds, corpus)
    run = run_target(exe, corpus, FUZZ_SECONDS, tmp_path / "crashes")
    assert run.returncode == 0 and run.crashes == [], run.log[-4000:]
    assert run.executions > 100 and run.edges > 100, run.log[-2000:]  # it ran, and reached the model


def test_the_fuzzer_catches_a_planted_overflow(native_fmus, tmp_path):
    exe = build_target(native_fmus["tracker-fmi2"], tmp_path / "target", HOST, defines=("FUZZ_PLANTED",),
                       optimize="-O0")
    run = run_target(exe, tmp_path / "corpus", 30, tmp_path / "crashes")
    assert run.returncode != 0 and run.crashes and "heap-buffer-overflow" in run.log, run.log[-3000:]
