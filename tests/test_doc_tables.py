"""The results tables of the README and the docs are what docs/tables.py writes from their
results files: a table that no longer matches its file, a table with figures that is neither
generated nor said to be hand-made, and a marker without a table all fail. The negative
controls change a figure in a copy of a page and of a results file."""
from __future__ import annotations

import importlib.util
import json
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load_tables():
    spec = importlib.util.spec_from_file_location("doc_tables", ROOT / "docs" / "tables.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


tables = _load_tables()


def test_every_generated_table_matches_its_results_files():
    assert tables.stale() == [], "run python docs/tables.py (and commit the pages it rewrites)"
    assert tables.main(["--check"]) == 0


def test_every_marker_belongs_to_a_table_in_its_page():
    seen = {}
    for page in tables.result_pages():
        text = (ROOT / page).read_text(encoding="utf-8")
        for name in tables.markers(text):
            assert name in tables.TABLES, f"{page}: a marker of table {name!r}, which docs/tables.py does not know"
            assert tables.TABLES[name].page == page, f"{page}: table {name!r} belongs in {tables.TABLES[name].page}"
        for name, (_, sources, _) in tables.blocks(text).items():
            assert sources == ", ".join(tables.TABLES[name].sources), f"{page}: table {name!r} names {sources}"
            seen[name] = page
    assert sorted(seen) == sorted(tables.TABLES)


def test_a_marker_of_an_unknown_table_is_seen():
    text = "x\n<!-- table: no-such-table (docs/tables.py, from x.json) -->\n| a |\n<!-- end table: no-such-table -->\n"
    assert tables.markers(text) == ["no-such-table", "no-such-table"] and "no-such-table" not in tables.TABLES
    assert tables.markers("prose that shows `<!-- table: NAME -->`") == []


def test_every_table_with_figures_is_generated_or_says_why():
    found = tables.figure_tables()
    hand_made = {(page, cell) for page, cell, generated in found if not generated}
    assert hand_made <= set(tables.UNGENERATED), \
        f"tables with figures and no results file: {sorted(hand_made - set(tables.UNGENERATED))}"
    assert set(tables.UNGENERATED) <= hand_made, \
        f"UNGENERATED entries that match no table any more: {sorted(set(tables.UNGENERATED) - hand_made)}"
    assert sum(generated for *_, generated in found) >= len(tables.TABLES)


@pytest.fixture
def copy(tmp_path) -> Path:
    """The pages and results files of the paper and matrix tables, in a temporary tree."""
    for name in ("paper", "matrix"):
        table = tables.TABLES[name]
        for relative in (table.page, *table.sources):
            (tmp_path / relative).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / relative, tmp_path / relative)
    return tmp_path


CHECKED = ("paper", "matrix")


def _checked():
    return [tables.TABLES[name] for name in CHECKED]


def test_the_copy_is_not_stale(copy):
    assert tables.stale(copy, _checked()) == []


def test_a_figure_changed_in_the_page_is_caught(copy):
    page = copy / "README.md"
    text = page.read_text(encoding="utf-8")
    assert text.count("-0.00083 (47.2 s)") == 1
    page.write_text(text.replace("-0.00083 (47.2 s)", "-0.00084 (47.2 s)"), encoding="utf-8")
    assert tables.stale(copy, _checked()) == ["paper"]
    assert tables.write(copy, _checked()) == ["README.md"]
    assert "-0.00083 (47.2 s)" in page.read_text(encoding="utf-8") and tables.stale(copy, _checked()) == []


def test_a_figure_changed_in_the_results_file_is_caught(copy):
    results = copy / "docs" / "matrix.json"
    rows = json.loads(results.read_text(encoding="utf-8"))
    for row in rows:
        if row["case"] == "acc" and row["mode"] == "rise":
            row["mean_du_norm"] = 2.71
    results.write_text(json.dumps(rows), encoding="utf-8")
    assert tables.stale(copy, _checked()) == ["matrix"]
    tables.write(copy, _checked())
    assert "| `acc` | rise | yes | -0.06929 | 0.06929 | 2.71 |" in (copy / "docs" / "studies.md").read_text()


def test_a_variant_that_differs_is_shown(copy):
    """The matrix's last column compares the FMI variants: one differing figure says so."""
    results = copy / "docs" / "matrix.json"
    rows = json.loads(results.read_text(encoding="utf-8"))
    next(r for r in rows if r["case"] == "robot" and r["mode"] == "model" and r["fmi"] == 3)["dtilde_floor"] += 1e-9
    results.write_text(json.dumps(rows), encoding="utf-8")
    assert "| `robot` | model | **no** |" in tables.matrix_table(copy)
    assert "different (3 runs)" in tables.matrix_table(copy)


def test_a_table_without_its_markers_is_refused(copy):
    page = copy / "README.md"
    text = page.read_text(encoding="utf-8")
    page.write_text(text.replace("<!-- end table: paper -->\n", ""), encoding="utf-8")
    with pytest.raises(ValueError, match="table 'paper': got no markers in README.md, expected"):
        tables.stale(copy, _checked())
