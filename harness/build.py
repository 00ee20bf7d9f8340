"""Build the project's FMUs (pythonfmu, FMI 2 co-simulation) from their sources."""
from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass, field
from pathlib import Path

import plants
import rise_cbf_filter


@dataclass(frozen=True)
class FmuSource:
    """Where an FMU's slave script and the package it carries live, and its variables' units.

    Attributes
    ----------
    name : str
    script : Path
        The pythonfmu slave script.
    package : Path
        The package it carries as project files.
    units : dict
        ``{variable name: unit}`` written into the model description after the build.
    ranges : dict
        ``{parameter name: range text}`` (``"> 0"``), likewise.
    """

    name: str
    script: Path
    package: Path
    units: dict = field(default_factory=dict)
    ranges: dict = field(default_factory=dict)

    def build(self, out_dir: Path) -> Path:
        """Build ``<out_dir>/<ModelIdentifier>.fmu`` and return its path."""
        from pythonfmu.builder import FmuBuilder

        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        # the builder imports the slave and may print; keep the CLI's output clean
        from .fmu_docs import add_documentation
        from .fmu_units import annotate_fmu

        with contextlib.redirect_stdout(io.StringIO()):
            path = FmuBuilder.build_FMU(self.script, dest=out_dir, project_files=[self.package])
        return add_documentation(annotate_fmu(Path(path), self.units, self.ranges))


_FILTER_DIR = Path(rise_cbf_filter.__file__).resolve().parent
_PLANTS_DIR = Path(plants.__file__).resolve().parent

#: The paper's controller: the generic controller FMU with the Sec. V description.
PAPER_DESCRIPTION = _PLANTS_DIR / "descriptions" / "paper.py"

#: The other FMUs the paper needs, by role.
FMU_SOURCES = {
    # the paper's x and u carry no unit (the paper gives none); time is in s, so the gain is in 1/s
    "plant": FmuSource("PaperPlant", _PLANTS_DIR / "paper_plant.py", _PLANTS_DIR, ranges={"substeps": ">= 1"}),
    "tracker": FmuSource("SpiralTracker", _PLANTS_DIR / "spiral_tracker.py", _PLANTS_DIR,
                         units={"gain": "1/s"}, ranges={"gain": "> 0"}),
}


def build_all(out_dir: Path) -> dict[str, Path]:
    """Build the paper's controller, plant and tracker FMUs into out_dir; returns {role: path}."""
    from .build_system import build_controller_fmu

    paths = {"controller": build_controller_fmu(PAPER_DESCRIPTION, out_dir)}
    paths.update({role: src.build(out_dir) for role, src in FMU_SOURCES.items()})
    return paths
