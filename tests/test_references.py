"""Every module, class, function and file that the docs, the README, a docstring or a comment
names exists in the tree (tests/references.py says what counts as a reference), in the manner
of python-control's docstring test. The negative controls plant stale names, in strings fed to
the checker and in a temporary copy of the tree, and must be caught."""
from __future__ import annotations

import shutil

import pytest

from references import EXTERNAL, HYPOTHETICAL, KNOWN, NOT_OURS, ROOT, Checker, Tree, split_known


@pytest.fixture(scope="module")
def checker() -> Checker:
    return Checker()


@pytest.fixture(scope="module")
def tree_findings(checker) -> list:
    return checker.check_tree()


def test_the_tree_has_no_stale_reference(tree_findings):
    findings, _ = split_known(tree_findings)
    assert not findings, "stale references (fix them, or add the name to tests/references.py " \
                         "with its reason):\n" + "\n".join(map(str, findings))


def test_every_known_entry_is_still_needed(tree_findings):
    _, unused = split_known(tree_findings)
    assert not unused, f"entries of KNOWN that match nothing any more (remove them): {unused}"


def test_every_allowed_name_has_a_reason():
    for table in (EXTERNAL, NOT_OURS, HYPOTHETICAL, KNOWN):
        assert all(isinstance(why, str) and len(why) > 5 for why in table.values())


def test_the_checker_reads_the_whole_tree(checker):
    """What it walks: the Markdown pages, our packages' and the scripts' sources, the C."""
    markdown = {p.relative_to(ROOT).as_posix() for p in checker.markdown_files()}
    assert {"README.md", "docs/engines.md", "docs/studies/sampled.md", "bench/README.md"} <= markdown
    python = {p.relative_to(ROOT).as_posix() for p in checker.python_files()}
    assert {"harness/build/bundle.py", "fmu_src/fmi_namespace.py", "plants/fmu/core.py",
            "scenarios/descriptions/linear.py", "tests/contract.py", "bench/bench_step.py"} <= python
    assert ".venv" not in " ".join(python)
    assert any(p.suffix == ".c" for p in checker.c_files())


PAGE = ROOT / "docs" / "engines.md"
BUNDLE = ROOT / "harness" / "build" / "bundle.py"

#: (text, a stale reference in it, the same text with the reference as it is in the tree)
PLANTED = [
    ("the scan (`rise_cbf.harness.build.no_such_module`)", "rise_cbf.harness.build.no_such_module", "`rise_cbf.harness.build.bundle`"),
    ("the step (`SafetyFilter.step_lists`)", "SafetyFilter.step_lists", "`SafetyFilter.step_values`"),
    ("`plants/fmu/deleted_plant.py`", "plants/fmu/deleted_plant.py", "`plants/fmu/core.py`"),
    ("see plants/fmu/deleted_plant.py for it", "plants/fmu/deleted_plant.py", "see plants/fmu/core.py for it"),
    ("`tests/test_bundle_requirements.py::test_gone`", "tests/test_bundle_requirements.py::test_gone",
     "`tests/test_bundle_requirements.py::test_an_entry_module_that_is_not_bundled_is_refused`"),
    ("`rise_cbf.plants.models.paper:NO_PLANT`", "rise_cbf.plants.models.paper:NO_PLANT", "`rise_cbf.plants.models.paper:PAPER_PLANT`"),
    ("`deleted_module.py`", "deleted_module.py", "`bundle.py`"),
    ("`rise_cbf.filter`", "rise_cbf.filter", "`rise_cbf.rise_cbf_filter.config`"),
    ("`c_loop.no_such_function`", "c_loop.no_such_function", "`c_loop.supports`"),
    ("[the engines](no_such_page.md)", "no_such_page.md", "[the engines](engines.md)"),
    ("[the engines](engines.md#no-such-heading)", "engines.md#no-such-heading",
     "[the engines](engines.md#the-three-engines)"),
    ("```sh\npython bench/no_such_script.py\n```", "bench/no_such_script.py",
     "```sh\npython bench/bench_step.py --out bench/written_by_it.json\n```"),
]


@pytest.mark.parametrize("text, stale, fixed", PLANTED, ids=[p[1] for p in PLANTED])
def test_a_planted_stale_reference_in_markdown_is_caught(checker, text, stale, fixed):
    found = checker.check_markup(PAGE.read_text(encoding="utf-8") + "\n" + text + "\n", PAGE)
    assert [f.reference for f in found] == [stale]
    assert checker.check_markup(PAGE.read_text(encoding="utf-8") + "\n" + fixed + "\n", PAGE) == []


def test_a_planted_stale_reference_in_a_docstring_is_caught(checker):
    stale = checker.check_markup("Written by :func:`stage` and :func:`no_such_function`, see "
                                 ":mod:`rise_cbf.harness.fmu_manifest` and ``rise_cbf.harness.build.bundle.read_manifest``.",
                                 BUNDLE, "rise_cbf.harness.build.bundle")
    assert [f.reference for f in stale] == ["no_such_function", "rise_cbf.harness.fmu_manifest"]


def test_a_planted_stale_reference_in_a_comment_and_in_c_is_caught(checker, tmp_path):
    source = tmp_path / "module.py"
    source.write_text('"""Uses :class:`~rise_cbf.plants.plant_model.PlantModel`."""\n'
                      "# written by rise_cbf.harness.fmu_manifest (see `plants/fmu/core.py`)\nx = 1\n")
    assert [(f.line, f.reference) for f in checker.check_python_file(source)] == [(2, "rise_cbf.harness.fmu_manifest")]
    c_file = tmp_path / "filter.c"
    c_file.write_text("/* Mirrors rise_cbf.rise_cbf_filter.safety_filter.SafetyFilter.step_lists */\n"
                      "// and rise_cbf.rise_cbf_filter.safety_filter.SafetyFilter.step_values\nint x;\n")
    assert [(f.line, f.reference) for f in checker.check_c_file(c_file)] == \
        [(1, "rise_cbf.rise_cbf_filter.safety_filter.SafetyFilter.step_lists")]


def test_a_module_moved_in_a_copy_of_the_tree_is_caught(tmp_path):
    """Move plants/fmu/core.py in a copy of the tree: every page, docstring and comment that
    names it (as a path or as a module) is reported, and nothing else."""
    for name in ("README.md", "docs", "harness", "fmu_src", "plants", "scenarios", "tests", "bench", "examples"):
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__", "*.png"))
        else:
            shutil.copy2(source, tmp_path / name)
    before, _ = split_known(Checker(Tree(tmp_path)).check_tree())
    assert before == [] or all(f.reference.endswith(".png") for f in before)
    (tmp_path / "plants" / "fmu" / "core.py").rename(tmp_path / "plants" / "fmu" / "plant_core.py")
    after, _ = split_known(Checker(Tree(tmp_path)).check_tree())
    moved = [f for f in after if not f.reference.endswith(".png")]
    assert moved and all("plants/fmu/core.py" in f.reference or "rise_cbf.plants.fmu.core" in f.reference
                         or f.reference.startswith("core.") for f in moved), moved
    files = {f.file for f in moved}
    assert {"docs/developers.md", "harness/build/plants.py"} <= files, files
