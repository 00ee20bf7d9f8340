"""A cache of FMU builds keyed by content, for a process that builds the same FMUs again and
again (the test suite: every module and command-line run builds its own).

Off unless ``RISE_CBF_BUILD_CACHE`` names a folder. Then a builder decorated with
:func:`cached_build` first computes a key from

* the builder's name and every argument but the output folder (a file or folder an
  argument names counts by its content, not its path; a Python file with the modules
  beside it, which it may import),
* the content of the project's own sources (everything an FMU bundles or is built from),
  the Python and package versions, and the C toolchain where the builder compiles (its
  compiler is resolved first, so a missing compiler fails as without the cache),

builds once per key into that folder (under a file lock, so concurrent processes build it
once), and copies the built files into the output folder of every call: each caller gets
files of its own, as from a fresh build, and what the build printed is printed again. Two builds with the same key give the same bytes
(and so the same GUID); two builds of different code never share a key.
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import io
import importlib.metadata
import inspect
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import rise_cbf
from rise_cbf import plants, scenarios
from rise_cbf.harness.build.file_lock import exclusive

ENV_VAR = "RISE_CBF_BUILD_CACHE"

#: What an FMU is built from: every file below these folders, wherever the package is
#: (a checkout's fmu_src/, plants/, ... or an installation's rise_cbf/), and a checkout's examples/.
_SOURCES = tuple(dict.fromkeys(Path(m.__file__).resolve().parent for m in (rise_cbf, plants, scenarios)))
_SOURCES += (Path(__file__).resolve().parent, Path(__file__).resolve().parents[2] / "examples")
_PACKAGES = ("pythonfmu", "pythonfmu3", "fmpy", "casadi", "numpy")
_SUFFIXES = (".py", ".c", ".h", ".npz", ".xml", ".txt", ".json", ".toml")


@functools.lru_cache(maxsize=None)
def _environment_fingerprint() -> str:
    h = hashlib.sha256(sys.version.encode())
    for name in _PACKAGES:
        try:
            h.update(f"{name}={importlib.metadata.version(name)}".encode())
        except importlib.metadata.PackageNotFoundError:
            h.update(f"{name}=none".encode())
    for base in _SOURCES:
        for path in sorted(p for p in base.rglob("*") if p.is_file() and p.suffix in _SUFFIXES
                           and "__pycache__" not in p.parts and ".egg-info" not in str(p)):
            h.update(path.relative_to(base).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=None)
def _compiler_fingerprint(cc: str) -> str:
    try:
        version = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError) as exc:
        version = f"unavailable: {exc}"
    return hashlib.sha256(f"{cc}\0{shutil.which(cc)}\0{version}".encode()).hexdigest()


def _fingerprint(value):
    """A JSON-able stand-in of an argument: files and folders by content."""
    if isinstance(value, (str, Path)) and 0 < len(str(value)) < 4096:
        path = Path(value)
        try:
            if path.is_file():
                h = hashlib.sha256(path.read_bytes())
                if path.suffix == ".py":   # a description may import the modules beside it
                    for other in sorted(path.parent.glob("*.py")):
                        h.update(other.name.encode() + b"\0" + other.read_bytes())
                return {"file": path.name, "sha256": h.hexdigest()}
            if path.is_dir():
                h = hashlib.sha256()
                for item in sorted(p for p in path.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
                    h.update(str(item.relative_to(path)).encode() + b"\0" + item.read_bytes())
                return {"dir": path.name, "sha256": h.hexdigest()}
        except OSError:
            pass
        return str(value)
    if isinstance(value, dict):
        return {str(k): _fingerprint(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, (list, tuple)):
        return [_fingerprint(v) for v in value]
    if value is None or isinstance(value, (bool, int, float)):
        return value
    return repr(value)


def _encode(value, out: Path):
    if isinstance(value, Path):
        return {"path": str(value.resolve().relative_to(out.resolve()))}
    if isinstance(value, dict):
        return {"dict": [[k, _encode(v, out)] for k, v in value.items()]}
    raise TypeError(f"build cache: a builder returned a {type(value).__name__}, expected a Path or a dict of them")


def _decode(value, out: Path):
    if "path" in value:
        return out / value["path"]
    return {k: _decode(v, out) for k, v in value["dict"]}


def cached_build(out_param: str = "out_dir", toolchain=None):
    """Decorate a builder ``f(..., out_dir, ...) -> Path or {name: Path}`` (see the module).

    Parameters
    ----------
    out_param : str
        The name of the builder's output-folder parameter.
    toolchain : callable, optional
        Returns the C compiler the builder uses (raising as the build would when there is
        none); its identity and version join the key.
    """
    def decorate(builder):
        signature = inspect.signature(builder)

        @functools.wraps(builder)
        def build(*args, **kwargs):
            root = os.environ.get(ENV_VAR)
            if not root:
                return builder(*args, **kwargs)
            bound = signature.bind(*args, **kwargs)
            bound.apply_defaults()
            out_dir = Path(bound.arguments[out_param])
            ident = {"builder": f"{builder.__module__}.{builder.__qualname__}",
                     "arguments": _fingerprint({k: v for k, v in bound.arguments.items() if k != out_param}),
                     "environment": _environment_fingerprint(),
                     "flags": {k: os.environ.get(k) for k in ("CC", "CFLAGS", "LDFLAGS")},
                     "compiler": _compiler_fingerprint(toolchain()) if toolchain is not None else None}
            if toolchain is not None:  # a sanitized native build (rise_cbf.harness.build.native_toolchain.SANITIZE_ENV)
                ident["sanitize"] = os.environ.get("RISE_CBF_NATIVE_SANITIZE")
            key = hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:24]
            cache = Path(root)
            cache.mkdir(parents=True, exist_ok=True)
            entry = cache / key
            with exclusive(cache / f"{key}.lock"):
                if not (entry / "result.json").is_file():
                    shutil.rmtree(entry, ignore_errors=True)   # what a failed build left
                    (entry / "out").mkdir(parents=True)
                    bound.arguments[out_param] = entry / "out"
                    printed = {"stdout": io.StringIO(), "stderr": io.StringIO()}
                    try:
                        with contextlib.redirect_stdout(printed["stdout"]), \
                                contextlib.redirect_stderr(printed["stderr"]):
                            result = builder(*bound.args, **bound.kwargs)
                    finally:   # a failed build still says what it said
                        sys.stdout.write(printed["stdout"].getvalue())
                        sys.stderr.write(printed["stderr"].getvalue())
                    (entry / "printed.json").write_text(json.dumps({k: v.getvalue() for k, v in printed.items()}))
                    (entry / "result.json").write_text(json.dumps(_encode(result, entry / "out")))
                    replay = None
                else:   # what the build printed, as if it ran
                    replay = json.loads((entry / "printed.json").read_text())
                result = json.loads((entry / "result.json").read_text())
            if replay:
                sys.stdout.write(replay["stdout"])
                sys.stderr.write(replay["stderr"])
            out_dir.mkdir(parents=True, exist_ok=True)
            shutil.copytree(entry / "out", out_dir, dirs_exist_ok=True)
            return _decode(result, out_dir)

        return build

    return decorate
