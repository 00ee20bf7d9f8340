"""Run native FMUs' binaries of every platform through our own C host (issue 22).

``fmi_host.c`` (beside this module) is a small FMI 2 / FMI 3 co-simulation host in C. This module
compiles it for a platform of :data:`rise_cbf.harness.build.native_platforms.PLATFORMS` with that
platform's compiler (:func:`build_host`), writes its jobs (:class:`HostJob`: components from FMU
files, parameters, couplings, a recorded input trace, the variables to record) and runs it on this
machine (:func:`run_jobs`): natively on Linux x86-64, the Windows binary under wine
(``/usr/lib/wine/wine64``, headless, ``WINEDEBUG=-all``, a ``WINEPREFIX`` of the caller's or
:func:`default_wine_prefix`), the ARM64 binary under qemu (``qemu-aarch64-static -L
/usr/aarch64-linux-gnu``). All the jobs of one call run in one process: wine starts once.
Values cross in and out as the 16 hex digits of their IEEE 754 bits, so nothing is rounded
on the way.

:func:`platform_binary` finds a platform's binary in an FMU, or compiles it from the FMU's
``sources/`` (the source FMU's way to a platform it carries no binary for, such as ARM64 for
an FMI 2 FMU).
"""
from __future__ import annotations

import hashlib
import os
import shutil
import struct
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
from fmpy import read_model_description

from rise_cbf.harness.build.native_platforms import (PLATFORMS, NativeBuildError, binary_path, compile_binary, cross_compiler,
                                            fmu_facts, host_platform)
from rise_cbf.harness.build.native_toolchain import CFLAGS, c_compiler, fmi_headers

#: The host's C, shipped beside this module (package data).
HOST_SOURCE = Path(__file__).resolve().parent / "fmi_host.c"

#: How a program of each platform runs here: the programs looked for (the first found), the
#: arguments before the program, the Debian package that installs it. None: natively.
RUNNERS = {
    "linux64": None,
    "win64": (("/usr/lib/wine/wine64", "wine64", "wine"), (), "wine64"),
    "aarch64-linux": (("qemu-aarch64-static", "qemu-aarch64"), ("-L", "/usr/aarch64-linux-gnu"), "qemu-user-static"),
}


def default_wine_prefix() -> Path:
    """The wine prefix used when the caller gives none (made on wine's first start: seconds)."""
    return Path(tempfile.gettempdir()) / f"rise_cbf_wine_{os.getuid()}"


def wine_environment(prefix: Optional[Path] = None) -> dict:
    """The environment wine runs in: headless, quiet, the prefix ``prefix`` (or
    :func:`default_wine_prefix`), no Mono or Gecko installer."""
    return {**os.environ, "WINEPREFIX": str(prefix or default_wine_prefix()), "WINEDEBUG": "-all",
            "WINEDLLOVERRIDES": "mscoree,mshtml=", "DISPLAY": ""}


def _wineserver() -> str:
    wine = runner("win64")[0]
    beside = Path(wine).resolve().parent / "wineserver"
    return str(beside) if beside.is_file() else (shutil.which("wineserver") or "wineserver")


def start_wine(prefix: Path) -> subprocess.Popen:
    """Start wine's server for ``prefix`` and keep it running (``wineserver -p``), and make the
    prefix in the background (``wineboot --init``: seconds on the first start); returns that
    process, to wait for before :func:`run_jobs`. Later starts then take a fraction of a second.
    :func:`stop_wine` stops the server."""
    env = wine_environment(prefix)
    # the server goes to the background at once; a pipe to it would stay open as long as it runs
    subprocess.run([_wineserver(), "-p"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=60)
    return subprocess.Popen([runner("win64")[0], "wineboot", "--init"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def stop_wine(prefix: Path) -> None:
    """Stop wine's server of ``prefix`` (and the programs it runs), so that the prefix can be removed."""
    subprocess.run([_wineserver(), "-k"], env=wine_environment(prefix), stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, timeout=60)


def runner(name: str) -> list:
    """The command prefix that runs a program of platform ``name`` here; NativeBuildError naming
    the package to install when it is missing."""
    if name not in PLATFORMS:
        raise NativeBuildError(f"platform: got {name!r}, expected one of {', '.join(PLATFORMS)}")
    if name == host_platform().name:
        return []
    entry = RUNNERS.get(name)
    if entry is None:
        raise NativeBuildError(f"platform {name}: no way to run its programs on {host_platform().name}")
    programs, args, package = entry
    for program in programs:
        found = shutil.which(program) if not os.path.isabs(program) else (program if os.access(program, os.X_OK)
                                                                            else None)
        if found:
            if name == "aarch64-linux" and not Path(args[1]).is_dir():
                raise NativeBuildError(f"platform {name}: no ARM64 C library in {args[1]}: install it with apt-get "
                                       "install libc6-dev-arm64-cross")
            return [found, *args]
    raise NativeBuildError(f"platform {name}: no runner (looked for {', '.join(programs)}): install it with apt-get "
                           f"install {package}")


def problem(name: str) -> Optional[str]:
    """None when programs of platform ``name`` can be built and run here, else why not."""
    try:
        cross_compiler(name, c_compiler)
        runner(name)
    except NativeBuildError as err:
        return str(err)
    return None


def build_host(name: str) -> Path:
    """The C host compiled for platform ``name`` (cached in the temporary folder by the source's
    and the compiler's identity)."""
    cc = cross_compiler(name, c_compiler)
    headers = fmi_headers()
    source = HOST_SOURCE.read_bytes()
    tag = hashlib.sha256(source + cc.encode() + name.encode()).hexdigest()[:16]
    path = Path(tempfile.gettempdir()) / f"rise_cbf_fmi_host_{os.getuid()}_{tag}{'.exe' if name == 'win64' else ''}"
    if path.is_file():
        return path
    # libm linked even though the host calls nothing of it: a binary that fmpy's CMake build compiled
    # from an FMU's sources/ does not link libm itself and expects its host to have loaded it
    libs = ["-static"] if name == "win64" else ["-ldl", "-Wl,--no-as-needed", "-lm"]
    part = path.with_name(path.name + f".{os.getpid()}.part")
    proc = subprocess.run([cc, "-O2", "-std=c99", "-Wall", f"-I{headers}", "-o", str(part), str(HOST_SOURCE), *libs],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"{Path(cc).name} failed building the C host for {name}:\n{proc.stderr[-3000:]}")
    os.replace(part, path)
    return path


def platform_binary(fmu: Path, name: str, folder: Path) -> tuple:
    """(FMI version, token, binary path) of platform ``name`` of the FMU ``fmu``, extracted into
    ``folder``; a binary the FMU lacks is compiled from its ``sources/`` (FMI 2 on ARM64: FMI 2 has
    no folder name for it, so it goes to ``folder/binaries/aarch64-linux``)."""
    fmi, identifier, token = fmu_facts(fmu)
    folder = Path(folder)
    if not _extracted(folder, token):   # nothing there, or another build's files
        shutil.rmtree(folder, ignore_errors=True)
        with zipfile.ZipFile(fmu) as z:
            z.extractall(folder)
    p = PLATFORMS[name]
    binary = binary_path(folder, identifier, name, fmi) if p.folder(fmi) else \
        folder / "binaries" / name / f"{identifier}{p.suffix}"
    if not binary.is_file():
        if p.folder(fmi):
            binary = compile_binary(folder, identifier, name, fmi, cross_compiler(name, c_compiler), fmi_headers(),
                                    CFLAGS)
        else:
            binary = _compile_outside(folder, identifier, name, fmi, binary)
    return fmi, token, binary


def _extracted(folder: Path, token: str) -> bool:
    """``folder`` holds an extracted FMU of the build ``token``."""
    try:
        return f'"{token}"' in (folder / "modelDescription.xml").read_text(encoding="utf-8")
    except OSError:
        return False


def _compile_outside(folder: Path, identifier: str, name: str, fmi: int, binary: Path) -> Path:
    """Compile ``folder/sources`` for a platform the FMU's FMI version has no folder for."""
    with tempfile.TemporaryDirectory(prefix="rise_cbf_outside_") as tmp:
        root = Path(tmp)
        shutil.copytree(folder / "sources", root / "sources")
        compile_binary(root, identifier, name, fmi, cross_compiler(name, c_compiler), fmi_headers(), CFLAGS, binary)
    return binary


def hex_bits(v: float) -> str:
    """The 16 hex digits of a double's bits (the host's number format)."""
    return struct.pack(">d", float(v)).hex()


def from_hex(text: str) -> float:
    return struct.unpack(">d", bytes.fromhex(text))[0]


@dataclass
class _Component:
    fmu: Path
    fmi: int
    token: str
    binary: Path
    variables: dict          # name -> (value reference, type name)


@dataclass
class HostJob:
    """One run of the C host: components (FMU files, in Gauss-Seidel order), parameters,
    couplings, a recorded input trace, the recorded variables; see ``fmi_host.c``."""
    step: float
    steps: int
    components: list = field(default_factory=list)
    lines: list = field(default_factory=list)
    columns: list = field(default_factory=list)
    trace: Optional[np.ndarray] = None

    def add(self, fmu: Path, name: str, folder: Path, role: str) -> int:
        """Add the FMU ``fmu``'s binary of platform ``name`` (extracted into ``folder``) as ``role``; its index."""
        fmi, token, binary = platform_binary(Path(fmu), name, Path(folder))
        md = read_model_description(str(fmu))
        variables = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
        self.components.append((role, _Component(Path(fmu), fmi, token, binary, variables)))
        self.lines.append(("component", len(self.components) - 1))
        return len(self.components) - 1

    def _var(self, index: int, name: str) -> tuple:
        role, c = self.components[index]
        if name not in c.variables:
            raise KeyError(f"{role}: got the variable {name!r}, expected one of {sorted(c.variables)}")
        return c.variables[name]

    def refuse_other_token(self, index: int) -> None:
        self.lines.append(f"refuse {index}")

    def set(self, index: int, name: str, value) -> None:
        vr, kind = self._var(index, name)
        if kind in ("Real", "Float64"):
            self.lines.append(f"set {index} r {vr} {hex_bits(value)}")
        elif kind in ("Integer", "Int32"):
            self.lines.append(f"set {index} i {vr} {int(value)}")
        elif kind == "Boolean":
            self.lines.append(f"set {index} b {vr} {int(bool(value))}")
        else:
            self.lines.append(f"set {index} s {vr} {value}")

    def connect(self, index: int, name: str, source: int, output: str) -> None:
        self.lines.append(f"input {index} {self._var(index, name)[0]} {source} {self._var(source, output)[0]}")

    def from_trace(self, index: int, name: str, column: int) -> None:
        self.lines.append(f"input {index} {self._var(index, name)[0]} trace {column}")

    def record(self, index: int, name: str, kind: str = "") -> None:
        """Record ``name`` of component ``index`` every step: an input (``kind='in'``: the value set)
        or an output (its type decides Real or Integer)."""
        vr, vtype = self._var(index, name)
        kind = kind or ("i" if vtype in ("Integer", "Int32") else "r")
        self.lines.append(f"record {index} {kind} {vr}")
        self.columns.append(f"{self.components[index][0]}.{name}")

    def text(self, platform: str) -> str:
        out = ["fmi-host 1", f"step {hex_bits(self.step)}", f"steps {self.steps}"]
        for line in self.lines:
            if isinstance(line, tuple):
                _, c = self.components[line[1]]
                out.append(f"component {c.fmi} {c.token} {host_path(c.binary, platform)}")
            else:
                out.append(line)
        if self.trace is not None:
            trace = np.asarray(self.trace, dtype=float)
            if trace.shape[0] != self.steps:
                raise ValueError(f"trace: got {trace.shape[0]} rows, expected {self.steps} (one per step)")
            out.append(f"trace {trace.shape[1]}")
            out.extend(" ".join(hex_bits(v) for v in row) for row in trace)
        return "\n".join(out) + "\n"


def host_path(path: Path, platform: str) -> str:
    """``path`` as the platform's program sees it (wine: drive Z: is /)."""
    path = Path(path).resolve()
    return "Z:" + str(path).replace("/", "\\") if platform == "win64" else str(path)


@dataclass
class HostRecord:
    """What one job recorded: ``data[k, j]`` is column j after step k."""
    columns: list
    data: np.ndarray

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]


def _read_out(path: Path, job: HostJob) -> HostRecord:
    rows = []
    for line in path.read_text().splitlines():
        if line.strip():
            rows.append([from_hex(t) if len(t) == 16 else float(int(t)) for t in line.split()])
    data = np.array(rows, dtype=float).reshape(len(rows), len(job.columns))
    if data.shape[0] != job.steps:
        raise RuntimeError(f"the C host wrote {data.shape[0]} rows, expected {job.steps}")
    return HostRecord(list(job.columns), data)


def run_jobs(name: str, jobs: Sequence[HostJob], folder: Path, wine_prefix: Optional[Path] = None,
             timeout: float = 300.0) -> tuple:
    """Run ``jobs`` with the C host of platform ``name`` in one process; return (records, the
    host's stdout). RuntimeError with the host's messages when it fails."""
    prefix = runner(name)
    host = build_host(name)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    args = []
    outs = []
    for i, job in enumerate(jobs):
        job_file, out_file = folder / f"job{i}.txt", folder / f"out{i}.txt"
        job_file.write_text(job.text(name))
        args += [host_path(job_file, name), host_path(out_file, name)]
        outs.append(out_file)
    env = wine_environment(wine_prefix) if name == "win64" else dict(os.environ)
    proc = subprocess.run([*prefix, str(host), *args], capture_output=True, text=True, env=env, timeout=timeout,
                          cwd=folder)
    if proc.returncode != 0:
        raise RuntimeError(f"the C host for {name} failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n"
                           f"{proc.stderr[-4000:]}")
    return [_read_out(out, job) for out, job in zip(outs, jobs)], proc.stdout


__all__ = ["HOST_SOURCE", "RUNNERS", "HostJob", "HostRecord", "build_host", "default_wine_prefix", "host_path",
           "platform_binary", "problem", "run_jobs", "runner", "start_wine", "stop_wine", "wine_environment"]
