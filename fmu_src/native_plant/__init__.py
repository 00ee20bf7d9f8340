"""The hand-written C of the native plant and tracker FMUs (:mod:`rise_cbf.harness.build.native_plants`),
compiled at build time with the FMI glue (:mod:`fmi_glue`): ``c/plant_core.c`` (the plant model,
plants/fmu/core.py in C), ``c/plant_hooks.c`` (its hooks for the glue), ``c/tracker.c`` (the
spiral tracker and its hooks)."""
from pathlib import Path

#: Folder of the C sources (shipped as package data).
C_DIR = Path(__file__).resolve().parent / "c"
