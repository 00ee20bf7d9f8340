"""One entry point for the co-simulation engines: read an SSP, run it with a tool.

=========  ============================================  ================================
tool       loads the SSP with                            coupling within a step
=========  ============================================  ================================
fmpy       :mod:`rise_cbf.harness.ssp.reader` (ours)              'gauss-seidel' (default) or 'jacobi'
libcosim   libcosim's SSP loader (after our validation)  'jacobi' only
ecos       ecos' SSP loader (after our validation)       'jacobi' only
=========  ============================================  ================================
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Callable, Optional

from rise_cbf.harness.engines.ecos_engine import run_ecos
from rise_cbf.harness.engines.fmpy_engine import run_fmpy
from rise_cbf.harness.engines.libcosim_engine import run_libcosim
from rise_cbf.harness.engines.master import Record
from rise_cbf.harness.engines.tools import resolve_coupling
from rise_cbf.harness.ssp.reader import SspSystem, read_ssp, remove_unpacked
from rise_cbf.harness.ssp.writer import write_ssp
from rise_cbf.harness.ssp.system_structure import CoupledSystem


def run_system(system: SspSystem, tool: str = "fmpy", coupling: Optional[str] = None,
               stop_time: Optional[float] = None, progress: Optional[Callable[[int, int], None]] = None,
               pool=None, noise=None) -> Record:
    """Run a system read from SSP with ``tool`` (fmpy reuses the instances of ``pool``,
    an :class:`rise_cbf.harness.fmi.instance_pool.InstancePool`, when given; libcosim and ecos make their own).
    ``noise`` (a :class:`rise_cbf.harness.engines.master.SensorNoise`) needs fmpy: libcosim and ecos couple the
    FMUs themselves."""
    coupling = resolve_coupling(tool, coupling)
    if noise is not None and tool != "fmpy":
        raise ValueError(f"sensor noise: got tool {tool!r}, expected 'fmpy' (only our master can add noise to the "
                         "values passed between the FMUs)")
    if tool == "libcosim":
        return run_libcosim(system, stop_time=stop_time, progress=progress)
    if tool == "ecos":
        return run_ecos(system, stop_time=stop_time, progress=progress)
    return run_fmpy(system, coupling=coupling, stop_time=stop_time, progress=progress, pool=pool, noise=noise)


def run_ssp(path: Path, tool: str = "fmpy", coupling: Optional[str] = None, stop_time: Optional[float] = None,
            progress: Optional[Callable[[int, int], None]] = None, pool=None, noise=None,
            step: Optional[float] = None) -> tuple:
    """Read, validate and run an ``.ssp`` archive (or SSP folder); ``stop_time`` and
    ``step`` override the file's experiment (:func:`rise_cbf.harness.ssp.reader.read_ssp`).

    Returns
    -------
    record : Record
    system : SspSystem
        What was read (its unpacked folder is removed after the run).
    """
    resolve_coupling(tool, coupling)  # fail before unpacking anything
    system = read_ssp(Path(path), stop_time=stop_time, step=step)
    try:
        record = run_system(system, tool, coupling, None, progress, pool, noise)
    finally:
        remove_unpacked(system)
    return record, system


def run_spec(spec: CoupledSystem, tool: str = "fmpy", coupling: Optional[str] = None,
             progress: Optional[Callable[[int, int], None]] = None, ssp_path: Optional[Path] = None,
             pool=None, noise=None) -> tuple:
    """Write ``spec`` as SSP (to ``ssp_path`` or a temporary file), run it; (Record, SspSystem).
    ``noise``: see :func:`run_system` (it is a run option, not written into the SSP)."""
    resolve_coupling(tool, coupling)
    with tempfile.TemporaryDirectory(prefix="rise-cbf-run-") as tmp:
        path = write_ssp(spec, Path(ssp_path) if ssp_path is not None else Path(tmp) / f"{spec.name}.ssp")
        return run_ssp(path, tool, coupling, progress=progress, pool=pool, noise=noise)
