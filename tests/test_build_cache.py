"""The build cache (harness/build/cache.py): one build per content key, a copy for every
caller, off without RISE_CBF_BUILD_CACHE, and nothing cached from a failed build."""
from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from rise_cbf.harness.build.cache import ENV_VAR, cached_build
from rise_cbf.harness.build.native_controller import NativeBuildError, c_compiler

CALLS = []


@cached_build()
def _toy_builder(source: Path, out_dir: Path, scale: int = 1) -> dict:
    CALLS.append((Path(source).read_text(), scale))
    print(f"building {Path(source).name} x {scale}")
    if scale < 0:
        raise ValueError("scale: got a negative number, expected >= 0")
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    out = Path(out_dir) / "toy.fmu"
    out.write_text(Path(source).read_text() * scale)
    return {"fmu": out}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "cache"))
    CALLS.clear()
    return tmp_path / "cache"


def test_one_build_per_content_and_a_copy_for_every_caller(tmp_path, cache, capsys):
    source = tmp_path / "desc.py"
    source.write_text("a")
    first = _toy_builder(source, tmp_path / "one")["fmu"]
    second = _toy_builder(source, tmp_path / "two")["fmu"]
    assert CALLS == [("a", 1)]                          # built once
    assert capsys.readouterr().out == "building desc.py x 1\n" * 2   # and says so each time
    assert first == tmp_path / "one" / "toy.fmu" and second == tmp_path / "two" / "toy.fmu"
    assert first.read_text() == second.read_text() == "a" and first.stat().st_ino != second.stat().st_ino
    source.write_text("b")                               # same path, other content: another build
    assert _toy_builder(source, tmp_path / "three")["fmu"].read_text() == "b"
    _toy_builder(source, tmp_path / "four", scale=2)     # another argument: another build
    assert CALLS == [("a", 1), ("b", 1), ("b", 2)]


def test_off_without_the_variable(tmp_path, monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    CALLS.clear()
    source = tmp_path / "desc.py"
    source.write_text("a")
    _toy_builder(source, tmp_path / "one")
    _toy_builder(source, tmp_path / "two")
    assert len(CALLS) == 2


def test_a_failed_build_raises_every_time_and_caches_nothing(tmp_path, cache):
    source = tmp_path / "desc.py"
    source.write_text("a")
    for _ in range(2):
        with pytest.raises(ValueError, match="scale: got a negative number"):
            _toy_builder(source, tmp_path / "out", scale=-1)
    assert len(CALLS) == 2 and not list(cache.glob("*/result.json"))


def test_a_missing_compiler_fails_as_without_the_cache(tmp_path, cache, monkeypatch):
    """The toolchain is resolved before the cache is looked up: a cached native build does not
    hide that the compiler is gone."""
    from rise_cbf.harness.build.native_plants import build_native_tracker

    c_compiler()   # this machine has one
    first = build_native_tracker(tmp_path / "a")
    assert build_native_tracker(tmp_path / "b").read_bytes() == first.read_bytes()   # the cached copy
    monkeypatch.setenv("CC", "no-such-cc-rise-cbf")
    with pytest.raises(NativeBuildError, match="got CC='no-such-cc-rise-cbf', which is not found"):
        build_native_tracker(tmp_path / "c")


def test_a_real_build_is_the_same_bytes_from_the_cache(tmp_path, cache):
    from rise_cbf.harness.build.plants import build_plant_fmu

    # two builds made in this run: the cached copy must be the built bytes exactly
    a = build_plant_fmu("rise_cbf.plants.models.robot:ROBOT_PLANT", tmp_path / "a")
    b = build_plant_fmu("rise_cbf.plants.models.robot:ROBOT_PLANT", tmp_path / "b")
    assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()
    assert len(list(cache.glob("*/result.json"))) == 1
