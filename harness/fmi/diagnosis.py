"""Why a Python-backed FMU failed to instantiate: the full traceback of its import.

pythonfmu and pythonfmu3 FMUs import their slave module from ``resources/`` inside the
host's interpreter; when that import raises (a dependency missing, a syntax error) the
FMU logs only the exception's repr (``[ctor] findClass ModuleNotFoundError(...)``) and
fmpy says "Failed to instantiate model". :func:`import_traceback` repeats the import in a
child interpreter with the same ``sys.path`` order (the FMU's ``resources/`` first) and
returns the traceback it prints, so the harness can show the file, the line and the
missing module. Nothing is imported into the harness's own process.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Optional

#: pythonfmu (FMI 2) and pythonfmu3 write the slave module's name in this file.
SLAVE_MODULE_FILE = "slavemodule.txt"

_PROBE = (
    "import sys, importlib, traceback\n"
    "sys.path.insert(0, sys.argv[1])\n"
    "try:\n"
    "    importlib.import_module(sys.argv[2])\n"
    "except BaseException:\n"
    "    traceback.print_exc()\n"
    "    sys.exit(1)\n"
)


def slave_module(unzipdir: Path) -> Optional[str]:
    """The slave module named by a pythonfmu FMU's resources, or None for other FMUs."""
    marker = Path(unzipdir) / "resources" / SLAVE_MODULE_FILE
    if not marker.is_file():
        return None
    name = marker.read_text().strip()
    return name or None


def import_traceback(unzipdir: Path, timeout: float = 60.0) -> str:
    """The traceback of importing the FMU's slave module, or '' when it imports cleanly
    (or the FMU is not Python-backed)."""
    name = slave_module(unzipdir)
    if name is None:
        return ""
    resources = str(Path(unzipdir) / "resources")
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE, resources, name], capture_output=True, text=True,
                              timeout=timeout)
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"(could not re-run the FMU's import to show its traceback: {err})"
    return done.stderr.strip() if done.returncode != 0 else ""


#: The build manifest our builders put into ``resources/`` (:mod:`rise_cbf.harness.build.bundle`).
MANIFEST_FILE = "fmu_manifest.json"


def guid_mismatch(unzipdir: Path, guid: str) -> Optional[str]:
    """A message when the GUID (FMI 3: instantiation token) of the model description
    differs from the one the FMU's code was built with, else None (also for FMUs
    without a build manifest).

    pythonfmu and pythonfmu3 never hand the GUID a host passes to the FMU's code, so
    the FMU cannot check it; the harness checks, before instantiating, that the model
    description it read (whose GUID it passes) belongs to the code in ``resources/``.
    """
    try:
        manifest = json.loads((Path(unzipdir) / "resources" / MANIFEST_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    expected = manifest.get("guid") if isinstance(manifest, dict) else None
    if expected and guid != expected:
        return (f"model description GUID: got {guid!r}, expected {expected!r} (the GUID its resources/ were built "
                "with): the model description and the code come from different builds")
    return None
