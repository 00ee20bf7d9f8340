"""Shared fixtures: the FMUs are built once per session into a temporary folder."""
from __future__ import annotations

import pytest

from harness.build import build_all


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """{role: path} of freshly built controller, plant and tracker FMUs."""
    return build_all(tmp_path_factory.mktemp("fmus"))
