"""FMUs built once per test process, shared by every module that asks for the same build.

A build is keyed by its content: the builder (module and name), its arguments, and the
content of every file or folder an argument names (a description written by a test is
hashed, not its path). The first module to ask builds it into the cache folder under a file
lock; later modules get the same files. Built FMUs are shared: a test that changes one must
copy it first (as they already must with the session fixtures).

Each pytest-xdist worker has a folder of its own: one FMU file (one GUID) must not be
loaded by two processes at once, since libcosim extracts FMUs into a temporary cache keyed
by the FMU and two workers would share it. A child pytest run (the portability mode) is
handed its parent worker's folder (``RISE_CBF_TEST_BUILD_CACHE_WORKER``) and reuses its
builds while the parent waits for it.

The cache folder is made by the controlling pytest process and handed to the workers in
``RISE_CBF_TEST_BUILD_CACHE``; it is removed when the session ends. Nothing survives a
session, so every CI run builds from scratch.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
from pathlib import Path

ENV_VAR = "RISE_CBF_TEST_BUILD_CACHE"
#: Names the worker folder to use (a child run's parent's); else this process's xdist worker.
WORKER_ENV_VAR = "RISE_CBF_TEST_BUILD_CACHE_WORKER"


class _Out:
    """The placeholder for the builder's output folder among its arguments."""

    def __repr__(self) -> str:
        return "OUT"


#: Pass this where the builder takes its output folder.
OUT = _Out()


def _fingerprint(value) -> object:
    """A JSON-able stand-in of an argument: files and folders by content."""
    if value is OUT:
        return "<OUT>"
    if isinstance(value, (str, Path)) and len(str(value)) < 4096:
        path = Path(value)
        try:
            if path.is_file():
                return {"file": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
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
        return {"__path__": str(value.relative_to(out)) if value.is_relative_to(out) else str(value)}
    if isinstance(value, dict):
        return {"__dict__": [[_encode(k, out), _encode(v, out)] for k, v in value.items()]}
    if isinstance(value, tuple):
        return {"__tuple__": [_encode(v, out) for v in value]}
    if isinstance(value, list):
        return [_encode(v, out) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"build cache: cannot store a result of type {type(value).__name__}")


def _decode(value, out: Path):
    if isinstance(value, dict):
        if "__path__" in value:
            return out / value["__path__"]
        if "__tuple__" in value:
            return tuple(_decode(v, out) for v in value["__tuple__"])
        return {_decode(k, out): _decode(v, out) for k, v in value["__dict__"]}
    if isinstance(value, list):
        return [_decode(v, out) for v in value]
    return value


class BuildCache:
    """Builds keyed by content in one folder (see the module docstring).

    Parameters
    ----------
    root : Path
        The session's cache folder.
    """

    def __init__(self, root: Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def key(self, builder, args, kwargs) -> str:
        owner = getattr(builder, "__self__", None)   # a bound method: whose
        ident = {"builder": f"{builder.__module__}.{builder.__qualname__}",
                 "owner": None if owner is None else repr(owner), "args": _fingerprint(list(args)),
                 "kwargs": _fingerprint(kwargs), "env": {k: os.environ.get(k) for k in ("CC", "CFLAGS", "LDFLAGS")}}
        return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:24]

    def build(self, builder, *args, **kwargs):
        """``builder(*args, **kwargs)`` with :data:`OUT` replaced by a cache folder, once per key."""
        if not any(a is OUT for a in (*args, *kwargs.values())):
            raise ValueError(f"build cache: {builder.__qualname__}: got no OUT among the arguments, expected one")
        key = self.key(builder, args, kwargs)
        entry = self.root / key
        out = entry / "out"
        with open(self.root / f"{key}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                done = entry / "result.json"
                if done.is_file():
                    return _decode(json.loads(done.read_text()), out)
                shutil.rmtree(out, ignore_errors=True)   # what a failed build left
                out.mkdir(parents=True)
                result = builder(*[out if a is OUT else a for a in args],
                                 **{k: out if v is OUT else v for k, v in kwargs.items()})
                done.write_text(json.dumps(_encode(result, out)))
                return result
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)


def worker_name() -> str:
    """The folder name of this process's builds."""
    return os.environ.get(WORKER_ENV_VAR) or os.environ.get("PYTEST_XDIST_WORKER") or "main"


def session_cache() -> BuildCache:
    """The cache of this process (``$RISE_CBF_TEST_BUILD_CACHE/<worker>``)."""
    root = os.environ.get(ENV_VAR)
    if not root:
        raise RuntimeError(f"{ENV_VAR} is not set: the tests' conftest sets it when the session starts")
    return BuildCache(Path(root) / worker_name())
