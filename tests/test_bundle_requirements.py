"""The runtime-requirements scan of a staged FMU (harness/build/bundle.py): it reads the imports
of the entry modules it is given, and refuses an entry module that is not bundled instead of
skipping it (a skipped module's third-party imports would be missing from the manifest)."""
from __future__ import annotations

from pathlib import Path

import pytest

from rise_cbf.harness.build.bundle import read_manifest, runtime_requirements
from rise_cbf.harness.build.controller import build_controller_fmu
from rise_cbf.harness.build.plants import FMI_VERSIONS, build_plant_fmu

ROOT = Path(__file__).resolve().parents[1]


def _staged(folder: Path) -> Path:
    """A staged ``resources/`` with one bundled package whose module imports numpy."""
    package = folder / "ownpkg"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "uses_numpy.py").write_text("import numpy as np\n")
    return folder


def test_a_bundled_entry_module_gives_its_imports(tmp_path):
    _, packages = runtime_requirements(_staged(tmp_path), ["ownpkg.uses_numpy"], ["ownpkg"])
    assert packages == ["numpy>=1.24"]


def test_an_entry_module_that_is_not_bundled_is_refused(tmp_path):
    folder = _staged(tmp_path)
    with pytest.raises(ValueError) as error:
        runtime_requirements(folder, ["ownpkg.uses_numpy", "ownpkg.deleted_module"], ["ownpkg"])
    message = str(error.value)
    assert "got 'ownpkg.deleted_module'" in message and "expected a module bundled in" in message
    assert "ownpkg" in message.rpartition("holds")[2]


@pytest.mark.parametrize("fmi_version", FMI_VERSIONS)
def test_a_plant_build_names_modules_it_bundles(tmp_path, fmi_version):
    """The plant builder's entry modules exist (a stale one is now a build error) and the
    plant's requirement is read from them."""
    fmu = build_plant_fmu("rise_cbf.plants.models.paper:PAPER_PLANT", tmp_path, fmi_version)
    assert read_manifest(fmu)["requirements"] == ["numpy>=1.24"]


@pytest.mark.parametrize("fmi_version", FMI_VERSIONS)
def test_a_controller_build_names_the_facade_it_bundles(tmp_path, fmi_version):
    """The FMI 2 and FMI 3 facades are entry modules the controller FMU bundles; the QP's
    requirements come from the facade's imports and the description's."""
    fmu = build_controller_fmu(ROOT / "scenarios" / "descriptions" / "robot.py", tmp_path, validate=False,
                               fmi_version=fmi_version)
    assert read_manifest(fmu)["requirements"] == ["daqp==0.11.0", "numpy>=1.24", "osqp<2,>=1.0", "scipy>=1.10"]
