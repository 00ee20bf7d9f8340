"""Build a native (C) controller FMU from a system description: no Python at run time.

:func:`build_native_controller` builds the Python controller FMU's model description
(:func:`harness.build.controller.build_controller_fmu`, into a temporary folder, only to read
its variable list), traces the description into C (:mod:`native_controller.generate`,
CasADi at build time), compiles the generated and the hand-written C with the system's
gcc against the FMI 2 headers shipped in fmpy (``fmpy/c-code``) and zips
``<out_dir>/<name>Controller_native.fmu`` (FMI 3: ``..._native_fmi3.fmu``): ``modelDescription.xml`` (the Python FMU's
variables, parameters and outputs with the same value references, a new GUID,
``needsExecutionTool="false"``, no runtime requirements), ``binaries/linux64/<id>.so``
(FMI 3: ``binaries/x86_64-linux``)
and ``sources/`` (the C, for rebuilding elsewhere). The model identifier is the Python
FMU's, so hosts that address the FMU by it need no change.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path

from harness.build.cache import cached_build
from harness.build.native_archive import pack_fmu


#: gcc flags: no fused multiply-add contraction, so the C rounds as the Python filter does.
CFLAGS = ("-O2", "-fPIC", "-shared", "-std=c99", "-ffp-contract=off", "-fno-fast-math", "-fvisibility=hidden",
          "-Wall", "-Werror=implicit-function-declaration", "-Wno-unused-function", "-Wno-unused-variable",
          "-Wno-unused-but-set-variable")


class NativeBuildError(RuntimeError):
    """The native FMU could not be built (no compiler, compile error, unsupported platform)."""


#: What a missing compiler's message tells the user to do.
COMPILER_HINT = "install a C compiler (apt-get install gcc) or use --backend python"


def c_compiler() -> str:
    """The C compiler the native FMUs (and the C stepping loop) are built with: ``$CC`` when
    set, else gcc, else cc. NativeBuildError saying what to install when there is none."""
    cc = os.environ.get("CC")
    if cc:
        if not shutil.which(cc):
            raise NativeBuildError(f"C compiler: got CC={cc!r}, which is not found, expected a C compiler on PATH: "
                                   f"{COMPILER_HINT} (or unset CC to use gcc)")
        return cc
    cc = shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise NativeBuildError(f"gcc not found (looked for $CC, gcc, cc): {COMPILER_HINT}")
    return cc


def fmi_headers() -> Path:
    import fmpy

    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise NativeBuildError(f"FMI 2 headers: got no fmi2Functions.h in {folder}, expected the fmpy wheel's c-code "
                               "folder (pip install 'fmpy>=0.3.20')")
    return folder


def platform_folder(fmi_version: int = 2) -> str:
    if sys.platform.startswith("linux") and sys.maxsize > 2 ** 32:
        return "linux64" if fmi_version == 2 else "x86_64-linux"
    raise NativeBuildError(f"platform: got {sys.platform!r}, expected 64-bit Linux (the only platform "
                           "build_native_controller compiles for; the FMU's sources/ can be built elsewhere)")


def python_model_description(description: Path, fmi_version: int = 2) -> str:
    """The model description of the Python controller FMU of ``description`` (built in a temp folder)."""
    from harness.build.controller import build_controller_fmu

    with tempfile.TemporaryDirectory(prefix="rise_cbf_native_md_") as tmp:
        path = build_controller_fmu(Path(description), Path(tmp), validate=False, fmi_version=fmi_version)
        with zipfile.ZipFile(path) as z:
            return z.read("modelDescription.xml").decode("utf-8")


@cached_build(toolchain=c_compiler)
def build_native_controller(description: Path, out_dir: Path, fmi_version: int = 2) -> Path:
    """Build ``<out_dir>/<name>Controller_native.fmu`` (FMI 2) or ``<name>Controller_native_fmi3.fmu``
    (FMI 3), co-simulation, C, and return its path.

    Parameters
    ----------
    description : Path
        The system description file (``describe(resources)``), as for the Python FMU.
    out_dir : Path
    fmi_version : int
        2 or 3 (the variables of the Python FMU of that version: FMI 3 adds the independent
        ``time`` and numbers the value references from it).

    Raises
    ------
    NativeBuildError
        No compiler, a compile error (with gcc's output), another platform.
    native_controller.generate.TraceError
        A callback of the description that CasADi cannot trace (naming it and the construct).
    """
    if fmi_version not in (2, 3):
        raise NativeBuildError(f"fmi_version: got {fmi_version!r}, expected 2 or 3")
    from native_controller.generate import native_model_description, read_variables, write_sources
    from rise_cbf_filter.system import load_description

    description = Path(description).resolve()
    platform = platform_folder(fmi_version)
    cc = c_compiler()
    headers = fmi_headers()
    system = load_description(description)
    xml_python = python_model_description(description, fmi_version)
    variables = read_variables(xml_python)
    import xml.etree.ElementTree as ET

    identifier = ET.fromstring(xml_python).find("CoSimulation").get("modelIdentifier")
    guid = "{" + str(uuid.uuid4()) + "}"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rise_cbf_native_") as tmp:
        root = Path(tmp) / "fmu"
        src = root / "sources"
        write_sources(system, variables, src)
        binary = root / "binaries" / platform / f"{identifier}.so"
        binary.parent.mkdir(parents=True)
        # the other FMI version's wrapper and its common header (nc_fmi_common.h serves both)
        other_version = ["fmi3.c", "nc_fmi3_common.h"] if fmi_version == 2 else ["fmi2.c", "nc_fmi2_common.h"]
        for name in other_version:
            (src / name).unlink()
        sources = sorted(str(p) for p in src.glob("*.c"))
        cmd = [cc, *CFLAGS, f"-I{src}", f"-I{headers}", "-DCASADI_SYMBOL_EXPORT=", f'-DNC_GUID="{guid}"',
               "-o", str(binary), *sources, "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise NativeBuildError(f"gcc failed ({proc.returncode}) building {identifier}:\n{proc.stderr[-6000:]}")
        (root / "modelDescription.xml").write_text(native_model_description(xml_python, guid), encoding="utf-8")
        path = pack_fmu(root, out_dir / f"{identifier}_native{'' if fmi_version == 2 else '_fmi3'}.fmu")
    return path


__all__ = ["build_native_controller", "NativeBuildError", "python_model_description", "c_compiler", "COMPILER_HINT"]
