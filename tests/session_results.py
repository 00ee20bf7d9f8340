"""Results that several pytest-xdist workers need, computed once per session.

A module-scoped fixture runs once per worker that runs one of the module's tests: with two
workers, a fixture of a minute (the scenarios' closed loops) ran twice. :func:`computed_once`
computes a result in the first worker that asks for it, under a file lock in the session's
folder (tests/conftest.py), and hands the others the pickled result; outside a session
folder (a plain ``python`` run) it just computes.
"""
from __future__ import annotations

import os
import pickle
from pathlib import Path

from rise_cbf.harness.build.file_lock import exclusive

#: The session's folder, made by the controlling pytest process and inherited by its workers.
SESSION_ENV_VAR = "RISE_CBF_TEST_SESSION_BUILDS"


def computed_once(name: str, compute):
    """``compute()``, once per test session for ``name`` (a file name: letters, digits, ``_-.``)."""
    if not name or not all(c.isalnum() or c in "_-." for c in name):
        raise ValueError(f"name: got {name!r}, expected letters, digits and '_-.' only")
    root = os.environ.get(SESSION_ENV_VAR)
    if not root:
        return compute()
    folder = Path(root) / "results"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.pickle"
    with exclusive(folder / f"{name}.lock"):
        if path.is_file():
            return pickle.loads(path.read_bytes())   # written by this session's own workers
        value = compute()
        partial = path.with_suffix(".partial")
        partial.write_bytes(pickle.dumps(value))
        os.replace(partial, path)
        return value
