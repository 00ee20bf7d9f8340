"""The co-simulation engines by name, and the coupling each one runs with.

No engine is imported here: the command line's parser and the run options read these
names without loading fmpy or libcosim (:mod:`rise_cbf.harness.engines.dispatch` runs them).
"""
from __future__ import annotations

from typing import Optional

from rise_cbf.harness.ssp.system_structure import COUPLINGS

TOOLS = ("fmpy", "libcosim")
DEFAULT_COUPLING = {"fmpy": "gauss-seidel", "libcosim": "jacobi"}


def resolve_coupling(tool: str, coupling: Optional[str]) -> str:
    """The coupling a tool runs with; refuse a combination the tool cannot do."""
    if tool not in TOOLS:
        raise ValueError(f"tool: got {tool!r}, expected one of {', '.join(TOOLS)}")
    coupling = coupling or DEFAULT_COUPLING[tool]
    if coupling not in COUPLINGS:
        raise ValueError(f"coupling: got {coupling!r}, expected one of {', '.join(COUPLINGS)}")
    if tool == "libcosim" and coupling != "jacobi":
        raise ValueError(f"coupling: got {coupling!r} with tool libcosim, expected 'jacobi' (libcosim's fixed-step "
                         "algorithm steps all FMUs from the previous step's values)")
    return coupling
