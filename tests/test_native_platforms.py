"""Native FMUs for every platform (issue 22): Windows x64 and ARM64 Linux binaries from cross
compilers, run by our C host (harness/engines/fmi_host.c) under wine and qemu, and the source FMU.

The paper's native controller (FMI 2: linux64, win64; FMI 3: x86_64-linux, x86_64-windows,
aarch64-linux), the paper plant (the same) and the spiral tracker (FMI 2) are built once with
every platform. The C host runs, on each platform, in one process per platform (wine starts
once, in the session's prefix):

* the controller alone along the recorded input trace of the paper loop (x, u_nom of every
  step, written as the bits of the doubles), twice: the 'dnn-rise' preset (floored bound), and
  the sampled bound with the monitor on (``bound_form='sampled'``, ``monitor_hold=0.5``, window 3);
* the whole paper loop all-native, tracker -> controller -> plant, Gauss-Seidel, h = 1e-3 s,
  2000 steps, both settings (ARM64: the FMI 3 controller and plant, the FMI 2 tracker compiled
  for ARM64 from its sources/, as FMI 2 has no ARM64 platform name).

The records of every platform give the same verdicts as Linux x86-64's (fault, QP status,
guarantee and monitor trips at every step, the QP's active rows and events in total, max B
<= 0) and every Real column stays within the reproducibility contract's tolerance
(tests/contract.py: 10 times the largest deviation the study measured for that column in the
paper's 2 s runs, at least 1e-12 of its magnitude); the deviations are printed (docs/native_controller.md
records them). Negative control: the Linux loop with beta 1 % higher is outside the tolerance.
"""
from __future__ import annotations

import shutil
import subprocess
import uuid
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi")
if shutil.which("gcc") is None and shutil.which("cc") is None:
    pytest.skip("no C compiler", allow_module_level=True)

from contract import tolerance, worst_of  # noqa: E402
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.build import build_platform_binary  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from rise_cbf.harness.build.native_controller import build_native_controller  # noqa: E402
from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker  # noqa: E402
from rise_cbf.harness.build.native_platforms import NativeBuildError, PLATFORMS, fmu_facts  # noqa: E402
from rise_cbf.harness.build.native_toolchain import cross_platforms  # noqa: E402
from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION  # noqa: E402
from rise_cbf.harness.cli import main  # noqa: E402
from rise_cbf.harness.engines import platform_host  # noqa: E402
from rise_cbf.harness.engines.platform_host import HostJob, run_jobs  # noqa: E402
from rise_cbf.scenarios.library import PAPER_PRESETS, SCENARIOS  # noqa: E402

ALL = "linux64,win64,aarch64-linux"
STEPS, H = 2000, 1e-3
CONTROLLER_OUTPUTS = ("u[1]", "u[2]", "x_hat[1]", "x_hat[2]", "d_hat[1]", "d_hat[2]", "f_hat[1]", "f_hat[2]",
                      "B[1]", "B[2]", "B[3]", "B[4]", "d_ub", "du_norm", "x_tilde_norm", "qp_residual", "slack",
                      "d_residual", "qp_status", "n_active", "fault", "qp_events", "guarantee", "monitor_trips")
INPUTS = ("x[1]", "x[2]", "u_nom[1]", "u_nom[2]")
#: verdicts at every step / in total (the contract's verdicts and counts)
EVERY_STEP = ("controller.fault", "controller.qp_status", "controller.guarantee", "controller.monitor_trips")
IN_TOTAL = ("controller.n_active", "controller.qp_events")
#: the two controller settings: the paper's 'dnn-rise' preset, and the sampled bound with the monitor on
SETTINGS = {"dnn-rise": dict(PAPER_PRESETS["dnn-rise"].controller_parameters),
            "sampled": {**PAPER_PRESETS["rise"].controller_parameters, "bound_form": "sampled", "monitor_hold": 0.5,
                        "sampled_window": 3}}
#: the CSV column of the contract's study each recorded column is compared as
STUDY_NAME = {"controller.x[1]": "plant.x[1]", "controller.x[2]": "plant.x[2]",
              "controller.u_nom[1]": "tracker.u_nom[1]", "controller.u_nom[2]": "tracker.u_nom[2]"}


def _missing():
    return {name: platform_host.problem(name) for name in PLATFORMS if platform_host.problem(name)}


@pytest.fixture(scope="module")
def wine(tmp_path_factory):
    """(prefix, the process making it): one wine prefix for the session, made in the background
    while the FMUs build (its first start: seconds, ~700 MB), its server kept running, all removed after."""
    missing = _missing()
    if missing:
        pytest.skip(f"cross tools missing (.ci/run installs them): {missing}")
    prefix = tmp_path_factory.mktemp("wine")
    making = platform_host.start_wine(prefix)
    yield prefix, making
    making.wait(timeout=120)
    platform_host.stop_wine(prefix)
    shutil.rmtree(prefix, ignore_errors=True)


@pytest.fixture(scope="module")
def fmus(wine, tmp_path_factory):
    """Every platform's controller (FMI 2 and 3), paper plant (FMI 2 and 3) and tracker (FMI 2)."""
    out = tmp_path_factory.mktemp("platform_fmus")
    plant = SCENARIOS["paper"].plant_ref
    return {"controller2": build_native_controller(PAPER_DESCRIPTION, out, 2, ALL),
            "controller3": build_native_controller(PAPER_DESCRIPTION, out, 3, ALL),
            "plant2": build_native_plant(plant, out, 2, ALL), "plant3": build_native_plant(plant, out, 3, ALL),
            "tracker2": build_native_tracker(out, ALL)}


def _loop(fmus, platform, fmi, params, folder):
    """The paper loop, tracker -> controller -> plant (FMI ``fmi`` controller and plant)."""
    job = HostJob(H, STEPS)
    it = job.add(fmus["tracker2"], platform, folder / "tracker2", "tracker")
    ic = job.add(fmus[f"controller{fmi}"], platform, folder / f"controller{fmi}", "controller")
    ip = job.add(fmus[f"plant{fmi}"], platform, folder / f"plant{fmi}", "plant")
    for name, value in params.items():
        job.set(ic, name, value)
    job.set(ip, "integrator", "euler")
    job.refuse_other_token(ic)
    for n in ("x[1]", "x[2]"):
        job.connect(it, n, ip, n)
        job.connect(ic, n, ip, n)
    for n in ("u_nom[1]", "u_nom[2]"):
        job.connect(ic, n, it, n)
    for n in ("u[1]", "u[2]"):
        job.connect(ip, n, ic, n)
    for n in INPUTS:
        job.record(ic, n, "in")
    for n in CONTROLLER_OUTPUTS:
        job.record(ic, n)
    for n in ("x[1]", "x[2]", "d_true[1]", "d_true[2]"):
        job.record(ip, n)
    return job


def _trace(fmus, platform, fmi, params, trace, folder):
    """The controller alone along a recorded trace of its inputs."""
    job = HostJob(H, STEPS)
    ic = job.add(fmus[f"controller{fmi}"], platform, folder / f"controller{fmi}", "controller")
    for name, value in params.items():
        job.set(ic, name, value)
    job.refuse_other_token(ic)
    for j, n in enumerate(INPUTS):
        job.from_trace(ic, n, j)
    for n in CONTROLLER_OUTPUTS:
        job.record(ic, n)
    job.trace = trace
    return job


@pytest.fixture(scope="module")
def runs(fmus, wine, tmp_path_factory):
    """{platform: {(kind, fmi, setting): HostRecord}}, with Linux x86-64's ``reference`` loops and
    the negative control (beta 1 % higher)."""
    work = tmp_path_factory.mktemp("platform_runs")
    linux = [_loop(fmus, "linux64", 2, SETTINGS[s], work / "linux64") for s in SETTINGS]
    bad = dict(SETTINGS["dnn-rise"], beta=SETTINGS["dnn-rise"]["beta"] * 1.01)
    linux.append(_loop(fmus, "linux64", 2, bad, work / "linux64"))
    records, _ = run_jobs("linux64", linux, work / "linux64")
    out = {"reference": dict(zip(SETTINGS, records[:2])), "negative": records[2]}
    traces = {s: out["reference"][s].data[:, :len(INPUTS)] for s in SETTINGS}
    for platform in PLATFORMS:
        keys, jobs = [], []
        for fmi in (2, 3):
            if PLATFORMS[platform].folder(fmi):
                for s in SETTINGS:
                    keys.append(("trace", fmi, s))
                    jobs.append(_trace(fmus, platform, fmi, SETTINGS[s], traces[s], work / platform))
        loop_fmi = 2 if PLATFORMS[platform].fmi2 else 3
        for s in SETTINGS:
            keys.append(("loop", loop_fmi, s))
            jobs.append(_loop(fmus, platform, loop_fmi, SETTINGS[s], work / platform))
        if platform == "win64":
            assert wine[1].wait(timeout=300) == 0   # the prefix is made
        records, stdout = run_jobs(platform, jobs, work / platform, wine_prefix=wine[0])
        assert stdout.count("another token refused") == len(jobs)
        out[platform] = dict(zip(keys, records))
    return out


def _study_worst() -> dict:
    """Per CSV column, the largest deviation the contract's study measured in the paper's 2 s runs
    (h = 1e-3 'dnn-rise' and 'rise', h = 1e-4 'rise'; the other machine's variants and the native backend)."""
    worst = {}
    paper2 = ("paper2_csv", "paper2_csv_native")
    for parts, label in ((paper2, "dnn-rise"), (paper2, "rise"),
                         (("paper2fine_csv", "paper2fine_csv_native"), "rise")):
        for k, v in worst_of(*parts, label=label).items():
            worst[k] = max(worst.get(k, 0.0), v)
    return worst


def compare(got, reference) -> tuple:
    """(what differs beyond the contract, {column: (max abs deviation, max ulps)} of the Real
    columns that differ) between two host records of one job."""
    worst = _study_worst()
    figures = worst_of("paper2_figures", "paper2_figures_native")
    problems, deviations = [], {}
    for j, name in enumerate(reference.columns):
        a, b = got.data[:, j], reference.data[:, j]
        if name in EVERY_STEP:
            if not np.array_equal(a, b):
                k = int(np.argmax(a != b))
                problems.append(f"{name}: step {k} got {a[k]:g}, expected {b[k]:g}")
            continue
        if name in IN_TOTAL:
            if a.sum() != b.sum():
                problems.append(f"{name}: in total got {a.sum():g}, expected {b.sum():g}")
            continue
        dev = np.abs(a - b)
        if dev.max() > 0:
            ulps = np.abs(a.view(np.int64) - b.view(np.int64))
            deviations[name] = (float(dev.max()), int(ulps.max()))
        tol = tolerance(worst.get(STUDY_NAME.get(name, name), 0.0), float(np.max(np.abs(b))))
        if not dev.max() <= tol:
            k = int(np.argmax(dev))
            problems.append(f"{name}: deviation {dev[k]:.3g} at step {k}, tolerance {tol:.3g}")
    barrier = [reference.columns.index(f"controller.B[{i}]") for i in range(1, 5)]
    b_got, b_ref = got.data[:, barrier].max(), reference.data[:, barrier].max()
    if (b_got <= 0.0) != (b_ref <= 0.0):
        problems.append(f"safe (max B <= 0): got max B {b_got!r}, expected {b_ref!r}")
    if not abs(b_got - b_ref) <= tolerance(figures["max_barrier"], b_ref):
        problems.append(f"max_barrier: got {b_got!r}, expected {b_ref!r}")
    return problems, deviations


def test_every_binary_sits_in_its_platform_folder_carries_the_identity_and_needs_only_the_c_runtime(fmus):
    """FMI 3: x86_64-linux, x86_64-windows, aarch64-linux; FMI 2: linux64, win64. Each binary
    holds the model description's GUID, exports the FMI functions only and imports only the C
    runtime (libc/libm; Windows: KERNEL32 and msvcrt, no MinGW DLL)."""
    for key, fmu in fmus.items():
        fmi, identifier, guid = fmu_facts(fmu)
        with zipfile.ZipFile(fmu) as z:
            names = z.namelist()
            binaries = sorted(n for n in names if n.startswith("binaries/"))
            expected = sorted(f"binaries/{p.folder(fmi)}/{identifier}{p.suffix}" for p in PLATFORMS.values()
                              if p.folder(fmi))
            assert binaries == expected, key
            assert "sources/fg_identity.h" in names and "documentation/licenses/NOTICE.txt" in names
            assert ("sources/buildDescription.xml" in names) == (fmi == 3)
            for member in binaries:
                data = z.read(member)
                assert guid.encode() in data, f"{key} {member}: the model description's GUID is not in it"
                assert str(uuid.uuid4()).encode() not in data   # the negative control: another build's is not
                path = Path(fmu).parent / f"{key}_{Path(member).parent.name}{Path(member).suffix}"
                path.write_bytes(data)
                exports, imports = _exports_and_imports(path, member)
                prefix = f"fmi{fmi}"
                assert exports and all(e.startswith(prefix) for e in exports), (key, member, exports)
                allowed = {"KERNEL32.dll", "msvcrt.dll"} if member.endswith(".dll") else {"libc.so.6", "libm.so.6"}
                assert set(imports) <= allowed, (key, member, imports)


def _exports_and_imports(path: Path, member: str) -> tuple:
    if member.endswith(".dll"):
        dump = subprocess.run(["x86_64-w64-mingw32-objdump", "-p", str(path)], capture_output=True, text=True,
                              check=True).stdout
        imports = [line.split(":", 1)[1].strip() for line in dump.splitlines() if "DLL Name:" in line]
        table = dump.split("[Ordinal/Name Pointer] Table", 1)[1].split("\n\n", 1)[0]
        exports = [line.split("]", 1)[1].strip() for line in table.splitlines() if line.strip().startswith("[")]
        return exports, imports
    prefix = "aarch64-linux-gnu-" if "aarch64" in member else ""
    symbols = subprocess.run([f"{prefix}nm", "-D", "--defined-only", str(path)], capture_output=True, text=True,
                             check=True).stdout
    exports = [line.split()[-1] for line in symbols.splitlines() if line.split()[1] in "TDBR"]
    dynamic = subprocess.run([f"{prefix}readelf", "-d", str(path)], capture_output=True, text=True, check=True).stdout
    imports = [line.split("[", 1)[1].rstrip("]") for line in dynamic.splitlines() if "(NEEDED)" in line]
    return exports, imports


def test_fmpy_validate_finds_no_problem_in_the_multi_platform_fmus(fmus):
    for key, fmu in fmus.items():
        assert validate_fmu(str(fmu)) == [], key


def test_a_missing_cross_compiler_or_an_unknown_platform_stops_the_build_naming_what_to_install(tmp_path, monkeypatch):
    """Before anything is traced or built: NativeBuildError naming the Debian package."""
    monkeypatch.setenv("CC", shutil.which("gcc") or shutil.which("cc"))
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(NativeBuildError, match="apt-get install gcc-mingw-w64-x86-64-posix"):
        cross_platforms("linux64,win64", 2)
    with pytest.raises(NativeBuildError, match="apt-get install gcc-aarch64-linux-gnu libc6-dev-arm64-cross"):
        build_native_controller(PAPER_DESCRIPTION, tmp_path, 3, "aarch64-linux")
    assert not list(tmp_path.glob("*.fmu"))
    with pytest.raises(NativeBuildError, match="expected a comma-separated list of linux64, win64, aarch64-linux"):
        cross_platforms("linux64,macos", 3)
    with pytest.raises(NativeBuildError, match="FMI 2 has no name for ARM64 Linux"):
        cross_platforms("aarch64-linux", 2)
    assert cross_platforms(None, 2) is None and cross_platforms("linux64", 3) is None   # the host alone


def test_the_linux_host_reproduces_fmpy_bit_for_bit(fmus, runs):
    """Our C host against fmpy's FMU2Slave on the same trace: the host itself adds nothing."""
    reference = runs["linux64"][("trace", 2, "dnn-rise")]
    trace = runs["reference"]["dnn-rise"].data[:, :len(INPUTS)]
    md = read_model_description(str(fmus["controller2"]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmus["controller2"])),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
    slave.instantiate()
    slave.setString([vr["mode"]], ["rise"])
    slave.setBoolean([vr["secondary_model"]], [True])
    slave.setReal([vr["beta"]], [SETTINGS["dnn-rise"]["beta"]])
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    reals = [vr[n] for n in CONTROLLER_OUTPUTS[:18]]
    ints = [vr[n] for n in CONTROLLER_OUTPUTS[18:]]
    got = np.empty((STEPS, len(CONTROLLER_OUTPUTS)))
    for k in range(STEPS):
        slave.setReal([vr[n] for n in INPUTS], list(trace[k]))
        slave.doStep(k * H, H)
        got[k, :18] = slave.getReal(reals)
        got[k, 18:] = slave.getInteger(ints)
    slave.terminate()
    slave.freeInstance()
    assert np.array_equal(got, reference.data)
    assert not np.array_equal(got, runs["linux64"][("trace", 2, "sampled")].data)   # the settings differ


def test_windows_and_arm64_controllers_under_wine_and_qemu_match_linux_along_the_paper_trace(runs):
    measured = {}
    for platform in ("win64", "aarch64-linux"):
        for (kind, fmi, setting), record in runs[platform].items():
            if kind != "trace":
                continue
            problems, deviations = compare(record, runs["linux64"][("trace", 2, setting)])
            assert problems == [], (platform, fmi, setting, problems)
            measured[(platform, fmi, setting)] = deviations
    # the FMI 3 and FMI 2 controllers of one platform run the same C: the same bits
    for platform in ("linux64", "win64"):
        for setting in SETTINGS:
            fmi2, fmi3 = runs[platform][("trace", 2, setting)], runs[platform][("trace", 3, setting)]
            assert np.array_equal(fmi2.data, fmi3.data)
    print("\nlargest deviation from Linux x86-64 (abs, ulps), by platform, FMI version, setting:")
    for key, deviations in measured.items():
        top = sorted(deviations.items(), key=lambda kv: -kv[1][0])[:4]
        print(f"  {key}: " + (", ".join(f"{n} {d:.2g} ({u} ulps)" for n, (d, u) in top) or "bit-identical"))


def test_the_all_native_paper_loop_gives_the_same_verdicts_on_every_platform(runs):
    """Tracker, controller and plant all native on each platform, through the C host; the
    negative control (beta 1 % higher on Linux) must be, and is, outside the tolerance."""
    for platform in PLATFORMS:
        for (kind, fmi, setting), record in runs[platform].items():
            if kind != "loop":
                continue
            problems, deviations = compare(record, runs["reference"][setting])
            assert problems == [], (platform, fmi, setting, problems)
            print(f"\n{platform} loop FMI {fmi} {setting}: " + (", ".join(
                f"{n} {d:.2g} ({u} ulps)" for n, (d, u) in sorted(deviations.items(), key=lambda kv: -kv[1][0])[:4])
                or "bit-identical"))
    reference = runs["reference"]["dnn-rise"]
    assert reference.data[:, [reference.columns.index(f"controller.B[{i}]") for i in range(1, 5)]].max() <= 0.0
    problems, _ = compare(runs["negative"], reference)
    assert any("deviation" in p for p in problems), problems


def test_fmpy_compiles_the_source_fmu_into_a_binary_that_behaves_like_the_shipped_one(fmus, runs, tmp_path,
                                                                                       monkeypatch):
    """fmpy.build.build_platform_binary (cmake and gcc) on the FMI 3 FMU's sources/ and
    buildDescription.xml, with its binaries removed: along the trace, the same bits as ours."""
    fmu = fmus["controller3"]
    unzipped = tmp_path / "unzipped"   # an absolute path: fmpy's cmake reads the sources relative to its own folder
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unzipped)
    shutil.rmtree(unzipped / "binaries")
    (tmp_path / "build").mkdir()
    monkeypatch.setenv("CMAKE_BUILD_PARALLEL_LEVEL", "2")   # cmake --build compiles the seven files two at a time
    build_platform_binary(unzipped.resolve(), build_dir=tmp_path / "build")
    built = unzipped / "binaries" / "x86_64-linux" / f"{fmu_facts(fmu)[1]}.so"
    assert built.is_file()
    source_fmu = tmp_path / "source_built.fmu"
    with zipfile.ZipFile(source_fmu, "w") as z:
        for p in sorted(unzipped.rglob("*")):
            if p.is_file():
                z.write(p, p.relative_to(unzipped).as_posix())
    job = _trace({"controller3": source_fmu}, "linux64", 3, SETTINGS["dnn-rise"],
                 runs["reference"]["dnn-rise"].data[:, :len(INPUTS)], tmp_path / "run")
    (record,), _ = run_jobs("linux64", [job], tmp_path / "run")
    assert np.array_equal(record.data, runs["linux64"][("trace", 3, "dnn-rise")].data)
    # FMI 2 lists the same C in its model description
    md2 = read_model_description(str(fmus["controller2"]))
    with zipfile.ZipFile(fmus["controller2"]) as z:
        c_files = sorted(Path(n).name for n in z.namelist() if n.startswith("sources/") and n.endswith(".c"))
    assert sorted(md2.buildConfigurations[0].sourceFileSets[0].sourceFiles) == c_files


def test_rise_cbf_build_platforms_writes_every_platforms_binary(fmus, tmp_path, capsys):
    assert main(["build", "--backend", "native", "--paper-only", "--platforms", ALL, "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "fmi2" in printed and "no FMI 2 name for aarch64-linux: the FMI 3 FMU carries it" in printed
    with zipfile.ZipFile(tmp_path / "RiseCbfController_native_fmi3.fmu") as z:
        assert {n.split("/")[1] for n in z.namelist() if n.startswith("binaries/")} == \
            {"x86_64-linux", "x86_64-windows", "aarch64-linux"}
    assert main(["build", "--platforms", "win64", "--out", str(tmp_path)]) == 2
    assert "expected --backend native" in capsys.readouterr().err


def test_the_c_host_refuses_a_bad_job_naming_the_line(tmp_path):
    """Every byte of a job is checked: a bad number, an unknown directive, a trace too short, a
    binary that does not load: the host exits with its code and says what, before any FMI call."""
    host = platform_host.build_host("linux64")
    good = "fmi-host 1\nstep 3f50624dd2f1a9fc\nsteps 2\n"
    cases = [(good.replace("3f50624dd2f1a9fc", "3f50624dd2f1a9fZ"), 2, "line 2: got 3f50624dd2f1a9fZ, expected 16 lower"),
             (good + "wobble 1\n", 2, "line 4: unknown directive 'wobble'"),
             (good + "trace 1\n3f50624dd2f1a9fc\n", 2, "the trace ends after 1 of 2 rows"),
             (good + "component 7 {x} /x.so\n", 2, "expected an FMI version (2 .. 3)"),
             ("fmi-host 2\n", 2, "expected 'fmi-host 1'"),
             (good + f"component 2 {{x}} {tmp_path / 'none.so'}\n", 4, "could not be loaded")]
    for text, code, message in cases:
        job = tmp_path / "job.txt"
        job.write_text(text)
        proc = subprocess.run([str(host), str(job), str(tmp_path / "out.txt")], capture_output=True, text=True,
                              timeout=60)
        assert (proc.returncode, message in proc.stderr) == (code, True), (text, proc.stderr)
