"""The platforms a native FMU carries a binary for, their cross compilers, and the FMU's sources
as a source FMU (issue 22).

A native FMU's ``sources/`` holds all the C its binaries are compiled from (the model, what its
generator wrote, the FMI glue and ``fg_identity.h``, the build's GUID / instantiation token):
:func:`compile_binary` compiles it for one platform of :data:`PLATFORMS` with that platform's
compiler (the host's: :func:`rise_cbf.harness.build.native_toolchain.c_compiler`; another one's: its cross
compiler, found on ``PATH``, or :class:`NativeBuildError` naming the Debian package to install),
statically linked against the compiler's runtime (``-static-libgcc``: no ``libgcc_s`` and no
MinGW DLL) and exporting the FMI functions only (``-fvisibility=hidden``; on Windows only the
``__declspec(dllexport)`` FMI functions are exported). Every binary of one FMU is compiled from
the same ``sources/``, so each carries the model description's GUID.

:func:`add_platforms` adds binaries to a built FMU from its own ``sources/`` (the tracing is done
once, for the host's binary); :func:`source_description` writes what an importer needs to compile
the sources itself: FMI 2's ``<SourceFiles>`` in the model description, FMI 3's
``sources/buildDescription.xml`` (``fmpy.build.build_platform_binary`` reads either).

FMI 2 has no platform name for ARM64 Linux: an ``aarch64-linux`` binary goes into the FMI 3 FMU
only (:func:`platforms_of`).
"""
from __future__ import annotations

import os
import platform as _host
import shutil
import subprocess
import sys
import tempfile
import zipfile
from concurrent.futures import ThreadPoolExecutor
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

from rise_cbf.harness.build.native_archive import pack_fmu


class NativeBuildError(RuntimeError):
    """The native FMU could not be built (no compiler, compile error, unsupported platform)."""


@dataclass(frozen=True)
class Platform:
    """One target of the native builds."""
    name: str                    # the --platforms name
    fmi2: Optional[str]          # the binaries/ folder in an FMI 2 FMU (None: FMI 2 has no name for it)
    fmi3: str                    # ... in an FMI 3 FMU
    compilers: tuple             # the cross compilers looked for on PATH, in order (host: $CC, gcc, cc)
    packages: str                # the Debian packages that install the cross compiler
    suffix: str                  # the binary's file name ending
    flags: tuple = ()            # flags beyond the common ones

    def folder(self, fmi_version: int) -> Optional[str]:
        """The binaries/ folder of this platform in an FMU of ``fmi_version``."""
        return self.fmi2 if fmi_version == 2 else self.fmi3


#: Every platform the native builders compile for.
PLATFORMS = {
    "linux64": Platform("linux64", "linux64", "x86_64-linux", ("x86_64-linux-gnu-gcc",), "gcc", ".so"),
    "win64": Platform("win64", "win64", "x86_64-windows", ("x86_64-w64-mingw32-gcc-posix", "x86_64-w64-mingw32-gcc"),
                      "gcc-mingw-w64-x86-64-posix", ".dll"),
    "aarch64-linux": Platform("aarch64-linux", None, "aarch64-linux", ("aarch64-linux-gnu-gcc",),
                              "gcc-aarch64-linux-gnu libc6-dev-arm64-cross", ".so"),
}

#: Flags every binary is linked with, beside the toolchain's compiler flags
#: (:data:`rise_cbf.harness.build.native_toolchain.CFLAGS`: -ffp-contract=off matters here, ARM64 has FMA):
#: the compiler's runtime linked in, no CasADi function exported.
LINK_FLAGS = ("-static-libgcc", "-DCASADI_SYMBOL_EXPORT=")

#: The header in sources/ that carries the build's identity (fmi2_glue.c / fmi3_glue.c include it).
IDENTITY_HEADER = "fg_identity.h"


def host_platform() -> Platform:
    """The platform this Python runs on, or NativeBuildError (the builders compile for 64-bit Linux hosts)."""
    machine = _host.machine().lower()
    if sys.platform.startswith("linux") and sys.maxsize > 2 ** 32:
        if machine in ("x86_64", "amd64"):
            return PLATFORMS["linux64"]
        if machine in ("aarch64", "arm64"):
            return PLATFORMS["aarch64-linux"]
    raise NativeBuildError(f"platform: got {sys.platform!r} on {machine!r}, expected 64-bit Linux on x86-64 or "
                           "ARM64 (the only hosts the native builders compile on; the FMU's sources/ can be built "
                           "elsewhere)")


def parse_platforms(text) -> tuple:
    """``"linux64,win64"`` (or a sequence of names; None: the host's alone) as a tuple of
    platform names, in :data:`PLATFORMS`' order, each once; NativeBuildError for an unknown one."""
    if text is None:
        return (host_platform().name,)
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text)]
    unknown = [n for n in names if n not in PLATFORMS]
    if unknown or not names or not all(names):
        raise NativeBuildError(f"platforms: got {text!r}, expected a comma-separated list of {', '.join(PLATFORMS)}")
    return tuple(n for n in PLATFORMS if n in names)


def platforms_of(names: Sequence[str], fmi_version: int) -> tuple:
    """The platforms of ``names`` that an FMU of ``fmi_version`` has a folder for (FMI 2: no ARM64);
    NativeBuildError when none is left."""
    kept = tuple(n for n in names if PLATFORMS[n].folder(fmi_version))
    if not kept:
        raise NativeBuildError(f"platforms: got {', '.join(names)} for FMI {fmi_version}, which has no platform "
                               "folder for them (FMI 2 has no name for ARM64 Linux: the FMI 3 FMU carries it)")
    return kept


def cross_compiler(name: str, host_compiler) -> str:
    """The compiler of platform ``name``: ``host_compiler()`` on the host's own platform, else the
    first of its cross compilers on PATH, else NativeBuildError naming the packages to install."""
    if name == host_platform().name:
        return host_compiler()
    p = PLATFORMS[name]
    for cc in p.compilers:
        found = shutil.which(cc)
        if found:
            return found
    raise NativeBuildError(f"platform {name}: no cross compiler (looked for {', '.join(p.compilers)} on PATH): "
                           f"install it with apt-get install {p.packages}")


def binary_path(root: Path, identifier: str, name: str, fmi_version: int) -> Path:
    """Where the binary of platform ``name`` goes in the FMU folder ``root``."""
    p = PLATFORMS[name]
    return Path(root) / "binaries" / p.folder(fmi_version) / f"{identifier}{p.suffix}"


def write_identity(src: Path, guid: str) -> None:
    """``sources/fg_identity.h``: the GUID (FMI 3: instantiation token) the glue checks."""
    if any(ch in guid for ch in '"\\\n'):
        raise NativeBuildError(f"GUID: got {guid!r}, expected no quote, backslash or newline")
    (Path(src) / IDENTITY_HEADER).write_text(
        "/* Generated by rise_cbf.harness.build.native_platforms: this build's GUID (FMI 3: instantiation token). */\n"
        f'#define FG_GUID "{guid}"\n', encoding="utf-8")


def compile_binary(root: Path, identifier: str, name: str, fmi_version: int, cc: str, headers: Path,
                   cflags: Sequence[str], binary: Optional[Path] = None) -> Path:
    """Compile every ``root/sources/*.c`` with ``cc`` and ``cflags`` into the binary of platform ``name``
    (at ``binary``, default its place in the FMU folder ``root``); return its path."""
    binary = Path(binary) if binary is not None else binary_path(root, identifier, name, fmi_version)
    binary.parent.mkdir(parents=True, exist_ok=True)
    src = Path(root) / "sources"
    sources = sorted(str(p) for p in src.glob("*.c"))
    cmd = [cc, *cflags, *LINK_FLAGS, *PLATFORMS[name].flags, f"-I{src}", f"-I{headers}", "-o", str(binary), *sources,
           "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"{Path(cc).name} failed ({proc.returncode}) building {identifier} for {name}:\n"
                               f"{proc.stderr[-6000:]}")
    return binary


def source_description(root: Path, xml: str, fmi_version: int) -> str:
    """Describe ``root/sources`` for importers that compile it; return the model description.

    FMI 2: ``<SourceFiles>`` (every ``.c``) as the first child of ``<CoSimulation>`` in ``xml``;
    FMI 3: ``sources/buildDescription.xml`` (C99, every ``.c``, ``CASADI_SYMBOL_EXPORT`` empty so
    that only the FMI functions are exported), ``xml`` unchanged.
    """
    src = Path(root) / "sources"
    files = sorted(p.name for p in src.glob("*.c"))
    model = ET.fromstring(xml)
    cs = model.find("CoSimulation")
    identifier = cs.get("modelIdentifier")
    if fmi_version == 2:
        for old in cs.findall("SourceFiles"):
            cs.remove(old)
        listing = ET.Element("SourceFiles")
        for name in files:
            ET.SubElement(listing, "File", name=name)
        cs.insert(0, listing)
        ET.indent(model, "\t")
        return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(model, encoding="unicode") + "\n"
    build = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ET.SubElement(build, "BuildConfiguration", modelIdentifier=identifier)
    fileset = ET.SubElement(config, "SourceFileSet", language="C99",
                            compilerOptions="-ffp-contract=off -fno-fast-math")
    for name in files:
        ET.SubElement(fileset, "SourceFile", name=name)
    ET.SubElement(fileset, "PreprocessorDefinition", name="CASADI_SYMBOL_EXPORT", value="")
    ET.indent(build, "\t")
    (src / "buildDescription.xml").write_text('<?xml version="1.0" encoding="UTF-8"?>\n'
                                              + ET.tostring(build, encoding="unicode") + "\n", encoding="utf-8")
    return xml


def fmu_facts(path: Path) -> tuple:
    """(FMI version, model identifier, GUID / instantiation token) of a native FMU."""
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    fmi = 3 if root.get("fmiVersion", "").startswith("3") else 2
    return fmi, root.find("CoSimulation").get("modelIdentifier"), root.get("instantiationToken" if fmi == 3 else
                                                                           "guid")


def add_platforms(fmu: Path, names: Sequence[str], out_path: Path, host_compiler, headers: Path,
                  cflags: Sequence[str]) -> Path:
    """Copy the native FMU ``fmu`` to ``out_path`` with a binary for every platform of ``names``
    that it lacks, each compiled from the FMU's own ``sources/``; return ``out_path``."""
    fmi, identifier, guid = fmu_facts(fmu)
    wanted = platforms_of(names, fmi)
    compilers = {n: cross_compiler(n, host_compiler) for n in wanted}  # every missing one before compiling any
    with tempfile.TemporaryDirectory(prefix="rise_cbf_platforms_") as tmp:
        root = Path(tmp) / "fmu"
        with zipfile.ZipFile(fmu) as z:
            z.extractall(root)
        if not (root / "sources" / IDENTITY_HEADER).is_file():
            raise NativeBuildError(f"{fmu}: got no sources/{IDENTITY_HEADER}, expected a native FMU of this version "
                                   "(rebuild it)")
        missing = [n for n in wanted if not binary_path(root, identifier, n, fmi).is_file()]
        with ThreadPoolExecutor(max_workers=max(1, len(missing))) as pool:  # each compiler in its own process
            for done in [pool.submit(compile_binary, root, identifier, n, fmi, compilers[n], headers, cflags)
                         for n in missing]:
                done.result()
        out_path = Path(out_path)
        if out_path.resolve() == Path(fmu).resolve():
            os.replace(pack_fmu(root, out_path.with_name(out_path.name + ".new")), out_path)
            return out_path
        return pack_fmu(root, out_path)


__all__ = ["IDENTITY_HEADER", "LINK_FLAGS", "NativeBuildError", "PLATFORMS", "Platform", "add_platforms",
           "binary_path", "compile_binary", "cross_compiler", "fmu_facts", "host_platform", "parse_platforms",
           "platforms_of", "source_description", "write_identity"]
