"""Which exceptions are the user's mistake or a failed run (one line and an exit code),
and which are bugs (they keep their traceback)."""
from __future__ import annotations

import sys
import traceback

#: The project's exceptions that report a user's mistake or a failed run, not a bug:
#: (module, class, exit code); 2 for bad input (as argparse), 1 for a run that failed.
#: Looked up in ``sys.modules`` only: a class whose module was never imported was not raised.
USER_ERRORS = (
    ("rise_cbf.rise_cbf_filter.system", "DescriptionError", 2),
    ("rise_cbf.rise_cbf_filter.config", "ConfigError", 2),
    ("rise_cbf.fmi_units", "UnitError", 2),
    ("rise_cbf.casadi_trace", "TraceError", 2),
    ("rise_cbf.harness.build.native_toolchain", "NativeBuildError", 2),
    ("rise_cbf.harness.runs.loop_settings", "SettingError", 2),
    ("rise_cbf.harness.runs.plant_binding", "CouplingError", 2),
    ("rise_cbf.harness.ssp.reader", "SspError", 2),
    ("rise_cbf.harness.fmi.archive", "UnsafeArchiveError", 2),
    ("rise_cbf.harness.sweep.spec", "SpecError", 2),
    ("rise_cbf.harness.sweep.security", "SchedulerSecurityError", 2),
    ("rise_cbf.harness.cross_check.references", "CrossCheckError", 2),
    ("rise_cbf.harness.fmi.errors", "FmuCallError", 1),
    ("rise_cbf.harness.fmi.parameters", "ParameterMismatch", 1),
    ("rise_cbf.harness.engines.libcosim_engine", "LibcosimError", 1),
    ("rise_cbf.harness.engines.ecos_engine", "EcosError", 1),
    ("rise_cbf.harness.sweep.run", "ClusterError", 1),
)

#: Module names ``rise_cbf.rise_cbf_filter.system.load_description`` gives the description files it imports.
DESCRIPTION_MODULE_PREFIX = "rise_cbf_description_"


def description_failure(err: BaseException) -> str | None:
    """What went wrong, when ``err`` was raised by the code of a system description file
    (``describe()`` or the module's top level; any exception type: that is the user's
    code, not ours), or the file does not compile; None otherwise."""
    frames = list(traceback.walk_tb(err.__traceback__))
    inside = [(frame, line) for frame, line in frames
              if str(frame.f_globals.get("__name__", "")).startswith(DESCRIPTION_MODULE_PREFIX)]
    if inside:
        frame, line = inside[-1]  # the innermost line of the description
        text = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
        return (f"the system description {frame.f_code.co_filename} failed: {text} (line {line}, in "
                f"{frame.f_code.co_name})")
    if isinstance(err, SyntaxError) and any(frame.f_code.co_name == "load_description" for frame, _ in frames):
        return f"the system description {err.filename} does not compile: {err.msg} (line {err.lineno})"
    return None


def user_error(err: Exception) -> tuple[str, int] | None:
    """(message, exit code) of an exception that is the user's mistake or a failed run; None
    for anything else, which is a bug and keeps its traceback."""
    found = description_failure(err)
    if found is not None:
        return found, 2
    for module, name, code in USER_ERRORS:
        cls = getattr(sys.modules.get(module), name, None)
        if isinstance(cls, type) and isinstance(err, cls):
            return str(err), code
    if isinstance(err, OSError) and err.filename is not None:  # a file the run could not read or write
        names = f"{err.filename}" + (f" -> {err.filename2}" if err.filename2 is not None else "")
        return f"{names}: {err.strerror or err}", 1
    return None
