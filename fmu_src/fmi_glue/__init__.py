"""The FMI 2 and FMI 3 glue of the native (C) FMUs, compiled once for every model.

``fmi_glue.h`` is the contract: the hooks a model defines (its lifecycle, its variables by
value reference, the facts in ``fg_model``) and the helpers the glue offers it.
``fmi2_glue.c`` / ``fmi3_glue.c`` are every FMI 2 / FMI 3 co-simulation function around those
hooks, ``glue_common.c`` (with ``glue_common.h``) what both share. The native controller
(``native_controller/c/controller_hooks.c``), the native plants
(``native_plant/c/plant_hooks.c``) and the spiral tracker (``native_plant/c/tracker.c``) are the
models; :func:`rise_cbf.harness.build.native_toolchain.copy_glue` puts the glue beside a model's sources.
"""
from pathlib import Path

#: Folder of the C sources (shipped as package data).
C_DIR = Path(__file__).resolve().parent


def glue_files(fmi_version: int) -> list:
    """The glue's files for an FMU of ``fmi_version`` (2 or 3): the two headers, the shared
    source and that version's functions.

    Raises
    ------
    ValueError
        ``fmi_version`` other than 2 or 3.
    """
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version: got {fmi_version!r}, expected 2 or 3")
    return [C_DIR / name for name in ("fmi_glue.h", "glue_common.h", "glue_common.c", f"fmi{fmi_version}_glue.c")]


__all__ = ["C_DIR", "glue_files"]
