"""Shared fixtures: the FMUs are built once per session (tests/build_cache.py: keyed by
content, shared by every module and every pytest-xdist worker)."""
from __future__ import annotations

import os
import shutil
import tempfile

import pytest

from build_cache import ENV_VAR, OUT, session_cache
from harness.build.paper_fmus import build_all


def pytest_configure(config):
    # the controlling process makes the session's build cache; xdist workers and child
    # pytest runs inherit it through the environment
    if hasattr(config, "workerinput") or os.environ.get(ENV_VAR):
        return
    root = tempfile.mkdtemp(prefix="rise-cbf-test-builds-")
    os.environ[ENV_VAR] = root
    config._rise_cbf_build_cache = root


def pytest_unconfigure(config):
    root = getattr(config, "_rise_cbf_build_cache", None)
    if root:
        shutil.rmtree(root, ignore_errors=True)
        os.environ.pop(ENV_VAR, None)


@pytest.fixture(scope="session")
def build_cache():
    """The session's :class:`build_cache.BuildCache`: ``build_cache.build(builder, *args)``
    with ``build_cache.OUT`` where the builder takes its output folder."""
    return session_cache()


@pytest.fixture(scope="session")
def fmus(build_cache):
    """{role: path} of freshly built controller, plant and tracker FMUs."""
    return build_cache.build(build_all, OUT)


@pytest.fixture(scope="session")
def scenario_fmus(build_cache):
    """{(scenario name, FMI version): {role: path}} of every library scenario's FMUs (controller,
    plant and, for the paper, the tracker), FMI 2 and FMI 3, built once per session."""
    from harness.runs.scenario_run import build_scenario_fmus
    from scenarios.library import SCENARIOS

    return {(name, fmi): build_cache.build(build_scenario_fmus, SCENARIOS[name], OUT, fmi)
            for name in SCENARIOS for fmi in (2, 3)}


@pytest.fixture(scope="session")
def paper_scenario_fmus(build_cache):
    """{role: path} of the ``paper`` scenario's FMI 2 FMUs (controller, generic plant with
    ``d_true`` outputs, tracker): what ``rise-cbf paper`` runs; built once per session."""
    from harness.runs.scenario_run import build_scenario_fmus
    from scenarios.library import SCENARIOS

    return build_cache.build(build_scenario_fmus, SCENARIOS["paper"], OUT, 2)
