"""The co-simulation engines by name, the coupling each one runs with, and what each loads.

No engine is imported here: the command line's parser and the run options read these
names without loading fmpy, libcosim or ecos (:mod:`rise_cbf.harness.engines.dispatch` runs them).
"""
from __future__ import annotations

from typing import Optional

from rise_cbf.harness.ssp.system_structure import COUPLINGS

TOOLS = ("fmpy", "libcosim", "ecos")
DEFAULT_COUPLING = {"fmpy": "gauss-seidel", "libcosim": "jacobi", "ecos": "jacobi"}
#: The engines that couple the FMUs themselves (C++ masters): Jacobi only, no sensor noise.
EXTERNAL = ("libcosim", "ecos")
#: FMI versions of ours each external engine loads (co-simulation only; fmpy loads all, and model exchange).
FMI_VERSIONS = {"libcosim": (2,), "ecos": (2, 3)}
#: What each external engine loads, in words.
LOADS = {"libcosim": "FMI 1/2 co-simulation FMUs only", "ecos": "FMI 1/2/3 co-simulation FMUs only"}
_WHY_JACOBI = {"libcosim": "libcosim's fixed-step algorithm steps all FMUs from the previous step's values",
               "ecos": "ecos' fixed-step algorithm steps all FMUs in parallel from the previous step's values"}


def resolve_coupling(tool: str, coupling: Optional[str]) -> str:
    """The coupling a tool runs with; refuse a combination the tool cannot do."""
    if tool not in TOOLS:
        raise ValueError(f"tool: got {tool!r}, expected one of {', '.join(TOOLS)}")
    coupling = coupling or DEFAULT_COUPLING[tool]
    if coupling not in COUPLINGS:
        raise ValueError(f"coupling: got {coupling!r}, expected one of {', '.join(COUPLINGS)}")
    if tool in EXTERNAL and coupling != "jacobi":
        raise ValueError(f"coupling: got {coupling!r} with tool {tool}, expected 'jacobi' ({_WHY_JACOBI[tool]})")
    return coupling


def loads(tool: str, fmi: int, interface: str) -> bool:
    """Whether ``tool`` runs FMUs of FMI version ``fmi`` with the plant as ``interface``."""
    if tool not in EXTERNAL:
        return True
    return interface == "cs" and fmi in FMI_VERSIONS[tool]


def variant_refusal(tool: str, fmi: int, interface: str) -> Optional[str]:
    """Why ``tool`` cannot run that variant (None when it can)."""
    if loads(tool, fmi, interface):
        return None
    versions = " or ".join(str(v) for v in FMI_VERSIONS[tool])
    return (f"tool {tool}: got fmi {fmi} interface {interface!r}, expected fmi {versions} interface 'cs' "
            f"({tool} loads {LOADS[tool]})")


def variants_of(tool: str, variants) -> list:
    """The variants ('fmi2-cs', 'fmi3-me', ...) among ``variants`` that ``tool`` runs."""
    return [v for v in variants if loads(tool, int(v[3]), v[5:])]
