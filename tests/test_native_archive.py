"""Every native FMU carries its licence notice (what its C is, under which terms)."""
import zipfile

import pytest

from rise_cbf.harness.build.native_archive import NOTICE_MEMBER, notice_text, pack_fmu


def test_pack_adds_the_notice_and_every_file(tmp_path):
    root = tmp_path / "fmu"
    (root / "sources").mkdir(parents=True)
    (root / "sources" / "a.c").write_text("int a;\n")
    (root / "modelDescription.xml").write_text("<fmiModelDescription/>")
    path = pack_fmu(root, tmp_path / "out" / "X.fmu")
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        notice = z.read(NOTICE_MEMBER).decode()
    assert names == {"sources/a.c", "modelDescription.xml", NOTICE_MEMBER}
    assert "MIT licence" in notice and "MIT-0" in notice and "2-clause BSD" in notice
    assert not (tmp_path / "out" / "X.fmu.part").exists()


def test_the_notice_names_the_versions():
    text = notice_text()
    assert "{" not in text                      # every field filled in
    assert "CasADi 3.8.2" in text or "CasADi (not installed)" in text


def test_a_built_native_plant_carries_it(tmp_path):
    pytest.importorskip("casadi")
    from rise_cbf.harness.build.native_plants import build_native_plant
    from rise_cbf.scenarios.library import SCENARIOS

    path = build_native_plant(SCENARIOS["paper"].plant_ref, tmp_path)
    with zipfile.ZipFile(path) as z:
        assert NOTICE_MEMBER in z.namelist()
        assert all("Python" not in n for n in z.namelist())
