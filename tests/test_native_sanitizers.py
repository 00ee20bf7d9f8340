"""The native FMUs' C under AddressSanitizer + UndefinedBehaviorSanitizer, a fuzzing host and
valgrind.

Each native FMU kind (the paper's controller, FMI 2 and 3; the paper plant, FMI 2 and 3; the
spiral tracker) is built with the project's builders; its ``sources/`` (the model, the FMI glue
and the generated C) are compiled together with ``tests/native_fuzz_host.c``, which calls the FMI
functions in random orders with random arguments (value references out of range, every kind,
NaN / inf / huge values, counts that do not match, NULL arrays, strings too long or NULL, doStep
at any time, terminate, reset, FMU states saved, restored, freed, serialized bytes cut, mutated
and made up). Under ASan/UBSan (``-fno-sanitize-recover``: the first finding ends the run) the
host must finish; under valgrind's memcheck (without the sanitizers) it must show no error and
no leak. The negative controls: the host's planted read past a heap block is reported by both.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytest.importorskip("casadi")
if shutil.which("gcc") is None:
    pytest.skip("no gcc", allow_module_level=True)

HOST = Path(__file__).resolve().parent / "native_fuzz_host.c"
TOKEN = "{native-fuzz-host}"
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer")
#: What the fuzzing hosts run: (seed, operations) under the sanitizers and under valgrind.
# one seed in the suite (the libFuzzer targets of tests/test_native_fuzz.py search the same surface
# under the same sanitizers, guided by coverage); three with -m slow
ASAN_RUNS = ((1, 20000),)
ASAN_RUNS_SLOW = ((1, 20000), (2, 20000), (3, 20000))
VALGRIND_RUN = (4, 3000)


def _build(kind: str, out: Path) -> Path:
    from rise_cbf.harness.build.native_controller import build_native_controller
    from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker
    from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION, PAPER_PLANT_REF

    return {"controller-fmi2": lambda: build_native_controller(PAPER_DESCRIPTION, out),
            "controller-fmi3": lambda: build_native_controller(PAPER_DESCRIPTION, out, fmi_version=3),
            "plant-fmi2": lambda: build_native_plant(PAPER_PLANT_REF, out),
            "plant-fmi3": lambda: build_native_plant(PAPER_PLANT_REF, out, fmi_version=3),
            "tracker-fmi2": lambda: build_native_tracker(out)}[kind]()


def _host(fmu: Path, folder: Path, sanitize: bool) -> tuple:
    """The fuzzing host compiled with the FMU's sources: (executable, number of variables)."""
    from fmpy import read_model_description

    from rise_cbf.harness.build.native_toolchain import fmi_headers

    md = read_model_description(str(fmu), validate=False)
    version = 3 if md.fmiVersion.startswith("3") else 2
    src = folder / "sources"
    if not src.is_dir():
        with zipfile.ZipFile(fmu) as z:
            z.extractall(folder)
    exe = folder / ("host_asan" if sanitize else "host")
    cmd = ["gcc", "-std=c99", "-g", "-O1", "-ffp-contract=off", *(SANITIZE if sanitize else ()), f"-I{src}",
           f"-I{fmi_headers()}", "-DCASADI_SYMBOL_EXPORT=", f'-DFG_GUID="{TOKEN}"', f"-DFUZZ_FMI={version}",
           "-o", str(exe), str(HOST), *sorted(str(p) for p in src.glob("*.c")), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return exe, len(md.modelVariables)


@pytest.fixture(scope="module", params=["controller-fmi2", "controller-fmi3", "plant-fmi2", "plant-fmi3",
                                        "tracker-fmi2"])
def fmu(request, tmp_path_factory) -> Path:
    return _build(request.param, tmp_path_factory.mktemp(request.param))


def _asan_env() -> dict:
    env = dict(os.environ)
    env["ASAN_OPTIONS"] = "detect_leaks=1:abort_on_error=0:exitcode=23"
    env["UBSAN_OPTIONS"] = "print_stacktrace=1:halt_on_error=1"
    return env


@pytest.mark.parametrize("runs", [pytest.param(ASAN_RUNS, id="one-seed"),
                                  pytest.param(ASAN_RUNS_SLOW, id="three-seeds", marks=pytest.mark.slow)])
def test_the_fuzzing_host_finds_nothing_under_asan_and_ubsan(fmu, tmp_path, runs):
    exe, nvar = _host(fmu, tmp_path, sanitize=True)
    for seed, operations in runs:
        proc = subprocess.run([str(exe), str(seed), str(operations), str(nvar), TOKEN], capture_output=True, text=True,
                              env=_asan_env(), timeout=600)
        assert proc.returncode == 0 and f"fuzz done: {operations} operations" in proc.stdout, \
            (seed, proc.returncode, proc.stdout[-2000:], proc.stderr[-6000:])
        steps = int(proc.stdout.split(" operations, ")[1].split(" steps")[0])
        assert steps > 0, proc.stdout  # the fuzz reaches the model's step, not only the refusals


def test_asan_reports_the_planted_overflow(fmu, tmp_path):
    """Negative control: the sanitizers are on in this build and report a read past a block
    (UBSan's object-size check or ASan's, whichever sees it first)."""
    exe, _ = _host(fmu, tmp_path, sanitize=True)
    proc = subprocess.run([str(exe), "--overflow"], capture_output=True, text=True, env=_asan_env(), timeout=120)
    reported = "heap-buffer-overflow" in proc.stderr or "insufficient space for an object" in proc.stderr
    assert proc.returncode != 0 and reported and "read " not in proc.stdout, (proc.returncode, proc.stderr[-2000:])


def _valgrind(exe: Path, *args) -> subprocess.CompletedProcess:
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("valgrind is not installed")
    return subprocess.run([valgrind, "--error-exitcode=9", "--leak-check=full", "--errors-for-leak-kinds=definite",
                           str(exe), *args], capture_output=True, text=True, timeout=900)


def test_the_fuzzing_host_is_valgrind_clean(fmu, tmp_path):
    exe, nvar = _host(fmu, tmp_path, sanitize=False)
    seed, operations = VALGRIND_RUN
    proc = _valgrind(exe, str(seed), str(operations), str(nvar), TOKEN)
    assert proc.returncode == 0 and f"fuzz done: {operations} operations" in proc.stdout, \
        (proc.returncode, proc.stdout[-2000:], proc.stderr[-6000:])
    assert "ERROR SUMMARY: 0 errors" in proc.stderr, proc.stderr[-6000:]


def test_valgrind_reports_the_planted_overflow(tmp_path_factory):
    """Negative control of valgrind's run (one kind: the control is the host's, not the FMU's)."""
    folder = tmp_path_factory.mktemp("valgrind_control")
    exe, _ = _host(_build("tracker-fmi2", folder), folder, sanitize=False)
    proc = _valgrind(exe, "--overflow")
    assert proc.returncode == 9 and "Invalid read" in proc.stderr, (proc.returncode, proc.stderr[-2000:])


#: The native tests run against sanitized builds (RISE_CBF_NATIVE_SANITIZE): the controller's
#: steps against the Python FMU's, its lifecycle (reset, two instances, a refused input), its FMU
#: state (round trips, changed bytes, re-sealed states with a broken field), FMI 2 and FMI 3.
SANITIZED_TESTS = ("tests/test_native_controller.py", "tests/test_native_state_fields.py")
SANITIZED_SELECTION = ("pushed_loop or reset_reruns or two_instances or serialization_round_trip or "
                       "fmi3_state_round_trip or changed_byte or nan_input or (resealed and controller)")


def test_the_native_tests_pass_against_sanitized_builds(tmp_path, monkeypatch):
    """The selected native tests in a child pytest whose process preloads the ASan runtime
    (the host is Python), against the native FMUs built with ``RISE_CBF_NATIVE_SANITIZE=1``:
    they pass, and the sanitizers wrote no report (``log_path``). The sanitized builds are made
    here first (CasADi, which generates their C, cannot be loaded under ASan: it dlopens with
    RTLD_DEEPBIND), so that the child finds them in the session's build cache. Negative control:
    the binaries carry the ASan runtime (a NEEDED entry) and the plain builds do not."""
    from rise_cbf.harness.build.native_controller import build_native_controller
    from rise_cbf.harness.build.native_toolchain import SANITIZE_ENV
    from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION

    if not os.environ.get("RISE_CBF_BUILD_CACHE"):
        pytest.skip("no session build cache to hand the sanitized builds to the child")
    monkeypatch.setenv(SANITIZE_ENV, "1")
    sanitized = [build_native_controller(PAPER_DESCRIPTION, tmp_path / "b2"),
                 build_native_controller(PAPER_DESCRIPTION, tmp_path / "b3", fmi_version=3)]
    for fmu in sanitized:
        with zipfile.ZipFile(fmu) as z:
            so = next(n for n in z.namelist() if n.endswith(".so"))
            z.extract(so, tmp_path / "x")
        needed = subprocess.run(["readelf", "-d", str(tmp_path / "x" / so)], capture_output=True, text=True).stdout
        assert "libasan" in needed, needed[-1000:]
    runtime = subprocess.run(["gcc", "-print-file-name=libasan.so"], capture_output=True, text=True).stdout.strip()
    assert Path(runtime).is_file(), runtime
    reports = tmp_path / "reports"
    env = dict(os.environ, LD_PRELOAD=runtime, ASAN_OPTIONS=f"detect_leaks=0:exitcode=23:log_path={reports}",
               UBSAN_OPTIONS=f"print_stacktrace=1:halt_on_error=1:log_path={reports}")
    env.pop("PYTEST_ADDOPTS", None)
    root = Path(__file__).resolve().parent.parent
    proc = subprocess.run([sys.executable, "-m", "pytest", "-n", "0", "-p", "no:cacheprovider", "-q", "-m",
                           "not slow", "-k", SANITIZED_SELECTION, *SANITIZED_TESTS], cwd=root, env=env,
                          capture_output=True, text=True, timeout=900)
    found = sorted(reports.parent.glob(reports.name + "*"))
    texts = [p.read_text(errors="replace")[-3000:] for p in found]
    missed = any("RTLD_DEEPBIND" in text for text in texts)  # the child missed the cache and imported CasADi
    assert proc.returncode == 0 and not found, (proc.returncode, "a build missed the cache" if missed else "",
                                                 proc.stdout[-3000:], texts)
    passed = int(proc.stdout.rsplit(" passed", 1)[0].split()[-1])
    assert passed >= 10, proc.stdout[-2000:]
