"""Import the project from a checkout folder, installed or not: the bench scripts measure
the checkout they sit in (or, in ``bench_step_instructions.py``, another one).

Installed, ``rise_cbf`` is ``fmu_src/`` with ``harness/``, ``plants/`` and ``scenarios/``
mapped in as its parts (pyproject's ``package-dir``). From a checkout the same names come
from a package whose search path is ``fmu_src/`` and then the checkout's root.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path


def use_checkout(tree) -> None:
    """Make ``import rise_cbf`` load the checkout ``tree`` (and its ``bench``/``tests`` helpers importable).

    A process that imported ``rise_cbf`` already (a test importing a bench module) keeps
    its copy: one process never holds two.
    """
    tree = Path(tree).resolve()
    init = tree / "fmu_src" / "__init__.py"
    if not init.is_file():
        raise RuntimeError(f"checkout: got {tree}, expected a folder with fmu_src/__init__.py")
    if str(tree) not in sys.path:
        sys.path.insert(0, str(tree))
    loaded = sys.modules.get("rise_cbf")
    if loaded is not None:
        return
    spec = importlib.util.spec_from_file_location("rise_cbf", init,
                                                  submodule_search_locations=[str(tree / "fmu_src"), str(tree)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["rise_cbf"] = module
    spec.loader.exec_module(module)
