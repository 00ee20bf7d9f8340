"""Shared fixtures, and the build cache of the session.

Every FMU the tests build (fixtures, and the command-line runs inside tests) goes through
the harness's build cache (harness/build/cache.py): each build is made once per session
and copied to every caller (each gets files of its own, so no FMU file is used by two
processes). The controlling pytest process makes the session's folder, which its
pytest-xdist workers share (the cache's file lock makes one build while the others wait
for it), and a child pytest run (the portability mode) inherits and reuses it. The folder
is removed when the session ends: nothing survives a session, so every CI run builds from
scratch. A folder already set in ``RISE_CBF_BUILD_CACHE`` is used as given.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path

import pytest

from rise_cbf.harness.build.cache import ENV_VAR as BUILD_CACHE
from rise_cbf.harness.build.paper_fmus import build_all
from session_results import SESSION_ENV_VAR


def pytest_configure(config):
    if os.environ.get(BUILD_CACHE):
        return   # a child run, or the user's own folder
    if not os.environ.get(SESSION_ENV_VAR):
        os.environ[SESSION_ENV_VAR] = tempfile.mkdtemp(prefix="rise-cbf-test-builds-")
        config._rise_cbf_session_builds = os.environ[SESSION_ENV_VAR]
    os.environ[BUILD_CACHE] = os.environ[SESSION_ENV_VAR]


def pytest_unconfigure(config):
    root = getattr(config, "_rise_cbf_session_builds", None)
    if root:
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """{role: path} of freshly built controller, plant and tracker FMUs."""
    return build_all(tmp_path_factory.mktemp("fmus"))


class ScenarioBuilds(Mapping):
    """{(scenario name, FMI version): {role: path}} of every library scenario's FMUs, each
    built when it is first asked for (most modules need one or two of the twelve)."""

    def __init__(self, out: Path):
        from rise_cbf.scenarios.library import SCENARIOS

        self._scenarios = SCENARIOS
        self._out = out
        self._built = {}

    def __getitem__(self, key):
        if key not in self._built:
            name, fmi = key
            if name not in self._scenarios or fmi not in (2, 3):
                raise KeyError(key)
            from rise_cbf.harness.runs.scenario_run import build_scenario_fmus

            self._built[key] = build_scenario_fmus(self._scenarios[name], self._out, fmi)
        return self._built[key]

    def __iter__(self):
        return iter([(name, fmi) for name in self._scenarios for fmi in (2, 3)])

    def __len__(self) -> int:
        return 2 * len(self._scenarios)


@pytest.fixture(scope="session")
def scenario_fmus(tmp_path_factory):
    """{(scenario name, FMI version): {role: path}} of every library scenario's FMUs (controller,
    plant and, for the paper, the tracker), FMI 2 and FMI 3, each built once per session
    when first used."""
    return ScenarioBuilds(tmp_path_factory.mktemp("scenario_fmus"))


@pytest.fixture(scope="session")
def paper_scenario_fmus(tmp_path_factory):
    """{role: path} of the ``paper`` scenario's FMI 2 FMUs (controller, generic plant with
    ``d_true`` outputs, tracker): what ``rise-cbf paper`` runs; built once per session."""
    from rise_cbf.harness.runs.scenario_run import build_scenario_fmus
    from rise_cbf.scenarios.library import SCENARIOS

    return build_scenario_fmus(SCENARIOS["paper"], tmp_path_factory.mktemp("paper_scenario_fmus"), 2)


class NativeBuilds(Mapping):
    """{kind: path} of the paper's native FMUs ('controller-fmi2', 'controller-fmi3',
    'plant-fmi2', 'plant-fmi3', 'tracker-fmi2'), each built when it is first asked for."""

    KINDS = ("controller-fmi2", "controller-fmi3", "plant-fmi2", "plant-fmi3", "tracker-fmi2")

    def __init__(self, out: Path):
        self._out = out
        self._built = {}

    def __getitem__(self, kind):
        if kind not in self._built:
            if kind not in self.KINDS:
                raise KeyError(kind)
            from rise_cbf.harness.build.native_controller import build_native_controller
            from rise_cbf.harness.build.native_plants import build_native_plant, build_native_tracker
            from rise_cbf.harness.build.paper_fmus import PAPER_DESCRIPTION, PAPER_PLANT_REF

            out = self._out / kind
            version = int(kind[-1])
            if kind.startswith("controller"):
                self._built[kind] = build_native_controller(PAPER_DESCRIPTION, out, fmi_version=version)
            elif kind.startswith("plant"):
                self._built[kind] = build_native_plant(PAPER_PLANT_REF, out, fmi_version=version)
            else:
                self._built[kind] = build_native_tracker(out)
        return self._built[kind]

    def __iter__(self):
        return iter(self.KINDS)

    def __len__(self) -> int:
        return len(self.KINDS)


@pytest.fixture(scope="session")
def native_fmus(tmp_path_factory):
    """{kind: path} of the paper's native FMUs (NativeBuilds), FMI 2 and FMI 3, each built once
    per session when first used."""
    return NativeBuilds(tmp_path_factory.mktemp("native_fmus"))
