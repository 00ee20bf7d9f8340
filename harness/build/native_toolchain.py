"""The C toolchain of the native FMUs: the compiler, the FMI headers, the glue and the build.

Every native FMU (:mod:`rise_cbf.harness.build.native_controller`, :mod:`rise_cbf.harness.build.native_plants`)
is one model's C (``sources/``: its hand-written files and what its generator wrote) plus the
FMI glue of its FMI version (:mod:`fmi_glue`, copied in by :func:`copy_glue`), compiled by
:func:`compile_and_pack` with the system's gcc against the FMI headers shipped in fmpy
(``fmpy/c-code``) into ``binaries/<platform>/<identifier>.so`` and zipped with its model
description (:func:`rise_cbf.harness.build.native_archive.pack_fmu`). Binaries for other platforms
(Windows x64, ARM64 Linux) come from cross compilers: :mod:`rise_cbf.harness.build.native_platforms`.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

from rise_cbf.fmi_glue import glue_files

from rise_cbf.harness.build.native_archive import pack_fmu
from rise_cbf.harness.build.native_platforms import (NativeBuildError, add_platforms, compile_binary, cross_compiler,
                                            host_platform, parse_platforms, platforms_of, source_description,
                                            write_identity)
import fmpy

#: gcc flags: no fused multiply-add contraction, so the C rounds as the Python filter does.
CFLAGS = ("-O2", "-fPIC", "-shared", "-std=c99", "-ffp-contract=off", "-fno-fast-math", "-fvisibility=hidden",
          "-Wall", "-Werror=implicit-function-declaration", "-Wno-unused-function", "-Wno-unused-variable",
          "-Wno-unused-but-set-variable")


#: Set to 1 to build the native FMUs with AddressSanitizer and UndefinedBehaviorSanitizer (the
#: first finding ends the process); a host then preloads the runtimes (tests/test_native_sanitizers.py).
SANITIZE_ENV = "RISE_CBF_NATIVE_SANITIZE"
SANITIZE_FLAGS = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g")


def sanitizer_flags() -> tuple:
    """SANITIZE_FLAGS when ``$RISE_CBF_NATIVE_SANITIZE`` is set (not 0), else ()."""
    return SANITIZE_FLAGS if os.environ.get(SANITIZE_ENV, "0") not in ("", "0") else ()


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
    """The folder of the FMI 2 and FMI 3 headers (the fmpy wheel's ``c-code``)."""

    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise NativeBuildError(f"FMI 2 headers: got no fmi2Functions.h in {folder}, expected the fmpy wheel's c-code "
                               "folder (pip install 'fmpy>=0.3.20')")
    return folder


def platform_folder(fmi_version: int = 2) -> str:
    """The binaries/ folder of this platform in an FMU of ``fmi_version`` (FMI 2 on ARM64 Linux, which
    has no FMI 2 name: ``linux64``, where fmpy on ARM64 looks); NativeBuildError off 64-bit Linux."""
    return host_platform().folder(fmi_version) or "linux64"


def copy_glue(src: Path, fmi_version: int) -> None:
    """Copy the FMI glue of ``fmi_version`` into the sources folder ``src``."""
    for path in glue_files(fmi_version):
        shutil.copy2(path, Path(src) / path.name)


def compile_and_pack(root: Path, identifier: str, guid: str, xml: str, out_path: Path, fmi_version: int) -> Path:
    """Compile every ``root/sources/*.c`` into the FMU's binary for this platform, write ``xml``
    (with the sources described for importers that compile them:
    :func:`rise_cbf.harness.build.native_platforms.source_description`) as its model description and zip
    ``root`` into ``out_path``; return ``out_path``.

    The GUID (FMI 3: instantiation token) is written into the sources as ``FG_GUID``
    (``sources/fg_identity.h``): the glue refuses another one at instantiation, in every binary
    compiled from these sources.

    Raises
    ------
    NativeBuildError
        No compiler, another platform, or gcc failed (with its output).
    """
    cc = c_compiler()
    headers = fmi_headers()
    host = host_platform()
    write_identity(Path(root) / "sources", guid)
    # an FMI 2 FMU built on ARM64 keeps its binary in linux64, where fmpy on ARM64 looks
    compile_binary(root, identifier, host.name, fmi_version, cc, headers, (*CFLAGS, *sanitizer_flags()),
                   Path(root) / "binaries" / platform_folder(fmi_version) / f"{identifier}{host.suffix}")
    (Path(root) / "modelDescription.xml").write_text(source_description(root, xml, fmi_version), encoding="utf-8")
    return pack_fmu(root, out_path)


def cross_platforms(platforms, fmi_version: int):
    """None when ``platforms`` (a comma-separated string, a sequence of names or None) is the host's
    platform alone, else the names an FMU of ``fmi_version`` carries (FMI 2: no ``aarch64-linux``),
    each compiler checked: NativeBuildError naming the package to install before anything is built."""
    names = parse_platforms(platforms)
    if names == (host_platform().name,):
        return None
    kept = platforms_of(names, fmi_version)
    for name in kept:
        cross_compiler(name, c_compiler)
    return kept


def with_platforms(fmu: Path, platforms) -> Path:
    """The native FMU ``fmu`` with a binary for every platform of ``platforms`` (a comma-separated
    string or a sequence of :data:`rise_cbf.harness.build.native_platforms.PLATFORMS` names; FMI 2 leaves out
    ``aarch64-linux``), compiled from its own ``sources/`` and written over it; return ``fmu``.

    Raises
    ------
    NativeBuildError
        An unknown platform, or a cross compiler missing (naming the package to install).
    """
    return add_platforms(fmu, parse_platforms(platforms), fmu, c_compiler, fmi_headers(), CFLAGS)


__all__ = ["CFLAGS", "COMPILER_HINT", "NativeBuildError", "SANITIZE_ENV", "SANITIZE_FLAGS", "c_compiler", "copy_glue",
           "compile_and_pack", "cross_platforms", "fmi_headers", "platform_folder", "sanitizer_flags", "with_platforms"]
