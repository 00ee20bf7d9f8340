"""The host-safety suite: every way an outside host was seen to die, against every FMU kind.

Each case runs in a child process that drives a real FMU with plain fmpy
(``FMU2Slave`` / ``FMU3Slave`` / ``simulate_fmu``) or libcosimpy, the way a host outside
our harness does (:mod:`tests.host_safety.host`), and the verdict is the same for all:
the child was not killed by a signal and printed the expected message
(:func:`tests.host_safety.runner.assert_survived`). The kinds (:mod:`tests.host_safety.kinds`)
are of two backends: ``python`` (pythonfmu / pythonfmu3: the cases of issue 12, numbered
as there, and those found while fixing them) and ``native`` (the C FMUs of issue 14,
item 4). A case that applies to both is one test parametrized over the kinds of both,
with the expected outcome per backend where they differ; a case of one backend is
parametrized over that backend's kinds only. Hosts: plain fmpy unless the test's name
says ``simulate_fmu``, ``libcosim`` or ``harness``.

In the py / nat columns: x every kind of the backend (with libcosimpy, which runs no
FMI 3, every FMI 2 kind); s the kinds with a String parameter (not the tracker); c the
controllers; 2 / 3 the FMI 2 / FMI 3 kinds.

==========================  ====  ===  ==================================================
case                        py    nat  what the host does
==========================  ====  ===  ==================================================
format_string (1)           s     s    ``%s%s%s%s%s%s`` / ``%x %x %x %x`` / ``100% %n%n`` in
                                       a String parameter, logging on and off; libcosim
missing_dependency (2)      c, x       runs the FMU without its requirements: fmpy alone
                                       (the controllers), libcosimpy alone
self_contained (3)          x     x    ... with exactly the documented requirements (Python:
                                       fmpy, numpy, scipy, osqp; native: fmpy alone, and
                                       libcosimpy without numpy); libcosim
requirements                x          the manifest, model description and page say what
                                       to install (in process)
folders (4)                 x     x    extracts under ``Jürgen``, ``100%``, ``a#b``: a known
                                       limit for FMI 2 (pythonfmu), which the harness routes
                                       around; FMI 3 and native simply run
description_raises (5)      c          KeyboardInterrupt / SystemExit / ValueError in the
                                       description, twice (``fault_description.py``)
garbage_state (5)           x     x    deserializes garbage, an empty state, wrong JSON, a
                                       cut, extended or corrupted state; sets them
bad_value_reference (5)     x     x    reads and sets an unknown value reference twice
bad_parameter (5)           x     x    initializes with a refused parameter, steps, resets;
                                       libcosim
bad_parameter_after_init          x    a refused set after initialization (tunable / fixed)
exit_time (6)               x     x    exits with instances alive (Python: at three path
                                       lengths); Python also with libcosim and valgrind
refused_step                x     2    NaN input, retry, reset; ``fmi2Terminated`` (sticky
                                       for pythonfmu, not for native); ``simulate_fmu`` over
                                       it (Python)
bad_inputs                        x    NaN, +-inf, 1e300 inputs; the retried step; 1e300
                                       into the plant for several steps (overflow must be
                                       refused, not NaN); ``fmi2Terminated`` after a refused
                                       initialization; libcosim
simulate_fmu                      x    a plain run, NaN start value, a refused parameter,
                                       three runs in a row, TMPDIR under ``Jürgen 100% #1``
logging_off                 x     x    loggingOn = False and a refused step; info messages
                                       only with logging on (controllers)
wrong_call_order                  x    doStep before initialization, after terminate, after
                                       reset; exitInitializationMode twice; a set of a fixed
                                       parameter in a second initialization
two_builds                  x          two builds of one kind and the host's own project in
                                       one process; ``simulate_fmu`` twice (it deletes its
                                       folder)
second_instantiation              x    two live instances of one FMU stepped in turn equal
                                       each run alone, bit for bit; two in one libcosim run
sys_path                    x          instantiations: ``sys.path`` stays flat
cycles                            x    instantiate / free cycles: memory stays flat
guid                        x     x    a wrong GUID from the host; a model description of
                                       another build; libcosim (native: a known limit)
ctrl_c                      x     x    Ctrl-C (SIGINT) during a plain stepping loop; libcosim
==========================  ====  ===  ==================================================

Known upstream limits are tests too: they assert the documented behaviour (the crash,
the accepted GUID, the sticky flag) and fail the day it changes, so that
docs/failure_policy.md (Python) or docs/native_controller.md (native) is updated. No
pythonfmu is involved in a native FMU, so pythonfmu's limits must simply pass there.
``test_suite_matrix`` prints the counts those pages report.

Besides surviving, the cases that step a native kind check that no output is ever NaN or
infinite (a silent NaN is as wrong as a crash: :func:`host.check_finite`), and so do the
shared cases for the Python kinds.

Freeing an instance twice is not a case: ``fmi2FreeInstance`` on a freed pointer is the
host's use-after-free (the FMU cannot detect it).
"""
from __future__ import annotations

import html
import json
import shutil
import zipfile

import pytest

from .kinds import BACKENDS, KINDS, NATIVE, PYTHON, kind_names
from .runner import (assert_clean, assert_survived, exit_with_instances_alive, run_case, run_case_once, section,
                     survived, tampered)

FOLDERS = ("Jürgen", "100%", "a#b")

# --------------------------------------------------------------------------------- 1: format strings


@pytest.mark.parametrize("name", kind_names(string=True))
def test_format_string_in_a_string_parameter_fmpy(kind):
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        for logging in (True, False):
            for value in ("%s%s%s%s%s%s", "%x %x %x %x", "100% %n%n"):
                f = Fmpy(k["fmu"], logging=logging)
                attempt(f"init logging={logging}", lambda: f.init(**{k["string"]: value}))
                attempt("step", lambda: f.step(1e-3))
                f.free()
        say("alive")
    ''', kind.spec())
    assert_survived(result, "alive")
    for value in ("%s%s%s%s%s%s", "%x %x %x %x", "100% %n%n"):  # shown as given, logging on and off
        assert result.output.count(f"got '{value}'") >= 2, result


@pytest.mark.parametrize("name", kind_names(string=True, fmi=2))
def test_format_string_in_a_string_parameter_libcosim(kind):
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        lc = Libcosim(k["fmu"])
        lc.set_initial(k["string"], "%s%s%s%s%s%s")
        for n in range(2):
            say("step", n, lc.step(1), lc.last_error().strip())
        say("alive")
    ''', kind.spec())
    assert_survived(result, "alive", "got '%s%s%s%s%s%s'", "step 1 False")

# --------------------------------------------------------------------------------- 2, 3: requirements


_MISSING = '''
    import json
    k = json.loads(sys.argv[1])
    f = Fmpy(k["fmu"])
    say("instantiated")
    attempt("init", lambda: f.init())
    attempt("step", lambda: f.step(1e-3))
    f.free()
    say("alive")
'''


@pytest.mark.parametrize("name", kind_names(PYTHON, role="controller"))
def test_missing_dependency_fmpy_only(kind, views):
    """A venv with only fmpy (numpy is one of fmpy's own requirements)."""
    from rise_cbf.harness.build.bundle import pip_line, read_manifest

    result = run_case(_MISSING, kind.spec(), view=views["fmpy"])
    # the exact install line of the FMU's manifest (checked against the requirements below)
    assert_survived(result, "alive", "instantiated", "the Python module 'osqp' is missing",
                    pip_line(read_manifest(kind.path)), "initialization was refused")


@pytest.mark.parametrize("name", kind_names(PYTHON, fmi=2))
def test_missing_dependency_libcosim_only(kind, views):
    """libcosimpy alone: not even numpy."""
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        lc = Libcosim(k["fmu"])
        say("step", lc.step(1))
        say("alive")
    ''', kind.spec(), view=views["libcosim"])
    from rise_cbf.harness.build.bundle import pip_line, read_manifest

    assert_survived(result, "alive", "step False", "the Python module 'numpy' is missing",
                    pip_line(read_manifest(kind.path)))


#: backend -> (the isolated view of its documented requirements, modules the host must not have there)
DOCUMENTED = {
    PYTHON: ("fmpy-numeric", ("pythonfmu", "pythonfmu3", "rise_cbf_filter", "plants")),  # fmpy, numpy, scipy, osqp
    NATIVE: ("fmpy", ("osqp", "scipy", "pythonfmu", "pythonfmu3", "casadi", "rise_cbf_filter", "plants")),
}


@pytest.mark.parametrize("name", kind_names())
def test_self_contained_with_the_documented_requirements_fmpy(kind, views):
    """Python kinds: fmpy, numpy, scipy, osqp and nothing else (no pythonfmu, pythonfmu3 or
    project). Native kinds: fmpy and its own requirements only (no osqp, scipy, casadi)."""
    view, absent = DOCUMENTED[kind.backend]
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        for module in sys.argv[2:]:
            try:
                __import__(module)
                say(f"{module} importable in the host")
            except ImportError:
                pass
        f = Fmpy(k["fmu"])
        f.init()
        set_inputs(f, k)
        for _ in range(50):
            f.step(1e-3)
        check_finite(f, "50 steps")
        f.free()
        say("ran 50 steps")
    ''', kind.spec(), *absent, view=views[view])
    assert_survived(result, "ran 50 steps", "50 steps: outputs finite")
    assert "importable in the host" not in result.output, result


@pytest.mark.parametrize("name", kind_names(PYTHON, fmi=2))
def test_self_contained_with_the_documented_requirements_libcosim(kind, views):
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        lc = Libcosim(k["fmu"])
        say("ran", lc.step(5))
    ''', kind.spec(), view=views["libcosim-numeric"])
    assert_survived(result, "ran True")


@pytest.mark.parametrize("name", kind_names(NATIVE, fmi=2))
def test_libcosim_alone_without_numpy(kind, views, tmp_path):
    """libcosimpy and nothing else (not even numpy), TMPDIR (where libcosim extracts) under
    'Jürgen 100% #1': no routing around."""
    bad = tmp_path / "Jürgen 100% #1"
    bad.mkdir()
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        try:
            import numpy
            say("numpy importable in the host")
        except ImportError:
            pass
        lc = Libcosim(k["fmu"])
        for name, value in k["inputs"].items():
            lc.set_initial(name, value)
        say("ran", lc.step(100))
    ''', kind.spec(), view=views["libcosim"], env={"TMPDIR": str(bad)})
    assert_survived(result, "ran True")
    assert "numpy importable" not in result.output, result


@pytest.mark.parametrize("name", kind_names(PYTHON))
def test_runtime_requirements_are_stated(kind):
    from rise_cbf.harness.build.bundle import pip_line, read_manifest

    manifest = read_manifest(kind.path)
    # daqp: the exact active-set fallback of the QP (docs/failure_policy.md, "The QP and its fallbacks")
    expected = {"controller": ["daqp==0.11.0", "numpy>=1.24", "osqp<2,>=1.0", "scipy>=1.10"]}.get(kind.role,
                                                                                                  ["numpy>=1.24"])
    assert manifest["requirements"] == expected and manifest["python"] == ">=3.10"
    with zipfile.ZipFile(kind.path) as z:
        xml = z.read("modelDescription.xml").decode()
        page = z.read("documentation/index.html").decode()
    assert "RuntimeRequirements" in xml and "numpy&gt;=1.24" in xml
    assert "Runtime requirements" in page and html.escape(pip_line(manifest)) in page
    assert "pythonfmu" not in " ".join(manifest["requirements"])  # bundled by the builders

# --------------------------------------------------------------------------------- 4: folders


@pytest.mark.parametrize("folder", FOLDERS)
@pytest.mark.parametrize("name", kind_names(PYTHON, fmi=2))
def test_known_limit_fmi2_under_a_folder_pythonfmu_cannot_decode(kind, tmp_path, folder):
    """Upstream (pythonfmu 0.7 decodes only %20 in the resource URI): plain fmpy dies at
    fmi2Instantiate, before any Python code of the FMU runs. Our harness extracts into
    URI-safe folders (next tests). If this fails, pythonfmu fixed it: update docs/failure_policy.md."""
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        f = Fmpy(k["fmu"], unzipdir=extract_to(k["fmu"], sys.argv[2]))
        say("instantiated")
    ''', kind.spec(), tmp_path / folder / "fmu")
    assert not survived(result) and "instantiated" not in result.output, result


@pytest.mark.parametrize("name", kind_names(PYTHON, fmi=3) + kind_names(NATIVE))
def test_runs_under_any_folder(kind, tmp_path):
    """pythonfmu3 decodes the resource URI; a native FMU has no pythonfmu: nothing to route around."""
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        for folder in sys.argv[2:]:
            f = Fmpy(k["fmu"], unzipdir=extract_to(k["fmu"], folder))
            f.init()
            set_inputs(f, k)
            f.step(1e-3)
            check_finite(f, folder)
            f.free()
            say("ran under", folder)
    ''', kind.spec(), *(tmp_path / folder / "fmu" for folder in FOLDERS))
    assert_survived(result, *(f"ran under {tmp_path / folder / 'fmu'}" for folder in FOLDERS))
    assert_clean(result)


@pytest.mark.parametrize("name", kind_names(PYTHON, fmi=2))
def test_harness_routes_around_a_folder_pythonfmu_cannot_decode(kind, tmp_path):
    """TMPDIR under 'Jürgen': the harness's instances and its libcosim engine extract
    into URI-safe folders instead."""
    bad = tmp_path / "Jürgen 100% #1"
    bad.mkdir()
    result = run_case('''
        import json, tempfile
        k = json.loads(sys.argv[1])
        say("tempdir", tempfile.gettempdir())
        from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
        from rise_cbf.harness.fmi.archive import uri_safe_tmpdir
        with FmuInstance(k["fmu"], "h") as inst:
            inst.do_step(0.0, 1e-3)
            say("harness instance ran in", inst._unzipdir)
        with uri_safe_tmpdir():
            lc = Libcosim(k["fmu"])
        say("libcosim ran", lc.step(2))
    ''', kind.spec(), env={"TMPDIR": str(bad)})
    assert_survived(result, f"tempdir {bad}", "harness instance ran in", "libcosim ran True")

# --------------------------------------------------------------------------------- 5: second fatal calls

RAISED = {1: "KeyboardInterrupt", 2: "SystemExit", 3: "ValueError"}


@pytest.mark.parametrize("raised", sorted(RAISED))
@pytest.mark.parametrize("fmi", [2, 3])
def test_description_raises_twice_fmpy(fault_controllers, fmi, raised):
    result = run_case('''
        f = Fmpy(sys.argv[1])
        # from the second step on: the description runs at t0 already, for the outputs at the
        # end of initialization, and a raise there refuses the initialization instead
        f.init(raise_kind=float(sys.argv[2]), raise_at=1e-3)
        f.set("level", 1.0)
        f.step(1e-3)
        for n in range(2):
            try:
                try:
                    f.step(1e-3)
                except Exception as err:
                    say(f"step {n}: {err}")
                # an interrupt is handed back by a helper thread once the call has returned: wait
                # for it (it ends the wait when it comes; a loaded machine may delay it)
                wait(5.0 if sys.argv[2] == "1" else 0.3)
            except KeyboardInterrupt:
                say(f"host got KeyboardInterrupt after step {n}")
        vr = f.vr("fault")
        fault = f.fmu.getInteger([vr]) if f.fmi == 2 else f.fmu.getInt32([vr])
        say("fault =", fault[0])
        f.free()
        say("alive")
    ''', fault_controllers[fmi], raised)
    assert_survived(result, "alive", "step 1:", "discard", "fault = 7")
    if raised == 1:
        assert result.output.count("host got KeyboardInterrupt") == 2, result
    else:
        assert "host got KeyboardInterrupt" not in result.output and RAISED[raised] in result.output, result


@pytest.mark.parametrize("fmi", [2, 3])
def test_interrupt_waits_for_the_host_logger_the_call_ends_with(fault_controllers, fmi):
    """pythonfmu's C++ layer hands the step's log to the host's logger after the slave
    method has returned: an interrupt delivered then would be raised inside that C
    callback, where ctypes prints it and drops it. A logger slow enough (0.5 s) for the
    helper thread to see the main thread out of the FMU's code: the interrupt still
    reaches the host, once, after the call."""
    result = run_case('''
        import time

        def slow_logger(status, message):
            print("[log]", message.decode("utf-8"), flush=True)
            time.sleep(0.5)

        f = Fmpy(sys.argv[1], log_message=slow_logger)
        f.init(raise_kind=1.0, raise_at=1e-3)  # from the second step on (see test_description_raises_twice_fmpy)
        f.set("level", 1.0)
        f.step(1e-3)
        try:
            try:
                f.step(1e-3)
            except Exception as err:
                say(f"step: {err}")
            say("call returned")
            wait(5.0)
        except KeyboardInterrupt:
            say("host got KeyboardInterrupt")
        f.free()
        say("alive")
    ''', fault_controllers[fmi])
    # after the call: the step's outcome first, then the interrupt (in the except clause already,
    # when the helper thread is quick, or in the wait after it)
    assert_survived(result, "alive", "interrupted (KeyboardInterrupt)", "step: ", "host got KeyboardInterrupt")
    assert result.output.count("host got KeyboardInterrupt") == 1, result
    assert result.output.index("step: ") < result.output.index("host got KeyboardInterrupt"), result
    assert "Exception ignored" not in result.output and "Traceback" not in result.output, result


@pytest.mark.parametrize("raised", sorted(RAISED))
def test_description_raises_twice_libcosim(fault_controllers, raised):
    result = run_case('''
        lc = Libcosim(sys.argv[1])
        lc.set_initial("raise_kind", float(sys.argv[2]))
        for n in range(2):
            try:
                say(f"step {n}", lc.step(1))
                wait(5.0 if sys.argv[2] == "1" else 0.3)  # the interrupt follows from a helper thread
            except KeyboardInterrupt:
                say(f"host got KeyboardInterrupt after step {n}")
        say("alive")
    ''', fault_controllers[2], raised)
    assert_survived(result, "alive", RAISED[raised])
    if raised == 1:
        assert "host got KeyboardInterrupt" in result.output, result
    else:
        assert "step 1 False" in result.output, result


#: What a garbage FMU state does, per backend (besides: never accepted as a state).
GARBAGE_STATE = {
    # a call that must fail answers fatal, and so does every later call (docs/failure_policy.md, row 5)
    PYTHON: ("set FMU state refused", "not an FMU state"),
    # refused as it is deserialized; the instance stays usable
    NATIVE: ("deserialize 0 bytes: FMICallException", "step after: ok", "after: outputs finite"),
}


@pytest.mark.parametrize("name", kind_names())
def test_garbage_state_refused(kind):
    result = run_case('''
        k, f = initialized(sys.argv[1])
        f.step(1e-3)
        good = f.fmu.getFMUState() if f.fmi == 3 else f.fmu.getFMUstate()
        good_bytes = bytes(f.fmu.serializeFMUState(good) if f.fmi == 3 else f.fmu.serializeFMUstate(good))
        if f.fmi == 3:
            from fmpy.fmi3 import fmi3FMUState as State
        corrupted = bytes(b ^ 0xFF for b in good_bytes[:16]) + good_bytes[16:]
        for payload in (b"\\x00garbage{", b"", b"[1, 2]", b'{"core": 1, "vars": 2}', good_bytes[:-1],
                        good_bytes + b"x", corrupted):
            state = State() if f.fmi == 3 else None
            def deserialize():
                return f.fmu.deSerializeFMUstate(payload) if f.fmi == 2 else (f.fmu.deserializeFMUState(payload, state), state)[1]
            state = attempt(f"deserialize {len(payload)} bytes", deserialize)
            if not isinstance(state, BaseException):
                attempt("set", lambda: f.fmu.setFMUState(state))
                attempt("free state", lambda: f.fmu.freeFMUState(state))
        attempt("step after", lambda: f.step(1e-3))
        attempt("outputs", lambda: check_finite(f, "after"))
        f.free()
        say("alive")
    ''', kind.spec())
    assert_survived(result, "alive", *GARBAGE_STATE[kind.backend])
    assert sum(line.startswith("deserialize ") for line in result.output.splitlines()) == 7, result
    assert "set: ok" not in result.output, result  # no garbage is ever accepted as a state


#: What an unknown value reference does, per backend.
UNKNOWN_REFERENCE = {
    PYTHON: ("KeyError", "returned a fatal status before"),  # fatal, and so is every later call
    NATIVE: ("got value reference 987654", "inputs: ok", "step after: ok"),  # an error; the instance goes on
}


@pytest.mark.parametrize("name", kind_names())
def test_unknown_value_reference_twice(kind):
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        f = Fmpy(k["fmu"])
        f.init()
        get = f.fmu.getReal if f.fmi == 2 else f.fmu.getFloat64
        setr = f.fmu.setReal if f.fmi == 2 else f.fmu.setFloat64
        for n in range(2):
            attempt(f"get {n}", lambda: get([987654]))
            attempt(f"set {n}", lambda: setr([987654], [1.0]))
        attempt("get 2**32 - 1", lambda: get([2 ** 32 - 1]))
        attempt("inputs", lambda: set_inputs(f, k))
        attempt("step after", lambda: f.step(1e-3))
        f.free()
        say("alive")
    ''', kind.spec())
    assert_survived(result, "alive", "get 1: FMICallException", "set 1: FMICallException",
                    *UNKNOWN_REFERENCE[kind.backend])


@pytest.mark.parametrize("name", kind_names())
def test_bad_parameter_then_steps_and_reset(kind):
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        f = Fmpy(k["fmu"])
        bad_name, bad_value = k["bad"]
        attempt("init", lambda: f.init(**{bad_name: bad_value}))
        for n in range(2):
            attempt(f"step {n}", lambda: f.step(1e-3))
        attempt("terminate", f.fmu.terminate)
        f.fmu.reset()
        f.t = 0.0
        f.init()
        set_inputs(f, k)
        f.step(1e-3)
        check_finite(f, "after the reset")
        say("stepped after the reset")
        f.free()
        say("alive")
    ''', kind.spec())
    assert_survived(result, "alive", "init: ok", "step 1: FMICallException", "initialization was refused",
                    "stepped after the reset", "after the reset: outputs finite",
                    repr(kind.bad[1]) if isinstance(kind.bad[1], str) else "got")


@pytest.mark.parametrize("name", kind_names(fmi=2))
def test_bad_parameter_libcosim(kind):
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        lc = Libcosim(k["fmu"])
        lc.set_initial(*k["bad"])
        for n in range(2):
            say("step", n, lc.step(1), lc.last_error().strip())
        say("alive")
    ''', kind.spec())
    assert_survived(result, "alive", "step 0 False", "step 1 False", "initialization was refused")


#: (kind, parameter, value, expected text): a set after initialization.
AFTER_INIT = [
    ("native-controller-fmi2", "beta", -1.0, "parameter 'beta': got -1.0, expected beta >= 0: set refused, value 1.5 kept"),
    ("native-controller-fmi2", "beta", float("nan"), "set refused, value 1.5 kept"),
    ("native-controller-fmi2", "alpha", 3.0, "parameter 'alpha' is fixed"),
    ("native-controller-fmi3", "beta", -1.0, "parameter 'beta': got -1.0, expected beta >= 0: set refused, value 1.5 kept"),
    ("native-controller-fmi3", "beta", float("inf"), "set refused, value 1.5 kept"),
    ("native-controller-fmi3", "alpha", 3.0, "parameter 'alpha' is fixed"),
    ("native-plant-fmi2", "x0[1]", 1.0, "parameter 'x0[1]' is fixed: it cannot be set after initialization"),
    ("native-plant-fmi2", "integrator", "rk4", "parameter 'integrator' is fixed"),
    ("native-tracker-fmi2", "gain", 3.0, "parameter 'gain' is fixed: it cannot be set after initialization"),
]


@pytest.mark.parametrize("name, parameter, value, text", AFTER_INIT)
def test_bad_parameter_after_initialization(kind, parameter, value, text):
    """One child per kind tries each of the kind's rows on a fresh instance (its own
    extraction, hence its own copy of the library) and reports each under ``== <row>``."""
    rows = [[row[1], json.dumps(row[2])] for row in AFTER_INIT if row[0] == kind.name]
    result = run_case_once('''
        import json
        k = json.loads(sys.argv[1])
        for parameter, value in json.loads(sys.argv[2]):
            say(f"== {parameter} {value}")
            value = json.loads(value)
            f = Fmpy(k["fmu"])
            f.init()
            set_inputs(f, k)
            f.step(1e-3)
            attempt("set", lambda: f.set(parameter, value))
            attempt("next step", lambda: f.step(1e-3))
            attempt("retried step", lambda: f.step(1e-3))
            check_finite(f, "after")
            f.free()
            say("alive")
    ''', kind.spec(), json.dumps(rows))
    part = section(result, f"{parameter} {json.dumps(value)}")
    if kind.role == "controller":   # refused set: the next step fails once (not taken)
        expected = ("next step: FMICallException", "discard")
    else:                           # fixed parameter: the set itself fails
        expected = ("set: FMICallException", "next step: ok")
    missing = [t for t in ("alive", text, "retried step: ok", "after: outputs finite", *expected) if t not in part]
    assert survived(result) and not missing, f"{missing} not in the output of {parameter} = {value!r}; {result}"

# --------------------------------------------------------------------------------- 6: exit time

#: backend -> (lengths of the extraction path, instances left alive): each length is a child that exits
EXIT_RUNS = {
    PYTHON: ((20, 61, 97), 2),  # the exit-time use-after-free depended on the heap layout (the path's length)
    NATIVE: ((61,), 3),
}


@pytest.mark.parametrize("name", kind_names())
def test_exit_with_instances_alive(kind, tmp_path):
    """Instances left alive, the process exits normally."""
    lengths, instances = EXIT_RUNS[kind.backend]
    for length in lengths:
        exit_with_instances_alive(kind.spec(), tmp_path / ("p" * length), instances=instances)


@pytest.mark.parametrize("name", kind_names(PYTHON, fmi=2))
def test_exit_with_instances_alive_libcosim(kind):
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        lc = Libcosim(k["fmu"])
        say("ran", lc.step(3))
    ''', kind.spec())
    assert_survived(result, "ran True")


# the FMI 3 case is slow (CI skips it): FMI 3 needs no exit handler, and its instances' exit is
# covered by test_exit_with_instances_alive; the FMI 2 case, where the handler matters, always runs
@pytest.mark.parametrize("name", ["controller-fmi2", pytest.param("plant-fmi3", marks=pytest.mark.slow)])
def test_exit_has_no_invalid_read_under_valgrind(kind):
    """valgrind showed finalizePythonInterpreter reading a block freed at exit; with the
    FMU's own exit handler it must show nothing in the FMU's library. (Only addressability
    errors are looked for: valgrind tracks no undefined values and checks no leaks here.)"""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("valgrind is not installed")
    import subprocess
    import sys

    from .runner import preamble

    code = preamble(None) + '''
import json
k = json.loads(sys.argv[1])
f = Fmpy(k["fmu"])
f.init()
say("exiting")
'''
    options = ["--error-exitcode=0", "--undef-value-errors=no", "--leak-check=no"]
    done = subprocess.run([valgrind, *options, sys.executable, "-c", code, kind.spec()], capture_output=True, text=True,
                          timeout=900, env={"PYTHONMALLOC": "malloc", "PATH": "/usr/bin"})
    report = done.stderr
    bad = [b for b in report.split("Invalid ") if "finalizePythonInterpreter" in b.split("Address")[0]]
    assert done.returncode == 0 and "exiting" in done.stdout, report[-3000:]
    assert not bad, bad[0][:3000]

# --------------------------------------------------------------------------------- refused steps, bad inputs

#: fmi2Terminated where test_refused_step_keeps_the_fmu_usable asserts it (FMI 2 only), per backend.
TERMINATED = {
    # known upstream limit: pythonfmu 0.7 sets it on every discard and never clears it
    PYTHON: {"after the retry": True, "after reset": True},
    # found by this suite: fmpy.simulate_fmu retries a discarded FMI 2 step while fmi2Terminated is
    # false, with the same inputs: forever. A native FMI 2 FMU says true after a refused doStep,
    # until a step is taken (and after a refused initialization: test_terminated_flag_after_...)
    NATIVE: {"before the refused step": False, "after the refused step": True, "after the retry": False},
}


@pytest.mark.parametrize("name", kind_names(PYTHON) + kind_names(NATIVE, fmi=2))
def test_refused_step_keeps_the_fmu_usable(kind):
    result = run_case('''
        k, f = initialized(sys.argv[1])
        f.step(1e-3)
        def flag(when):
            if f.fmi == 2:
                say(f"fmi2Terminated {when}:", f.terminated_flag())
        flag("before the refused step")
        f.set(k["nan_input"], float("nan"))
        attempt("refused step", lambda: f.step(1e-3))
        flag("after the refused step")
        set_inputs(f, k)
        attempt("retried step", lambda: f.step(1e-3))
        flag("after the retry")
        if f.fmi == 2:
            f.fmu.reset()
            flag("after reset")
        f.free()
        say("alive")
    ''', kind.spec())
    assert_survived(result, "alive", "refused step: FMICallException", "discard", "retried step: ok", "nan")
    if kind.fmi == 2:
        flags = TERMINATED[kind.backend]
        assert_survived(result, *(f"fmi2Terminated {when}: {value}" for when, value in flags.items()))


@pytest.mark.parametrize("name", kind_names(NATIVE))
def test_bad_inputs_are_refused_and_the_step_can_be_retried(kind):
    result = run_case('''
        k, f = initialized(sys.argv[1])
        f.step(1e-3)
        for value in (float("nan"), float("inf"), -float("inf")):
            f.set(k["nan_input"], value)
            attempt(f"refused step {value}", lambda: f.step(1e-3))
            check_finite(f, f"after {value}")
        if f.fmi == 2:
            say("fmi2Terminated after the refused step:", f.terminated_flag())
        set_inputs(f, k)
        attempt("retried step", lambda: f.step(1e-3))
        if f.fmi == 2:
            say("fmi2Terminated after the retry:", f.terminated_flag())
        # out of range: the controller refuses beyond 1e100; a plant / tracker takes a finite
        # input and must refuse a state that overflows, never output inf or NaN
        f.set(k["nan_input"], 1e300)
        for n in range(4):
            attempt(f"step 1e300 #{n}", lambda: f.step(1e-3))
            check_finite(f, f"1e300 #{n}")
        f.free()
        say("alive")
    ''', kind.spec())
    assert_survived(result, "alive", "retried step: ok", "is nan", "is inf", "is -inf")
    assert result.output.count("FMICallException: fmi") >= 3 and "discard" in result.output, result
    assert_clean(result)
    if kind.fmi == 2:   # not sticky (pythonfmu's is): a taken step clears it
        assert "fmi2Terminated after the retry: False" in result.output, result
    if kind.role == "controller":
        assert "expected |x[1]| <= 1e+100" in result.output, result


@pytest.mark.parametrize("name", kind_names(NATIVE, fmi=2))
def test_terminated_flag_after_a_refused_initialization(kind):
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        f = Fmpy(k["fmu"])
        f.init(**{k["bad"][0]: k["bad"][1]})
        attempt("step", lambda: f.step(1e-3))
        say("after the refused initialization:", f.terminated_flag())
        f.fmu.reset()
        say("after reset:", f.terminated_flag())
    ''', kind.spec())
    assert_survived(result, "after the refused initialization: True", "after reset: False")


@pytest.mark.parametrize("name", kind_names(NATIVE, fmi=2))
def test_bad_input_libcosim(kind):
    """NaN and inf inputs set during the run (libcosim's override manipulator)."""
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        lc = Libcosim(k["fmu"])
        for name, value in k["inputs"].items():
            lc.set_initial(name, value)
        say("good steps", lc.step(3))
        lc.set_real(k["nan_input"], float(sys.argv[2]))
        say("bad step", lc.step(1), lc.last_error().strip())
        say("alive")
    ''', kind.spec(), "nan")
    assert_survived(result, "alive", "good steps True", "bad step False", "is nan")


@pytest.mark.parametrize("name", kind_names(PYTHON))
def test_simulate_fmu_over_a_refused_step(kind):
    result = run_case('''
        import json
        from fmpy import simulate_fmu
        k = json.loads(sys.argv[1])
        try:
            rows = simulate_fmu(k["fmu"], stop_time=0.01, step_size=1e-3, output_interval=1e-3,
                                start_values={k["nan_input"]: float("nan")})
            say("rows:", len(rows))
        except Exception as err:
            say("simulate_fmu raised:", err)
        say("alive")
    ''', kind.spec())
    assert_survived(result, "alive", "nan")
    if kind.fmi == 2:  # known upstream limit (sticky flag): fmpy stops quietly, the FMU's error is shown
        rows = int(result.output.split("rows:")[1].split()[0])
        assert rows < 11, result  # 11 rows for the whole run
    else:
        assert "simulate_fmu raised:" in result.output, result


@pytest.mark.parametrize("name", kind_names(NATIVE))
def test_simulate_fmu(kind, tmp_path):
    """A plain run (three in a row: simulate_fmu removes its folder each time), with a NaN
    start value of an input, with a refused parameter, and with TMPDIR (where fmpy extracts)
    under a folder named 'Jürgen 100% #1'."""
    bad = tmp_path / "Jürgen 100% #1"
    bad.mkdir()
    result = run_case('''
        import json, math, tempfile
        import numpy as np
        from fmpy import simulate_fmu
        k = json.loads(sys.argv[1])
        say("tempdir", tempfile.gettempdir())
        def run(label, **start):
            try:
                rows = simulate_fmu(k["fmu"], stop_time=0.01, step_size=1e-3, output_interval=1e-3,
                                    start_values=dict(k["inputs"], **start))
            except Exception as err:
                say(f"{label}: raised {type(err).__name__}: {err}")
                return
            values = np.array(rows.tolist(), dtype=float)
            say(f"{label}: rows {len(rows)}", "finite" if np.all(np.isfinite(values)) else "NON-FINITE OUTPUTS")
        for n in range(3):
            run(f"plain {n}")
        if sys.argv[2] == "nan":
            run("nan input", **{k["nan_input"]: float("nan")})
        bad_name, bad_value = k["bad"]
        run("bad parameter", **{bad_name: bad_value})
        say("alive")
    ''', kind.spec(), "nan" if kind.role == "controller" else "-", env={"TMPDIR": str(bad)})
    assert_survived(result, f"tempdir {bad}", "alive", "initialization was refused")
    assert_clean(result)
    assert result.output.count("rows 11 finite") == 3, result      # 0 .. 0.01 s at 1e-3: 11 rows, three times
    # FMI 3: simulate_fmu raises on the discard; FMI 2: it stops (fmi2Terminated) and returns what it has
    stopped = "raised" if kind.fmi == 3 else "rows 2 finite"   # row 0 and the forced sample at t = 0
    assert f"bad parameter: {stopped}" in result.output, result
    if kind.role == "controller":   # the plant and tracker would hang here (test_refused_step_keeps_the_fmu_usable)
        assert "is nan" in result.output and f"nan input: {stopped}" in result.output, result


@pytest.mark.parametrize("name", kind_names())
def test_errors_reach_the_host_with_logging_off(kind):
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        f = Fmpy(k["fmu"], logging=False)
        f.init()
        set_inputs(f, k)
        f.set(k["nan_input"], float("nan"))
        attempt("refused step", lambda: f.step(1e-3))
        if k["role"] == "controller":
            g = Fmpy(k["fmu"], logging=False, name="quiet")
            g.init()
            g.set("k_b", 5.0)  # logged at info: only when the host asked for logging
            h = Fmpy(k["fmu"], logging=True, name="chatty")
            h.init()
            h.set("k_b", 6.0)
        say("alive")
    ''', kind.spec())
    assert_survived(result, "alive", "is nan", "refused step: FMICallException")
    if kind.role == "controller":
        assert "set to 6.0" in result.output and "set to 5.0" not in result.output, result

# --------------------------------------------------------------------------------- call order (native)


@pytest.mark.parametrize("name", kind_names(NATIVE))
def test_wrong_call_order(kind):
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        f = Fmpy(k["fmu"])
        attempt("doStep before initialization", lambda: f.step(1e-3))
        f.init()
        set_inputs(f, k)
        attempt("step", lambda: f.step(1e-3))
        attempt("exitInitializationMode again", f.fmu.exitInitializationMode)
        attempt("step after the second exit", lambda: f.step(1e-3))
        check_finite(f, "after the second exit")
        attempt("terminate", f.fmu.terminate)
        attempt("doStep after terminate", lambda: f.step(1e-3))
        attempt("reset", f.fmu.reset)
        f.t = 0.0
        attempt("doStep after reset", lambda: f.step(1e-3))
        f.t = 0.0
        f.init()
        set_inputs(f, k)
        attempt("step after the new initialization", lambda: f.step(1e-3))
        check_finite(f, "end")
        f.free()
        say("alive")
    ''', kind.spec())
    assert_survived(result, "alive", "doStep before initialization: FMICallException",
                    "doStep after reset: FMICallException", "step after the new initialization: ok",
                    "called before a successful")
    assert_clean(result)


# Found by this suite: the native plant and tracker took a doStep after fmi2Terminate (the
# standard allows none); every native FMU now refuses it with an error until fmi2Reset.
@pytest.mark.parametrize("name", kind_names(NATIVE))
def test_do_step_after_terminate_is_refused(kind):
    result = run_case('''
        k, f = initialized(sys.argv[1])
        f.step(1e-3)
        attempt("terminate", f.fmu.terminate)
        attempt("doStep after terminate", lambda: f.step(1e-3))
        f.fmu.reset()
        f.t = 0.0
        f.init()
        set_inputs(f, k)
        attempt("step after reset and initialization", lambda: f.step(1e-3))
        f.free()
        say("alive")
    ''', kind.spec())
    assert_survived(result, "alive", "step after reset and initialization: ok")
    assert "doStep after terminate: FMICallException" in result.output, result

# --------------------------------------------------------------------------------- builds and instances


@pytest.mark.parametrize("name", kind_names(PYTHON))
def test_two_builds_and_the_host_project_never_share_code(kind, variants, name):
    result = run_case('''
        import gc, inspect, json, os
        from rise_cbf import rise_cbf_filter, plants, fmi_units  # the host's own (installed) copy, imported first
        host_files = {m: sys.modules[m].__file__ for m in ("rise_cbf.rise_cbf_filter", "rise_cbf.plants", "rise_cbf.fmi_units")}
        k = json.loads(sys.argv[1])
        instances = []
        for n, path in enumerate(sys.argv[2:4]):
            f = Fmpy(path, name=f"build{n}")
            f.init()
            set_inputs(f, k)
            f.step(1e-3)
            instances.append(f)
        slaves = [o for o in gc.get_objects() if any(c.__name__ == "HostSafety" for c in type(o).__mro__)]
        for f in instances:
            mine = [o for o in slaves if getattr(o, "instance_name", None) == f.fmu.instanceName]
            files = {inspect.getfile(c) for o in mine for c in type(o).__mro__
                     if c.__module__.split(".")[0] not in ("builtins", "abc", "pythonfmu", "pythonfmu3")}
            foreign = sorted(p for p in files if not p.startswith(f.unzipdir))
            say(f.fmu.instanceName, "classes from", len(files), "files; foreign:", foreign or "none")
        say("host modules unchanged:", {m: sys.modules[m].__file__ for m in host_files} == host_files)
        from fmpy import simulate_fmu
        for path in (sys.argv[2], sys.argv[2], sys.argv[3]):  # simulate_fmu deletes its folder each time
            say("simulate_fmu rows:", len(simulate_fmu(path, stop_time=0.003, step_size=1e-3, output_interval=1e-3)))
    ''', kind.spec(), kind.path, variants[name])
    assert_survived(result, "build0 classes from", "build1 classes from", "host modules unchanged: True")
    assert result.output.count("foreign: none") == 2, result
    assert result.output.count("simulate_fmu rows: 4") == 3, result


@pytest.mark.parametrize("name", kind_names(NATIVE))
def test_second_instantiation_in_one_process(kind):
    """Two live instances of one FMU (one shared library), stepped in turn, with different
    inputs: each equals itself run alone, bit for bit (no global state in the C)."""
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        def inputs(n, j):
            return {name: value * (1.0 + 0.1 * j) + 1e-3 * n for name, value in k["inputs"].items()}
        def outputs(f):
            return [float(x).hex() for x in f.get_real(f.real_outputs())]
        folder = extract_to(k["fmu"])
        a, b = Fmpy(k["fmu"], unzipdir=folder, name="a"), Fmpy(k["fmu"], unzipdir=folder, name="b")
        a.init(); b.init()
        together = {0: [], 1: []}
        for n in range(200):
            for j, f in enumerate((a, b)):
                for name, value in inputs(n, j).items():
                    f.set(name, value)
                f.step(1e-3)
                together[j].append(outputs(f))
        a.free(); b.free()
        for j in (0, 1):
            f = Fmpy(k["fmu"], unzipdir=folder, name=f"alone{j}")
            f.init()
            alone = []
            for n in range(200):
                for name, value in inputs(n, j).items():
                    f.set(name, value)
                f.step(1e-3)
                alone.append(outputs(f))
            f.free()
            say(f"instance {j}: equal alone:", alone == together[j])
        say("instances differ:", together[0] != together[1])
    ''', kind.spec())
    assert_survived(result, "instance 0: equal alone: True", "instance 1: equal alone: True", "instances differ: True")


@pytest.mark.parametrize("name", kind_names(NATIVE, fmi=2))
def test_two_instances_in_one_libcosim_execution(kind):
    result = run_case('''
        import json, os
        from libcosimpy.CosimSlave import CosimLocalSlave
        k = json.loads(sys.argv[1])
        lc = Libcosim(k["fmu"])
        second = lc.execution.add_local_slave(CosimLocalSlave(fmu_path=os.path.abspath(k["fmu"]), instance_name="inst2"))
        say("second index", second)
        for name, value in k["inputs"].items():
            lc.set_initial(name, value)
        say("ran", lc.step(200))
    ''', kind.spec())
    assert_survived(result, "second index 1", "ran True")


@pytest.mark.parametrize("name", kind_names(PYTHON))
def test_sys_path_stays_flat_over_instantiations(kind):
    """20 instantiate/free cycles leave sys.path as it was (its growth, one entry per
    instantiation, was what made instantiation slower and slower: any growth shows after
    one cycle); the time per cycle is measured in bench/bench_instantiate.py (2000 cycles,
    last 100 within 1.5x of the first 100), not here: a timed test fails on a loaded machine."""
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        folder = extract_to(k["fmu"])
        md = description(k["fmu"])
        before = len(sys.path)
        for n in range(20):
            f = Fmpy(k["fmu"], unzipdir=folder, name=f"i{n}", md=md)
            f.free()
        say("sys.path", before, "->", len(sys.path))
    ''', kind.spec())
    assert_survived(result, "sys.path")
    line = next(line for line in result.output.splitlines() if line.startswith("sys.path"))
    before, after = line.split()[1], line.split()[3]
    assert before == after, result


#: The most a cycle may leave allocated, and the cycles: measured after the warm-up ones.
LEAK_KIB_PER_CYCLE, WARM_UP, MEASURED = 4, 50, 150


@pytest.mark.parametrize("name", kind_names(NATIVE))
def test_instantiate_free_cycles_keep_memory_flat(kind):
    """Instantiate / init / step / free cycles in one process: after 50 cycles, 150 more grow
    the resident memory by less than 4 KiB a cycle (the C frees what it allocates). Only
    what stays allocated counts: the model description is read once, and each cycle's
    garbage (fmpy's instances hold reference cycles) is collected at once, before it piles
    up in the oldest generation and raises the heap's high-water mark (which it did by up to
    1.8 MiB in 250 cycles). Without the FMU a leak of 5 KiB a cycle reads 760 KiB here, none
    0 to 4 KiB. The control: 20 instances kept alive (about 80 KiB each) must show, or the
    reading is blind."""
    result = run_case('''
        import gc, json, resource
        k = json.loads(sys.argv[1])
        warm_up, measured = int(sys.argv[2]), int(sys.argv[3])
        folder = extract_to(k["fmu"])
        md = description(k["fmu"])
        def rss():
            gc.collect()
            with open("/proc/self/statm") as fh:
                return int(fh.read().split()[1]) * resource.getpagesize()
        def cycle(n):
            f = Fmpy(k["fmu"], unzipdir=folder, name=f"i{n}", md=md)
            f.init()
            set_inputs(f, k)
            f.step(1e-3)
            return f
        def cycles(count):
            for n in range(count):
                cycle(n).free()
                gc.collect(1)
        cycles(warm_up)
        start = rss()
        cycles(measured)
        say("rss growth KiB:", (rss() - start) // 1024)
        start = rss()
        kept = [cycle(n) for n in range(20)]
        say("control: 20 instances kept, KiB:", (rss() - start) // 1024)
    ''', kind.spec(), WARM_UP, MEASURED)
    assert_survived(result, "rss growth KiB:", "control: 20 instances kept")
    growth = int(result.output.split("rss growth KiB:")[1].split()[0])
    control = int(result.output.split("20 instances kept, KiB:")[1].split()[0])
    assert growth < LEAK_KIB_PER_CYCLE * MEASURED and control > LEAK_KIB_PER_CYCLE * 20, result

# --------------------------------------------------------------------------------- GUID


#: What a wrong GUID does, per backend.
GUID = {
    # known upstream limit: neither pythonfmu nor pythonfmu3 hands the host's GUID to the FMU's code;
    # the model description of another build is refused at initialization, and by the harness
    PYTHON: ("instantiated with a wrong GUID: accepted", "got GUID", "harness: FmuCallError",
             "the model description and resources/ come from different builds",
             "the model description and the code come from different builds"),
    # the native FMUs check the GUID / instantiation token: instantiation fails
    NATIVE: ("wrong GUID from the host: Exception", "model description of another build: Exception"),
}


@pytest.mark.parametrize("name", kind_names())
def test_guid(kind, tmp_path):
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        f = attempt("wrong GUID from the host", lambda: Fmpy(k["fmu"], guid="{wrong-guid-from-the-host}"))
        if not isinstance(f, BaseException):
            f.init()
            say("instantiated with a wrong GUID: accepted")
            f.free()
        g = attempt("model description of another build", lambda: Fmpy(sys.argv[2]))
        if not isinstance(g, BaseException):
            attempt("init (model description of another build)", g.init)
            attempt("step", lambda: g.step(1e-3))
            g.free()
        from rise_cbf.harness.fmi.fmi2_instance import FmuInstance
        from rise_cbf.harness.fmi.fmi3_instance import Fmu3Instance
        attempt("harness", lambda: (FmuInstance if k["fmi"] == 2 else Fmu3Instance)(sys.argv[2], "h"))
        f = Fmpy(k["fmu"])
        f.init()
        set_inputs(f, k)
        f.step(1e-3)
        say("the right GUID runs")
        f.free()
        say("alive")
    ''', kind.spec(), tampered(kind, tmp_path))
    assert_survived(result, "alive", "the right GUID runs", *GUID[kind.backend])


@pytest.mark.parametrize("name", kind_names(PYTHON, fmi=2))
def test_guid_libcosim(kind, tmp_path):
    result = run_case('''
        lc = Libcosim(sys.argv[1])
        say("step", lc.step(1))
        say("alive")
    ''', tampered(kind, tmp_path))
    assert_survived(result, "alive", "step False", "got GUID")


@pytest.mark.parametrize("name", kind_names(NATIVE, fmi=2))
def test_known_limit_libcosim_dies_on_a_null_instance(kind, tmp_path):
    """Upstream (libcosim 0.0.6 via libcosimpy): a model description of another build makes
    the native FMU refuse in fmi2Instantiate with NULL, as the FMI standard says, after logging
    why; libcosim then dereferences the NULL instance: SIGSEGV. (The Python FMUs never return
    NULL for this reason: test_guid_libcosim.) If this fails, libcosim or the FMU changed:
    update docs/native_controller.md."""
    result = run_case('''
        try:
            lc = Libcosim(sys.argv[1])
            say("step", lc.step(1))
        except Exception as err:
            say("libcosim refused:", type(err).__name__, err)
        say("alive")
    ''', tampered(kind, tmp_path))
    assert not survived(result) and result.signal == "SIGSEGV", result
    assert "got a GUID that is not this FMU's" in result.output and "alive" not in result.output, result

# --------------------------------------------------------------------------------- Ctrl-C


@pytest.mark.parametrize("name", kind_names())
def test_ctrl_c_reaches_a_plain_fmpy_loop_as_keyboard_interrupt(kind):
    result = run_case('''
        k, f = initialized(sys.argv[1])
        f.step(1e-4)
        say("READY")
        from fmpy.fmi1 import FMICallException
        try:
            while f.t < 1000.0:
                try:
                    f.step(1e-4)
                except FMICallException as err:  # the step the interrupt cut short is refused, not taken
                    say("step refused by the interrupt:", err)
                    wait(1.0)  # the interrupt follows as soon as the FMU's code has returned
        except KeyboardInterrupt:
            say("host got KeyboardInterrupt")
        try:
            f.step(1e-4)
        except FMICallException:  # the interrupt came after the FMU's step and before the host's t += h
            f.t += 1e-4
        for _ in range(5):
            f.step(1e-4)
        say("stepped after the interrupt")
        f.free()
    ''', kind.spec(), interrupt_after=0.5)
    assert_survived(result, "host got KeyboardInterrupt", "stepped after the interrupt")


@pytest.mark.parametrize("name", kind_names(fmi=2))
def test_ctrl_c_with_libcosim(kind):
    """Ctrl-C during a libcosim run, which then goes on; the host exits with the instance alive."""
    result = run_case('''
        import json
        k = json.loads(sys.argv[1])
        lc = Libcosim(k["fmu"], step=1e-4)
        for name, value in k["inputs"].items():
            lc.set_initial(name, value)
        lc.step(1)
        say("READY")
        try:
            while True:
                lc.step(10)
        except KeyboardInterrupt:
            say("host got KeyboardInterrupt")
        say("stepped after the interrupt", lc.step(5))
    ''', kind.spec(), interrupt_after=0.5)
    assert_survived(result, "host got KeyboardInterrupt", "stepped after the interrupt True")

# --------------------------------------------------------------------------------- the counts


def _backend(item) -> str:
    """The backend a collected case drives: its kind's (the fault controllers are Python FMUs)."""
    name = getattr(item, "callspec", None) and item.callspec.params.get("name")
    return KINDS[name].backend if name in KINDS else PYTHON


@pytest.mark.parametrize("backend", BACKENDS)
def test_suite_matrix(request, backend):
    """The counts docs/failure_policy.md (python) and docs/native_controller.md (native)
    report: collected cases by host, known limits."""
    items = [i for i in request.session.items if i.fspath == request.node.fspath
             and not i.name.startswith("test_suite_matrix") and _backend(i) == backend]
    known = [i for i in items if "known_limit" in i.name]
    if backend == PYTHON:
        children = [i for i in items if not i.name.startswith("test_runtime_requirements_are_stated")]
        slow = [i for i in items if i.get_closest_marker("slow")]
        print(f"\nhost-safety suite: {len(children)} child-process cases ({len(slow)} slow) and "
              f"{len(items) - len(children)} in-process checks; {len(known)} cases assert a known upstream crash")
    else:
        hosts = {"libcosim": 0, "simulate_fmu": 0, "fmpy": 0}
        for i in items:
            hosts["libcosim" if "libcosim" in i.name else "simulate_fmu" if "simulate_fmu" in i.name else "fmpy"] += 1
        found = [i for i in items if i.get_closest_marker("xfail")]
        print(f"\nnative host-safety suite: {len(items)} child-process cases: {hosts}; {len(known)} assert a known "
              f"upstream crash (libcosim on a NULL instance), {len(found)} strict xfail (found here, not fixed)")
    assert items
