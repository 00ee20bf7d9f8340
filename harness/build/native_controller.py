"""Build a native (C) controller FMU from a system description: no Python at run time.

:func:`build_native_controller` builds the Python controller FMU's model description
(:func:`rise_cbf.harness.build.controller.build_controller_fmu`, into a temporary folder, only to read
its variable list), traces the description into C (:mod:`rise_cbf.native_controller.generate`,
CasADi at build time), compiles the generated and the hand-written C with the FMI glue of
its version (:mod:`rise_cbf.harness.build.native_toolchain`: the system's gcc, the FMI headers shipped
in fmpy) and zips
``<out_dir>/<name>Controller_native.fmu`` (FMI 3: ``..._native_fmi3.fmu``): ``modelDescription.xml`` (the Python FMU's
variables, parameters and outputs with the same value references, a new GUID,
``needsExecutionTool="false"``, no runtime requirements), ``binaries/linux64/<id>.so``
(FMI 3: ``binaries/x86_64-linux``)
and ``sources/`` (the C, for rebuilding elsewhere). The model identifier is the Python
FMU's, so hosts that address the FMU by it need no change.
"""
from __future__ import annotations

import tempfile
import uuid
import zipfile
from pathlib import Path

from rise_cbf.harness.build.cache import cached_build
# the toolchain's names that the harness reaches through this module too
from rise_cbf.harness.build.native_toolchain import (COMPILER_HINT, NativeBuildError, c_compiler, compile_and_pack, copy_glue,
                                            cross_platforms, fmi_headers, platform_folder, with_platforms)
from rise_cbf.harness.build.controller import build_controller_fmu
from rise_cbf.native_controller.generate import native_model_description, read_variables, sample_step_of, write_sources
from rise_cbf.rise_cbf_filter.system import load_description
import xml.etree.ElementTree as ET


def python_model_description(description: Path, fmi_version: int = 2) -> str:
    """The model description of the Python controller FMU of ``description`` (built in a temp folder)."""

    with tempfile.TemporaryDirectory(prefix="rise_cbf_native_md_") as tmp:
        path = build_controller_fmu(Path(description), Path(tmp), validate=False, fmi_version=fmi_version)
        with zipfile.ZipFile(path) as z:
            return z.read("modelDescription.xml").decode("utf-8")


@cached_build(toolchain=c_compiler)
def build_native_controller(description: Path, out_dir: Path, fmi_version: int = 2, platforms=None) -> Path:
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
    platforms : str or sequence of str, optional
        The platforms to carry a binary for (``"linux64,win64,aarch64-linux"``, names of
        :data:`rise_cbf.harness.build.native_platforms.PLATFORMS`; FMI 2 leaves out ``aarch64-linux``, which
        has no FMI 2 name); default: the host's alone. The others are compiled by their cross
        compilers from the FMU's ``sources/`` (:func:`rise_cbf.harness.build.native_toolchain.with_platforms`).

    Raises
    ------
    NativeBuildError
        No compiler, a compile error (with gcc's output), another platform, an unknown platform
        or a missing cross compiler (naming its package).
    rise_cbf.native_controller.generate.TraceError
        A callback of the description that CasADi cannot trace (naming it and the construct).
    """
    if fmi_version not in (2, 3):
        raise NativeBuildError(f"fmi_version: got {fmi_version!r}, expected 2 or 3")

    description = Path(description).resolve()
    cross = cross_platforms(platforms, fmi_version)
    if cross is not None:  # the host's build (cached), then the other binaries from its sources/
        return with_platforms(build_native_controller(description, out_dir, fmi_version), cross)
    platform_folder(fmi_version)  # another platform, no compiler, no headers: NativeBuildError before tracing
    c_compiler()
    fmi_headers()
    system = load_description(description)
    xml_python = python_model_description(description, fmi_version)
    variables = read_variables(xml_python)

    identifier = ET.fromstring(xml_python).find("CoSimulation").get("modelIdentifier")
    guid = "{" + str(uuid.uuid4()) + "}"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rise_cbf_native_") as tmp:
        root = Path(tmp) / "fmu"
        src = root / "sources"
        write_sources(system, variables, src, sample_step_of(xml_python))
        copy_glue(src, fmi_version)
        path = compile_and_pack(root, identifier, guid, native_model_description(xml_python, guid),
                                out_dir / f"{identifier}_native{'' if fmi_version == 2 else '_fmi3'}.fmu", fmi_version)
    return path


__all__ = ["build_native_controller", "NativeBuildError", "python_model_description", "c_compiler", "COMPILER_HINT"]
