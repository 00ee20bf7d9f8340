"""What keeps a Python-backed FMU from taking its host process down.

pythonfmu 0.7 (FMI 2) and pythonfmu3 0.3.4 (FMI 3) run the FMU's Python code inside
the host's interpreter, through a compiled C++ layer with these behaviours (seen from
plain fmpy and libcosimpy hosts; see docs/failure_policy.md):

* **Any Python exception escaping a slave method is fatal, and leaves dangling
  pointers.** The C++ layer releases the instance, its class and its log queue, keeps
  the pointers, and releases them again at the next fatal error or at
  ``fmi2FreeInstance``: the second release crashes the host. :class:`HostSafety` wraps
  every method the C++ layer calls. ``do_step`` never raises (a failure is a refused
  step: ``False``, i.e. fmi2Discard / fmi3Discard, the FMU stays usable). Nor do the
  initialization calls: a refused initialization (an invalid parameter) is logged at
  error status and every later ``do_step`` is refused with the same message, because a
  fatal status there makes libcosim abort the host. The other methods (get/set, FMU
  state, model exchange) raise only to fail their FMI call (pythonfmu has no other
  failure status), and first take one extra reference to each of the three objects,
  which the C++ layer's extra release gives back: the pointers stay valid, a later call
  answers fatal again instead of crashing, and freeing the instance is safe.
* **KeyboardInterrupt and SystemExit** (raised by user code in a system description)
  are contained like any exception; a KeyboardInterrupt is then handed back to the
  host's main thread once the FMU's code has returned. **Ctrl-C** itself never raises
  inside an FMU: Python raises KeyboardInterrupt at the first instruction of whatever
  Python function runs next, which is the method the C++ layer calls if the signal
  arrived during an FMI call, outside any ``try``. While the host keeps Python's default
  SIGINT handler, the guard installs one that raises KeyboardInterrupt as before in the
  host's code and, inside an FMU's code, hands it back once that code has returned: the
  host sees KeyboardInterrupt after the FMI call, which completed normally.
* **FMI 2 log messages are printf formats.** pythonfmu 0.7 passes the message to the
  host's variadic logger as the format string: a ``%`` in it (a user's String value
  echoed back) is interpreted, and ``%s%s%s`` crashes the host. Every FMI 2 message is
  escaped (:func:`fmi2_text`).
* **FMI 2 with loggingOn = False drops every message**, errors included (the C++
  logger's debug flag gates them all). Errors and warnings are not debug logging: before
  logging one, the guard turns the flag on (after checking pythonfmu 0.7's logger layout
  against the instance name), and it drops info messages itself while the host asked for
  no logging.
* **The resources folder is prepended to ``sys.path`` at every instantiation**, for good
  (2000 instantiations: 2000 entries, and every failed import, e.g. osqp's optional
  backends, scans them all). Each instance removes its folder again: the bundled code is
  found through the build's private namespace (:mod:`fmi_namespace`), not ``sys.path``.
* **Use-after-free at process exit**: each library keeps a static interpreter-state
  pointer that the C++ static destructors free before the library's destructor function
  resets it. The guard registers an :mod:`atexit` handler that calls the library's own
  ``finalizePythonInterpreter`` first (Python's atexit handlers run before the C exit
  handlers), which makes the later calls no-ops.
* **The GUID or instantiation token is never handed to the Python code**, so the host's
  value cannot be checked here. The guard checks the one thing it can: the
  ``modelDescription.xml`` beside ``resources/`` carries the GUID this code was built
  with (``fmu_manifest.json``); a mismatch refuses instantiation.
* **An FMU state is JSON that nothing checks**: pythonfmu serializes ``_get_fmu_state``'s
  dict as JSON and hands whatever bytes it gets back to ``_set_fmu_state``, so a number
  changed on a disk or by hand is silently restored. The guard seals every state it saves
  (:func:`seal_state`: the build identity, the digest of the bundled code, and the CRC-32 of
  the state's canonical JSON) and
  refuses a state whose seal is missing, names another build or does not match
  (:func:`seal_problem`), with the reason logged.

Standard library only: it is bundled into every FMU and imported before numpy.
"""
from __future__ import annotations

import _thread
import atexit
import ctypes
import functools
import inspect
import json
import os
import re
import signal
import sys
import threading
import time
import traceback
import zlib
from typing import Optional

#: Methods the pythonfmu 0.7 C++ layer calls on an FMI 2 slave (instance, then class level).
FMI2_ENTRY_POINTS = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
                     "terminate", "get_real", "get_integer", "get_boolean", "get_string", "set_real",
                     "set_integer", "set_boolean", "set_string", "_get_fmu_state", "_set_fmu_state")
#: Methods the pythonfmu3 0.3.4 C++ layer calls on an FMI 3 slave.
FMI3_ENTRY_POINTS = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
                     "terminate", "get_float64", "get_int32", "get_int64", "get_uint64", "get_boolean",
                     "get_string", "set_float64", "set_int32", "set_int64", "set_uint64", "set_boolean",
                     "set_string", "get_continuous_states", "get_continuous_state_derivatives",
                     "get_nominals_of_continuous_states", "set_continuous_states",
                     "get_number_of_continuous_states", "get_number_of_event_indicators",
                     "get_event_indicators", "set_time", "update_discrete_states", "_get_fmu_state",
                     "_set_fmu_state")
#: Static methods called on the class (pythonfmu: ``pClass_``), in both versions.
STATE_CODECS = ("_fmu_state_to_bytes", "_fmu_state_from_bytes")
#: Methods whose failure is contained (logged, the call succeeds).
CONTAINED = ("terminate",)
#: Initialization calls: a failure (an invalid parameter, most often) is logged, the call
#: succeeds, and every later ``do_step`` is refused with the same message. A fatal status
#: here would leave the instance dead, and libcosim aborts the host (std::terminate) on
#: any failure during initialization; a refused step it reports and survives.
INITIALIZATION = ("setup_experiment", "enter_initialization_mode", "exit_initialization_mode")

#: Key of a deserialized FMU state that was refused (bad bytes): its value is the reason.
REFUSED_STATE = "__refused_fmu_state__"
#: Key of an FMU state's seal (:func:`seal_state`): the build identity and the checksum.
STATE_SEAL = "__fmu_state_seal__"


class FmuRefusal(Exception):
    """Raised by a facade, after it logged why, to make an FMI call fail."""


def fmi2_text(text: str) -> str:
    """``text`` safe as a printf format (pythonfmu 0.7 hands FMI 2 messages to the host's
    variadic logger as the format string): every ``%`` doubled."""
    return str(text).replace("%", "%%")


# --- references the C++ layer releases once too often -------------------------------------

_incref = ctypes.pythonapi.Py_IncRef
_incref.argtypes = [ctypes.py_object]
_incref.restype = None


def _pin_for_fatal(instance) -> None:
    """One extra reference to what the C++ layer releases on a fatal error (the instance,
    its class, its log queue): they then stay valid while it keeps pointing at them."""
    for obj in (instance, type(instance), getattr(instance, "log_queue", None)):
        if obj is not None:
            _incref(obj)


# --- FMI 2 logging with loggingOn = False -------------------------------------------------

#: pythonfmu 0.7's ``PyLogger`` (x86-64, libstdc++): vtable, ``bool debugLogging_`` at 8,
#: ``std::string instanceName_`` at 16 (data pointer, length, 16-byte buffer). Checked
#: against the disassembly of ``PyLogger::log`` (``cmpb $0x0, 0x8(%rdi)``).
_FLAG_OFFSET, _NAME_OFFSET = 8, 16
#: Loggers whose flag this process turned on (their host asked for no logging).
_FORCED_LOGGERS = set()


class _Fmi2LogGate:
    """The debug-logging flag of one pythonfmu 0.7 logger, or an inert gate if its
    layout does not check out (then messages go where pythonfmu sends them)."""

    def __init__(self, address, instance_name: str):
        self._flag = None
        self.address = address
        if not isinstance(address, int) or address <= 0 or sys.maxsize < 2 ** 32 or sys.platform == "win32":
            return
        try:
            name = instance_name.encode("utf-8")
            flag = ctypes.c_uint8.from_address(address + _FLAG_OFFSET)
            data = ctypes.c_void_p.from_address(address + _NAME_OFFSET).value
            length = ctypes.c_size_t.from_address(address + _NAME_OFFSET + 8).value
            inline = address + _NAME_OFFSET + 16
            if flag.value not in (0, 1) or length != len(name) or not data:
                return
            if data != inline and not _pythonfmu_is("0.7.0"):
                return  # only dereference a heap pointer where the layout is the known one
            if ctypes.string_at(data, length) != name:
                return
        except (ValueError, TypeError, OSError):
            return
        self._flag = flag

    def host_logging(self) -> bool:
        """Whether the host asked for all messages (loggingOn / fmi2SetDebugLogging)."""
        if self._flag is None:
            return True
        on = bool(self._flag.value)
        if not on:
            _FORCED_LOGGERS.discard(self.address)
        return on and self.address not in _FORCED_LOGGERS

    def open(self) -> None:
        """Let the next messages through whatever the host asked (for errors and warnings)."""
        if self._flag is not None and not self._flag.value:
            self._flag.value = 1
            _FORCED_LOGGERS.add(self.address)


def _pythonfmu_is(version: str) -> bool:
    module = sys.modules.get("pythonfmu")
    return getattr(getattr(module, "_version", None), "__version__", None) == version or \
        getattr(module, "__version__", None) == version


# --- interrupts ---------------------------------------------------------------------------

#: Folders of this process's FMU code (frames there are "inside an FMU").
_FMU_FOLDERS = set()


#: The host's frame whose FMI call an interrupt is to follow, and the instruction it was at
#: (None: no interrupt pending). While that frame is still at that instruction, its FMI call
#: has not returned, even when no FMU code runs: pythonfmu's C++ layer hands the log
#: messages to the host's logger callback after the slave method has returned, and a
#: KeyboardInterrupt raised in a C callback is printed and dropped, never reaching the host.
_PENDING_CALL = None


def _is_fmu_frame(frame) -> bool:
    """Whether ``frame`` runs this file's or an FMU's code."""
    filename = os.path.abspath(frame.f_code.co_filename)
    return filename == os.path.abspath(__file__) or any(filename.startswith(f + os.sep) for f in _FMU_FOLDERS)


def _inside_fmu(frame) -> bool:
    """Whether a thread whose current frame is ``frame`` is running an FMU's code."""
    for _ in range(200):
        if frame is None:
            return False
        if _is_fmu_frame(frame):
            return True
        frame = frame.f_back
    return False


def _inside_pending_call(frame) -> bool:
    """Whether ``frame`` runs inside the FMI call recorded in :data:`_PENDING_CALL` (a host
    callback the FMU's C++ layer calls, such as its logger): the recorded host frame is an
    ancestor of ``frame``, still at the instruction that made the call."""
    pending = _PENDING_CALL
    if pending is None or frame is None:
        return False
    host, instruction = pending
    ancestor = frame.f_back
    for _ in range(200):
        if ancestor is None:
            return False
        if ancestor is host:
            return host.f_lasti == instruction
        ancestor = ancestor.f_back
    return False


def _record_pending_call(frame) -> None:
    """Record the host frame under ``frame`` (a frame of the main thread inside an FMU's
    code) in :data:`_PENDING_CALL`: the first one that is not an FMU's."""
    global _PENDING_CALL
    for _ in range(200):
        if frame is None:
            return
        if not _is_fmu_frame(frame):
            _PENDING_CALL = (frame, frame.f_lasti)
            return
        frame = frame.f_back


def _sigint(signum, frame):
    """SIGINT handler while an FMU is loaded: Python's own (raise KeyboardInterrupt), except
    when the signal is handled inside an FMU's code, where the exception would reach the
    C++ layer (at the first instruction of the method it calls, before any ``try`` could
    catch it): then it is handed back once the FMU's code has returned."""
    global _PENDING_CALL
    if _inside_fmu(frame):
        _record_pending_call(frame)
        _deliver_when_returned()
        return
    if _inside_pending_call(frame):  # a host callback within the FMI call: the call is still on
        _deliver_when_returned()
        return
    _PENDING_CALL = None
    raise KeyboardInterrupt


def install_interrupt_handler() -> None:
    """Use :func:`_sigint` for SIGINT, if the host keeps Python's default handler (a host
    with its own handler keeps it) and this is the main thread."""
    try:
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, _sigint)
    except (ValueError, OSError, AttributeError):  # not the main thread, or no signals here
        pass


def redeliver_interrupt() -> None:
    """Raise KeyboardInterrupt in the host's main thread once its FMI call has returned
    (called by an FMU's code that caught one).

    Raising it here would turn it into a fatal FMI status; calling
    ``_thread.interrupt_main()`` from the FMU's own frame would make Python raise it at
    once, still inside the FMU.
    """
    if threading.current_thread() is threading.main_thread():
        _record_pending_call(sys._getframe(1))
    _deliver_when_returned()


def _deliver_when_returned() -> None:
    """A helper thread waits until the main thread is neither in an FMU's code nor in a
    callback of the recorded FMI call (the host frame that made the call has moved on, or
    the call is blocked in C), then interrupts it (at most 2 s later in any case); the
    SIGINT handler checks again where the interrupt lands."""
    main = threading.main_thread().ident

    def deliver():
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            current = sys._current_frames().get(main)
            if not (_inside_fmu(current) or _inside_pending_call(current)):
                break
            time.sleep(0.001)
        _thread.interrupt_main()

    threading.Thread(target=deliver, name="fmu-interrupt", daemon=True).start()


# --- process exit -------------------------------------------------------------------------

_RELEASED_LIBRARIES = set()


def release_interpreter_state_at_exit(resources: str) -> None:
    """Call each library's ``finalizePythonInterpreter`` from an atexit handler (once per
    library), before the C++ static destructors free the state it would then reset."""
    binaries = os.path.join(os.path.dirname(os.path.abspath(resources)), "binaries")
    try:
        platforms = os.listdir(binaries)
    except OSError:
        return
    for platform in platforms:
        folder = os.path.join(binaries, platform)
        for name in (os.listdir(folder) if os.path.isdir(folder) else ()):
            path = os.path.join(folder, name)
            if name.endswith((".so", ".dylib")) and path not in _RELEASED_LIBRARIES:
                _RELEASED_LIBRARIES.add(path)
                atexit.register(_finalize_library, path)


def _finalize_library(path: str) -> None:
    """The library's ``finalizePythonInterpreter``, if the library is loaded (RTLD_NOLOAD)."""
    try:
        library = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
    except OSError:  # not loaded (any more): nothing to release
        return
    release = getattr(library, "finalizePythonInterpreter", None)
    if release is not None:
        release.restype = None
        release()


# --- the model description beside resources/ ------------------------------------------------

_GUID_CHECKED = {}
_GUID_PATTERN = re.compile(rb'\s(?:guid|instantiationToken)\s*=\s*"([^"]*)"')


def guid_problem(resources: str) -> Optional[str]:
    """A message when ``modelDescription.xml`` beside ``resources/`` names another GUID
    than the one this code was built with (``fmu_manifest.json``), else None."""
    resources = os.path.abspath(resources)
    if resources not in _GUID_CHECKED:
        problem = None
        try:
            with open(os.path.join(resources, "fmu_manifest.json"), encoding="utf-8") as f:
                expected = json.load(f).get("guid")
            with open(os.path.join(os.path.dirname(resources), "modelDescription.xml"), "rb") as f:
                head = f.read(8192)
            found = _GUID_PATTERN.search(head)
            if expected and found and found.group(1).decode("utf-8", "replace") != expected:
                problem = (f"modelDescription.xml: got GUID {found.group(1).decode('utf-8', 'replace')!r}, "
                           f"expected {expected!r} (the GUID this FMU's code was built with): the model "
                           "description and resources/ come from different builds")
        except (OSError, ValueError, AttributeError):
            problem = None
        _GUID_CHECKED[resources] = problem
    return _GUID_CHECKED[resources]


def build_identity(resources: str) -> str:
    """The build's part of the identity an FMU state carries (:func:`state_identity`): the
    digest of the code this FMU bundles and its kind (``fmu_manifest.json`` in ``resources/``:
    ``code``, the same in the FMI 2 and the FMI 3 build of one source, so that a state moves
    between them; else the GUID / instantiation token), or "-" without a manifest."""
    try:
        with open(os.path.join(os.path.abspath(resources), "fmu_manifest.json"), encoding="utf-8") as f:
            manifest = json.load(f)
            return f"{manifest.get('code') or manifest.get('guid') or ''}-{manifest.get('kind', '')}"
    except (OSError, ValueError, AttributeError):
        return ""


# --- the guard ----------------------------------------------------------------------------

def _where(err: BaseException) -> str:
    """``file:line`` of the innermost frame of an exception (for the log)."""
    frames = traceback.extract_tb(err.__traceback__)
    if not frames:
        return ""
    last = frames[-1]
    return f" (at {os.path.basename(last.filename)}:{last.lineno})"


def _guard(name: str, func):
    """``func`` (a slave method called by the C++ layer) wrapped by the guard's policy."""

    if name == "do_step":
        @functools.wraps(func)
        def entry(self, current_time, step_size):
            if self._fmi_fatal is not None:
                self._fmi_refuse_dead(name)
            if self._fmi_init_refused is not None:
                self._fmi_log("error", f"doStep at t = {current_time:.6g} refused: the initialization was refused "
                                       f"({self._fmi_init_refused}); reset the instance and initialize it again")
                return False
            try:
                return func(self, current_time, step_size)
            except BaseException as err:  # noqa: B902 -- nothing may reach the C++ layer
                interrupted = isinstance(err, KeyboardInterrupt)
                what = "interrupted (KeyboardInterrupt)" if interrupted else f"{type(err).__name__}: {err}{_where(err)}"
                try:
                    self._fmi_step_refused(err)
                except Exception:  # noqa: BLE001 -- the hook must not turn a refusal into a crash
                    pass
                self._fmi_log("error", f"doStep at t = {current_time:.6g}: {what}; the step is not taken "
                                       "(the FMU stays usable: retry the step, reset, or restore a saved state)")
                if interrupted:
                    redeliver_interrupt()
                return False
    elif name in INITIALIZATION:
        @functools.wraps(func)
        def entry(self, *args):
            if self._fmi_fatal is not None:
                self._fmi_refuse_dead(name)
            if self._fmi_init_refused is not None:
                if name == "exit_initialization_mode":
                    self._fmi_log("error", f"initialization refused: {self._fmi_init_refused}")
                return None
            try:
                return func(self, *args)
            except BaseException as err:  # noqa: B902
                text = str(err) if isinstance(err, FmuRefusal) else f"{type(err).__name__}: {err}{_where(err)}"
                if not isinstance(err, FmuRefusal):
                    self._fmi_log("error", f"{name}: {text}")
                self._fmi_open_log()
                self.__dict__["_fmi_init_refused"] = text
                if isinstance(err, KeyboardInterrupt):
                    redeliver_interrupt()
                return None
    elif name in CONTAINED:
        @functools.wraps(func)
        def entry(self, *args):
            try:
                return func(self, *args)
            except BaseException as err:  # noqa: B902
                self._fmi_log("error", f"{name}: {type(err).__name__}: {err}{_where(err)} (ignored)")
                if isinstance(err, KeyboardInterrupt):
                    redeliver_interrupt()
                return None
    else:
        @functools.wraps(func)
        def entry(self, *args):
            if self._fmi_fatal is not None:
                self._fmi_refuse_dead(name)
            if name == "_set_fmu_state":
                problem = _state_problem(self, func, args[0] if args else None)
                if problem is not None:
                    self._fmi_log("error", f"set FMU state refused: {problem}")
                    self._fmi_fail(name, FmuRefusal(problem))
                args = ({k: v for k, v in args[0].items() if k != STATE_SEAL},)
            call = func
            if name == "_get_fmu_state":
                def call(self):
                    return seal_state(func(self), state_identity(self))
            try:
                return call(self, *args)
            except KeyboardInterrupt:
                redeliver_interrupt()
                try:  # the call was cut short by the interrupt, not refused: do it again
                    return call(self, *args)
                except BaseException as err:  # noqa: B902
                    self._fmi_fail(name, err)
            except BaseException as err:  # noqa: B902
                self._fmi_fail(name, err)
    entry._fmi_guarded = True
    return entry


def _house_keeping(resources: str) -> None:
    """What every instantiation by the C++ layer needs: its resources folder out of
    ``sys.path`` again, the exit-time release of its library registered, and its folder
    first in the build's namespace."""
    resources = os.path.abspath(resources)
    # the C++ layer prepends it at every instantiation (fmpy's FMI 3 path ends with a "/")
    sys.path[:] = [p for p in sys.path if not (isinstance(p, str) and p and os.path.abspath(p) == resources)]
    _FMU_FOLDERS.add(os.path.dirname(resources))
    release_interpreter_state_at_exit(resources)
    install_interrupt_handler()
    namespace = sys.modules.get(__name__.partition(".")[0])
    register = getattr(namespace, "register_resources", None)
    if register is not None:
        register(resources)


def _requirements() -> str:
    """What this build needs in the host (its namespace module reads the manifest)."""
    namespace = sys.modules.get(__name__.partition(".")[0])
    text = getattr(namespace, "requirements_text", None)
    return text() if callable(text) else ""


def _guard_init(init):
    """A facade's ``__init__`` that never fails when the C++ layer instantiates it: the
    instance becomes an unavailable slave (:func:`unavailable_slave`) that says why.

    An exception here would make instantiation return NULL, which libcosim does not
    survive; a builder (no ``logger`` argument) still gets the exception.
    """
    @functools.wraps(init)
    def safe_init(self, **kwargs):
        try:
            init(self, **kwargs)
        except BaseException as err:  # noqa: B902
            if "logger" not in kwargs:
                raise
            fallback = unavailable_slave(self.fmi_version, err, _requirements())
            self.__class__ = fallback
            self.__dict__.clear()
            fallback.__init__(self, **kwargs)
    safe_init._fmi_guarded = True
    return safe_init


def state_identity(instance) -> str:
    """The identity an FMU state of ``instance`` carries: its build's (:func:`build_identity`)
    and the CRC-32 of its variables' names (two FMUs of one code base differ there)."""
    identity = instance.__dict__.get("_fmi_state_identity")
    if identity is None:
        # FMI 3 declares the independent variable (time), FMI 2 does not: a state moves between them
        names = sorted(str(v.name) for v in getattr(instance, "vars", {}).values()
                       if not str(getattr(v, "causality", "")).endswith("independent"))
        identity = f"{instance.__dict__.get('_fmi_build', '-')}-{zlib.crc32('|'.join(names).encode()):08x}"
        instance.__dict__["_fmi_state_identity"] = identity
    return identity


def state_checksum(payload) -> int:
    """The CRC-32 of an FMU state's payload in its canonical JSON form (keys sorted, as the
    state reads back from its serialized bytes), for :func:`seal_state`."""
    text = json.dumps(json.loads(json.dumps(payload)), sort_keys=True)
    return zlib.crc32(text.encode("utf-8"))


def seal_state(state, build: str):
    """``state`` (a dict of the slave's ``_get_fmu_state``) with its seal: the build identity
    (:func:`state_identity`) and the CRC-32 of the rest (:func:`state_checksum`). A state that is not a dict is returned as it is
    (setting it is refused)."""
    if not isinstance(state, dict):
        return state
    payload = {k: v for k, v in state.items() if k != STATE_SEAL}
    return {**payload, STATE_SEAL: {"build": build, "crc32": state_checksum(payload)}}


def seal_problem(state: dict, build: str) -> Optional[str]:
    """Why a state's seal refuses it (None if it holds): no seal, another build, or a payload
    whose checksum is not the seal's (a number or a name changed after it was saved)."""
    seal = state.get(STATE_SEAL)
    if not isinstance(seal, dict) or not isinstance(seal.get("crc32"), int) or "build" not in seal:
        return f"got a state without its seal ({STATE_SEAL!r}: build identity and checksum), expected a state " \
               "saved by this FMU"
    if seal["build"] != build:
        return f"got a state of another build (build identity {seal['build']!r}, expected {build!r}: the digest " \
               "of this FMU's code, its kind and its variables)"
    try:
        crc = state_checksum({k: v for k, v in state.items() if k != STATE_SEAL})
    except (TypeError, ValueError) as err:
        return f"got a state that is not JSON ({err}), expected a state saved by this FMU"
    if crc != seal["crc32"]:
        return f"the state's checksum (CRC-32) does not match its content: got {crc:#010x}, expected " \
               f"{seal['crc32']:#010x} (a number or a name was changed after it was saved)"
    return None


def _state_problem(instance, func, state) -> Optional[str]:
    """Why ``state`` must not be set (None if it may): a refused deserialization, a broken seal
    (:func:`seal_problem`), or, for pythonfmu's own ``_set_fmu_state`` (which sets any name it
    is given as an attribute, replacing the slave's own), a key that is not one of the FMU's
    variables."""
    if isinstance(state, dict) and REFUSED_STATE in state:
        return str(state[REFUSED_STATE])
    if isinstance(state, dict):
        problem = seal_problem(state, state_identity(instance))
        if problem is not None:
            return problem
    if getattr(func, "__module__", "").split(".")[0] in ("pythonfmu", "pythonfmu3"):
        if not isinstance(state, dict):
            return f"got a {type(state).__name__}, expected a state saved by this FMU"
        names = {v.name for v in getattr(instance, "vars", {}).values()}
        unknown = sorted(str(k) for k in state if k not in names and k != STATE_SEAL)
        if unknown:
            return (f"got the names {unknown[:5]}{' ...' if len(unknown) > 5 else ''}, expected only variables "
                    "of this FMU (a state saved by it)")
    return None


def _guard_codec(name: str, func):
    """The class-level state codecs: they never raise (there is no instance to keep alive).

    Bytes that are not a state of this FMU deserialize to ``{REFUSED_STATE: reason}``,
    which ``fmi2SetFMUstate`` / ``fmi3SetFMUState`` then refuse, naming the reason.
    """
    if name == "_fmu_state_from_bytes":
        @functools.wraps(func)
        def codec(state):
            try:
                value = func(state)
            except BaseException as err:  # noqa: B902
                return {REFUSED_STATE: f"fmi2DeSerializeFMUstate / fmi3DeserializeFMUState: got {len(state)} bytes "
                                       f"that are not an FMU state ({type(err).__name__}: {err}), expected the "
                                       "bytes of a state serialized by this FMU"}
            if not isinstance(value, dict):
                return {REFUSED_STATE: f"deserialized FMU state: got a JSON {type(value).__name__}, expected an "
                                       "object serialized by this FMU"}
            return value
    else:
        @functools.wraps(func)
        def codec(state):
            try:
                return func(state)
            except BaseException as err:  # noqa: B902
                return json.dumps({REFUSED_STATE: f"serializing the FMU state failed: {type(err).__name__}: "
                                                  f"{err}"}).encode("utf-8")
    codec._fmi_guarded = True
    return staticmethod(codec)


class HostSafety:
    """Mixin of every FMU facade: the guard of :mod:`fmi_guard` around each method the
    C++ layer calls, the FMI-aware log, and the per-instance house-keeping.

    Put it first among the bases (``class Slave(Fmi2HostSafety, Fmi2Slave)``). Every
    entry point, the subclass's own and the ones it inherits from pythonfmu, is wrapped
    once, when the first subclass is defined. Facades log with :meth:`_fmi_log`, raise
    :class:`FmuRefusal` (after logging why) to fail a call, and may override
    :meth:`_fmi_step_refused` to record a refused step (the controller's ``fault``).
    """

    #: FMI version of the facade (set by :class:`Fmi2HostSafety` / :class:`Fmi3HostSafety`).
    fmi_version = 0
    _entry_points = ()
    #: {'error' | 'warning' | 'info': the library's status value}, set by the facade.
    fmi_status = {}
    #: Why a fatal status was returned, once it was (then every later call is refused).
    _fmi_fatal = None
    #: Why the initialization was refused, once it was (then every ``do_step`` is refused).
    _fmi_init_refused = None

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is not None and not getattr(init, "_fmi_guarded", False):
            cls.__init__ = _guard_init(init)
        for name in cls._entry_points:
            attr = inspect.getattr_static(cls, name, None)
            if callable(attr) and not getattr(attr, "_fmi_guarded", False):
                setattr(cls, name, _guard(name, attr))
        for name in STATE_CODECS:
            attr = inspect.getattr_static(cls, name, None)
            func = attr.__func__ if isinstance(attr, staticmethod) else attr
            if callable(func) and not getattr(func, "_fmi_guarded", False):
                setattr(cls, name, _guard_codec(name, func))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._fmi_gate = _Fmi2LogGate(kwargs.get("logger"), str(kwargs.get("instance_name", ""))) \
            if self.fmi_version == 2 else None
        resources = kwargs.get("resources")
        if resources and "logger" in kwargs:  # instantiated by the C++ layer, not by a builder
            _house_keeping(resources)
            problem = guid_problem(resources)
            if problem is not None:
                raise FmuRefusal(problem)  # the instance becomes an unavailable one (_guard_init)
            self.__dict__["_fmi_build"] = build_identity(resources)

    # --- log ---

    def _fmi_open_log(self) -> None:
        if self._fmi_gate is not None:
            self._fmi_gate.open()

    def _fmi_log(self, level: str, text: str) -> None:
        """Log one message: 'error' and 'warning' always reach the host (FMI 2: whatever
        loggingOn says), 'info' only when the host asked for logging; FMI 2 text is
        %-escaped."""
        gate = self._fmi_gate
        if gate is not None:
            if level == "info":
                if not gate.host_logging():
                    return
            else:
                gate.open()
            self.log(fmi2_text(text), self.fmi_status[level])
        else:  # pythonfmu3 gates debug messages by loggingOn and passes the others
            self.log(text, self.fmi_status[level], debug=level == "info")

    # --- failures ---

    def _fmi_step_refused(self, err: BaseException) -> None:
        """Hook: a ``do_step`` raised ``err`` and was refused (the step is not taken)."""

    def _fmi_fail(self, name: str, err: BaseException):
        """Fail an FMI call with a fatal status, keeping the instance safe to call and free."""
        if not isinstance(err, FmuRefusal):
            self._fmi_log("error", f"{name}: {type(err).__name__}: {err}{_where(err)}")
        self._fmi_open_log()
        self.__dict__["_fmi_fatal"] = f"{name} failed ({type(err).__name__}: {err})"
        _pin_for_fatal(self)
        text = f"{name} failed: see the error logged before this message"
        raise FmuRefusal(fmi2_text(text) if self.fmi_version == 2 else text) from None

    def _fmi_refuse_dead(self, name: str):
        self._fmi_log("error", f"{name} refused: this instance returned a fatal status before ({self._fmi_fatal}); "
                               "only freeing it (or a reset) is possible")
        _pin_for_fatal(self)
        text = f"{name} refused after a fatal error"
        raise FmuRefusal(fmi2_text(text) if self.fmi_version == 2 else text)


class Fmi2HostSafety(HostSafety):
    """:class:`HostSafety` for pythonfmu (FMI 2) slaves."""

    fmi_version = 2
    _entry_points = FMI2_ENTRY_POINTS


class Fmi3HostSafety(HostSafety):
    """:class:`HostSafety` for pythonfmu3 (FMI 3) slaves."""

    fmi_version = 3
    _entry_points = FMI3_ENTRY_POINTS


# --- an FMU whose code cannot be imported in this host -----------------------------------

def _count_states(resources: str) -> int:
    """Number of continuous states in the model description beside ``resources/`` (FMI 3)."""
    try:
        with open(os.path.join(os.path.dirname(os.path.abspath(resources)), "modelDescription.xml"), "rb") as f:
            return f.read().count(b"<ContinuousStateDerivative")
    except OSError:
        return 0


def unavailable_slave(fmi_version: int, error: BaseException, requirements: str):
    """A slave class that instantiates but refuses initialization and every step, saying
    why the FMU's code could not be imported and what to install.

    Instantiation succeeds (libcosim crashes on a NULL instance) and writes the message to
    stderr at once; ``exit_initialization_mode`` logs it at error status (whatever
    ``loggingOn`` says) and every ``do_step`` is refused with it. Getters answer zeros (no
    model to ask), setters are ignored.

    Parameters
    ----------
    fmi_version : int
        2 (pythonfmu) or 3 (pythonfmu3).
    error : BaseException
        What the import raised.
    requirements : str
        What the FMU needs and the ``pip install`` line.
    """
    if fmi_version == 2:
        # the FMU's own FMI library: an FMI 2 FMU bundles pythonfmu, an FMI 3 one pythonfmu3, not both
        from pythonfmu import Fmi2Slave as base
        from pythonfmu.enums import Fmi2Status as status
        guard = Fmi2HostSafety
    else:
        from pythonfmu3 import Fmi3SlaveBase as base, Fmi3Status as status  # the FMI 3 FMU's own library
        guard = Fmi3HostSafety
    if isinstance(error, ImportError):
        missing = f"the Python module '{error.name}' is missing" if error.name else "an import failed"
        message = f"cannot run this FMU in this Python: {missing} ({type(error).__name__}: {error})"
        message += f"; {requirements}" if requirements else ""
    elif isinstance(error, FmuRefusal):
        message = f"this FMU cannot run: {error}"
    else:
        message = f"this FMU cannot run: its instantiation raised {type(error).__name__}: {error}{_where(error)}"

    def zeros(value):
        return lambda self, vrs: [value] * len(vrs)

    def ignore(self, *args):
        return None

    namespace = {
        "__doc__": "Refuses initialization: the FMU's code could not be imported (see the message).",
        "time": 0.0,  # pythonfmu3's ModelExchange metaclass insists on it
        "fmi_status": {"error": status.error, "warning": status.warning, "info": status.ok},
        "do_step": lambda self, current_time, step_size: False,
        "_get_fmu_state": lambda self: {},
        "_set_fmu_state": ignore,
    }

    def __init__(self, **kwargs):
        if "logger" not in kwargs:  # a builder instantiates it: let the build fail with the cause
            raise error
        base.__init__(self, **kwargs)
        self.__dict__["_fmi_gate"] = _Fmi2LogGate(kwargs.get("logger"), str(kwargs.get("instance_name", ""))) \
            if fmi_version == 2 else None
        if kwargs.get("resources"):
            _house_keeping(kwargs["resources"])
        self.__dict__["_n_states"] = _count_states(kwargs.get("resources") or "")
        sys.stderr.write(f"[{kwargs.get('instance_name', 'FMU')}] {message}\n")
        sys.stderr.flush()

    __init__._fmi_guarded = True

    def exit_initialization_mode(self):
        self._fmi_log("error", message)
        raise FmuRefusal(message)

    namespace.update(__init__=__init__, exit_initialization_mode=exit_initialization_mode)
    entry_points = FMI2_ENTRY_POINTS if fmi_version == 2 else FMI3_ENTRY_POINTS
    for name in entry_points:
        if name.startswith("get_") and name not in namespace:
            kind = name[4:]
            namespace[name] = zeros({"string": "", "boolean": False}.get(kind, 0.0 if "float" in kind or kind == "real"
                                                                          else 0))
        elif name.startswith("set_") and name not in namespace:
            namespace[name] = ignore
    if fmi_version == 3:
        namespace.update(
            get_continuous_states=lambda self: [0.0] * self._n_states,
            get_continuous_state_derivatives=lambda self: [0.0] * self._n_states,
            get_nominals_of_continuous_states=lambda self, size=0: [1.0] * self._n_states,
            get_number_of_continuous_states=lambda self: self._n_states,
            get_number_of_event_indicators=lambda self: 0,
            get_event_indicators=lambda self: [],
            set_continuous_states=ignore, set_time=ignore,
            update_discrete_states=ignore)
    return type("UnavailableSlave", (guard, base), namespace)
