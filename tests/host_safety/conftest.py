"""FMUs and isolated views of the host-safety suite, built once per session.

Every FMU kind the project builds takes part (the table is :data:`kinds.KINDS`). The
``python`` backend: the controller (FMI 2 and 3, from the paper's description), the
generic plant (FMI 2 co-simulation and FMI 3 model exchange + co-simulation, the paper's
model; the FMI 2 one is the paper's plant) and the spiral tracker (FMI 2). The ``native``
backend (issue 14: C, no Python at run time, built with the project's native builders):
the controller (FMI 2 and 3), the paper plant and the tracker (FMI 2). The controllers of
``fault_description.py`` raise on demand inside the description; the ``variant`` FMUs are
builds of the Python kinds with different bundled code (one more bundled module), for the
cases where two builds meet in one process.

A test parametrizes ``name`` (:func:`kinds.kind_names`) and takes the ``kind`` fixture,
which builds only the backend of that name. Every build goes through the harness's build
cache (harness/build/cache.py, set up by tests/conftest.py): a set of FMUs is built once per
worker, and each fixture gets copies of its own.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from rise_cbf.harness.build.cache import ENV_VAR as BUILD_CACHE

from .kinds import KINDS, NATIVE, Kind
from .runner import VIEWS, make_view

HERE = Path(__file__).resolve().parent


def _build(out: Path) -> dict:
    """{kind name: FMU path} of the Python kinds, built into ``out``."""
    from rise_cbf.harness.build.paper_fmus import FMU_SOURCES, PAPER_DESCRIPTION, PAPER_PLANT_REF
    from rise_cbf.harness.build.plants import build_plant_fmu
    from rise_cbf.harness.build.controller import build_controller_fmu

    ref = PAPER_PLANT_REF
    return {
        "controller-fmi2": build_controller_fmu(PAPER_DESCRIPTION, out / "c2", validate=False),
        "controller-fmi3": build_controller_fmu(PAPER_DESCRIPTION, out / "c3", validate=False, fmi_version=3),
        "plant-fmi2": build_plant_fmu(ref, out / "p2", 2),
        "plant-fmi3": build_plant_fmu(ref, out / "p3", 3),
        "tracker-fmi2": FMU_SOURCES["tracker"].build(out / "t"),
    }


def _build_native(out: Path) -> dict:
    """{kind name: FMU path} of the native kinds, built into ``out``."""
    from rise_cbf.harness.build.native_controller import build_native_controller
    from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker
    from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION, PAPER_PLANT_REF

    return {
        "native-controller-fmi2": build_native_controller(PAPER_DESCRIPTION, out),
        "native-controller-fmi3": build_native_controller(PAPER_DESCRIPTION, out, fmi_version=3),
        "native-plant-fmi2": build_native_plant(PAPER_PLANT_REF, out),
        "native-tracker-fmi2": build_native_tracker(out),
    }


@pytest.fixture(scope="session")
def python_kinds(tmp_path_factory) -> dict:
    """{kind name: Kind} of freshly built Python FMUs."""
    paths = _build(tmp_path_factory.mktemp("host_safety_fmus"))
    return {name: Kind.of(name, path) for name, path in paths.items()}


@pytest.fixture(scope="session")
def native_kinds(tmp_path_factory) -> dict:
    """{kind name: Kind} of freshly built native FMUs (skips without casadi or a C compiler)."""
    import shutil

    pytest.importorskip("casadi")
    if shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("no C compiler")
    paths = _build_native(tmp_path_factory.mktemp("host_safety_native"))
    return {name: Kind.of(name, path) for name, path in paths.items()}


@pytest.fixture
def kind(request, name) -> Kind:
    """The built :class:`kinds.Kind` of the test's ``name`` parameter, of either backend."""
    builds = "native_kinds" if KINDS[name].backend == NATIVE else "python_kinds"
    return request.getfixturevalue(builds)[name]


@pytest.fixture(scope="session")
def variants(tmp_path_factory) -> dict:
    """{kind name: Path} of a second build of each Python kind with other bundled code."""
    def build(out: Path) -> dict:
        import rise_cbf.harness.build.bundle as bundle

        marker = out / "host_safety_variant.py"
        marker.write_text('"""Bundled by the variant builds only."""\nVARIANT = True\n')
        saved = bundle.GUARD_MODULES
        bundle.GUARD_MODULES = (*saved, marker)
        # a changed module constant is no argument the build cache sees: build afresh
        with pytest.MonkeyPatch.context() as patch:
            patch.delenv(BUILD_CACHE, raising=False)
            try:
                return _build(out)
            finally:
                bundle.GUARD_MODULES = saved

    return build(tmp_path_factory.mktemp("host_safety_variants"))


@pytest.fixture(scope="session")
def fault_controllers(tmp_path_factory) -> dict:
    """{2: Path, 3: Path}: controllers whose description raises on demand."""
    def build(out: Path) -> dict:
        from rise_cbf.harness.build.controller import build_controller_fmu

        return {v: build_controller_fmu(HERE / "fault_description.py", out, validate=False, fmi_version=v)
                for v in (2, 3)}

    return build(tmp_path_factory.mktemp("host_safety_fault"))


@pytest.fixture(scope="session")
def views(tmp_path_factory) -> dict:
    """{view name: folder} of the isolated interpreter views (:data:`runner.VIEWS`)."""
    root = tmp_path_factory.mktemp("host_safety_views")
    return {name: make_view(root / name, packages) for name, packages in VIEWS.items()}
