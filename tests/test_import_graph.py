"""The project's import graph: no circles, and every room imports only rooms below it;
and imports stay at module level, except the few this file lists with their reasons.

Every import counts, module level or inside a function (a function-local import hides a
circle, it does not open it), and so does a module named in a dispatch table that is
imported by name (:data:`DISPATCH_TABLES`). The graph is read from the sources with
``ast``; nothing is imported.
"""
from __future__ import annotations

import ast
import collections
import io
import textwrap
import tokenize
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The one top-level package and its parts mapped from the source folders (pyproject's package-dir)
PACKAGE_FOLDERS = {"rise_cbf": ROOT / "fmu_src", "rise_cbf.harness": ROOT / "harness",
                   "rise_cbf.plants": ROOT / "plants", "rise_cbf.scenarios": ROOT / "scenarios"}
#: What the parts were called when each was a top-level package: none of them may be imported.
OLD_TOP_LEVEL_NAMES = {"harness", "plants", "scenarios", "rise_cbf_filter", "rise_cbf_fmu", "native_controller",
                       "native_plant", "fmi_glue", "fmi_units", "fmi_guard", "fmi_namespace", "casadi_trace"}
FMI_LIBRARIES = {"fmpy", "pythonfmu", "pythonfmu3", "libcosimpy", "ecospy"}

#: The rooms, top to bottom: a room may import its own modules and any room on a lower floor.
FLOORS = [
    ["rise_cbf.harness.cli"],
    ["rise_cbf.harness.commands", "rise_cbf.harness.cross_check", "rise_cbf.harness.sweep"],
    ["rise_cbf.harness.runs"],
    ["rise_cbf.harness.engines"],
    ["rise_cbf.harness.build", "rise_cbf.harness.ssp"],
    ["rise_cbf.harness.fmi", "rise_cbf.harness.training"],
    ["rise_cbf.scenarios", "rise_cbf.native_controller"],
    ["rise_cbf.rise_cbf_fmu"],
    ["rise_cbf.plants.fmu", "rise_cbf.native_plant"],
    ["rise_cbf.plants.models"],
    ["rise_cbf.plants.plant_model"],
    ["rise_cbf.plants.numeric_perturbation"],
    ["rise_cbf.rise_cbf_filter", "rise_cbf.fmi_namespace", "rise_cbf.fmi_guard", "rise_cbf.fmi_glue",
     "rise_cbf.casadi_trace"],
    ["rise_cbf.fmi_units"],
]
#: Packages that are only a name over their rooms: they import nothing.
UMBRELLAS = ("rise_cbf", "rise_cbf.harness", "rise_cbf.plants")
#: module -> the name of its dict of project modules it imports by name (``importlib``), one per command.
DISPATCH_TABLES = {"rise_cbf.harness.cli": "COMMANDS"}


def _modules() -> dict[str, Path]:
    found = {}
    for package, folder in PACKAGE_FOLDERS.items():
        for file in sorted(folder.rglob("*.py")):
            parts = list(file.relative_to(folder).with_suffix("").parts)
            if any(p.endswith(".egg-info") or p == "__pycache__" for p in parts):
                continue
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join([package, *parts])] = file
    return found


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The project module ``name`` names (a module, or the package holding an imported name)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str, file: Path) -> tuple[set[str], set[str]]:
    """(project modules, other top-level names) that ``module`` imports anywhere."""
    tree = ast.parse(file.read_text(encoding="utf-8"))
    package = module if file.name == "__init__.py" else module.rpartition(".")[0]
    project, other = set(), set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names = [f"{base}.{alias.name}" for alias in node.names] + [base]
        for name in names:
            target = _resolve(name)
            if target is not None and target != module:
                project.add(target)
            elif target is None:
                other.add(name.split(".")[0])
    for name in _dispatch_table(tree, DISPATCH_TABLES.get(module)):
        target = _resolve(name)
        if target is None:
            raise AssertionError(f"{module}.{DISPATCH_TABLES[module]}: {name!r} is no module of the project")
        project.add(target)
    return project, other


def _dispatch_table(tree: ast.Module, name: str | None) -> list[str]:
    """The module names (string values) of the module-level dict ``name`` (none without a name)."""
    if name is None:
        return []
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return [v.value for v in node.value.values]
    raise AssertionError(f"no module-level {name} = {{...}} found")


GRAPH = {m: _imports(m, f) for m, f in MODULES.items()}


def _room(module: str) -> tuple[int, str]:
    best = None
    for floor, rooms in enumerate(FLOORS):
        for room in rooms:
            if (module == room or module.startswith(room + ".")) and (best is None or len(room) > len(best[1])):
                best = (floor, room)
    if best is None:
        raise AssertionError(f"{module}: in no room of FLOORS (add it)")
    return best


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_is_read():
    assert len(MODULES) > 80
    assert "rise_cbf.harness.runs.scenario_run" in GRAPH["rise_cbf.harness.commands.run"][0]
    # the commands the CLI imports by name, at dispatch, are edges of the graph too
    commands = {"rise_cbf.harness.commands.run", "rise_cbf.harness.sweep.command", "rise_cbf.harness.training.secondary_model"}
    assert commands <= GRAPH["rise_cbf.harness.cli"][0]


def test_no_import_circles():
    cycles = _cycles({m: edges for m, (edges, _) in GRAPH.items()})
    assert cycles == [], f"import circles: {cycles}"


def test_the_circle_finder_finds_a_circle():
    # negative control: a planted circle a -> b -> c -> a beside an acyclic d -> a
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_imports_only_go_down():
    upward = []
    for module, (edges, _) in GRAPH.items():
        if module in UMBRELLAS:
            assert edges == set(), f"{module}/__init__.py imports {edges}: keep it a bare package"
            continue
        floor, room = _room(module)
        for target in edges - set(UMBRELLAS):  # ``from rise_cbf import plants`` for its folder
            t_floor, t_room = _room(target)
            if t_room != room and t_floor <= floor:
                upward.append(f"{module} ({room}) -> {target} ({t_room})")
    assert upward == [], "imports up or sideways:\n" + "\n".join(sorted(upward))


@pytest.mark.parametrize("package", ["rise_cbf.rise_cbf_filter", "rise_cbf.plants.models", "rise_cbf.plants.plant_model",
                                     "rise_cbf.scenarios"])
def test_no_fmi_library_below_the_facades(package):
    users = sorted(m for m, (_, other) in GRAPH.items()
                   if (m == package or m.startswith(package + ".")) and other & FMI_LIBRARIES)
    assert users == [], f"{package} imports an FMI library in {users}"


def test_the_method_imports_nothing_of_the_project_above_it():
    for module, (edges, _) in GRAPH.items():
        if module.startswith("rise_cbf.rise_cbf_filter"):
            assert all(t.startswith("rise_cbf.rise_cbf_filter") or t == "rise_cbf.fmi_units" for t in edges), \
                (module, edges)


def test_the_plants_know_nothing_of_the_controller():
    # a plant FMU bundles ``rise_cbf.plants`` alone: no method, no facades, no scenarios, no harness
    above = sorted((m, t) for m, (edges, _) in GRAPH.items() if m.startswith("rise_cbf.plants")
                   for t in edges if not (t.startswith("rise_cbf.plants") or t in ("rise_cbf.fmi_units",
                                                                                  "rise_cbf.fmi_guard")))
    assert above == []


def _old_names(other: set) -> set:
    return other & OLD_TOP_LEVEL_NAMES


def test_one_top_level_package_is_imported():
    old = sorted((m, n) for m, (_, other) in GRAPH.items() for n in _old_names(other))
    assert old == [], f"imports of a name that is no longer top level (use rise_cbf.<name>): {old}"


def test_an_old_top_level_import_is_found():
    # negative control: a planted module that imports the harness by its old top-level name
    tree = ast.parse("import harness.cli\nfrom plants.models import robot\nfrom rise_cbf import plants\n")
    found = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    found |= {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert _old_names(found) == {"harness", "plants"}


def test_one_top_level_package_is_installed():
    import tomllib  # noqa: PLC0415 -- test-only, Python 3.11's standard library
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    packages = tool["packages"]
    assert {p.split(".")[0] for p in packages} == {"rise_cbf"}, packages
    assert "py-modules" not in tool
    # every package of the source folders is listed, so the wheel holds them all
    assert sorted(m for m, f in MODULES.items() if f.name == "__init__.py") == sorted(packages)
    assert "rise_cbf.harness.commands" in packages  # the check sees the subpackages (not an empty list)
    assert {k: ROOT / v for k, v in tool["package-dir"].items()} == PACKAGE_FOLDERS


# --------------------------------------------------------------------------- function-local imports
#
# The rule: an import goes at the top of its module. Inside a function only for an optional
# dependency (not installed everywhere: an extra, a platform's module, a package an FMU's host
# may lack) or for a measured start-up cost, each with a reason comment on the import or on
# the line above its block of imports.

#: Non-test code, as the rule counts it.
CODE_FOLDERS = ("harness", "plants", "fmu_src", "scenarios")
#: Whole-tree target.
MAX_LOCAL_IMPORTS = 40
#: Top-level packages that are optional dependencies: they may be imported inside a function anywhere.
OPTIONAL_DEPENDENCIES = {
    "torch": "the [train] extra: only training the secondary model needs it",
    "casadi": "the [native] extra: only the native builds trace descriptions with it",
    "libcosimpy": "only the libcosim engine loads it",
    "ecospy": "only the ecos engine loads it (its library needs Debian's libtbb12)",
    "daqp": "a dependency, but optional in an FMU's host (whose documented requirements are numpy, scipy, osqp)",
    "pandas": "not a dependency: the sweep writes its Parquet file when pandas and pyarrow are there",
    "pyarrow": "not a dependency (pandas' Parquet engine, see pandas)",
}
#: (file, imported module) -> why it is imported inside a function (once in that file).
LOCAL_IMPORTS = {
    ("fmu_src/fmi_guard.py", "pythonfmu"): "an FMI 2 FMU bundles pythonfmu and not pythonfmu3",
    ("fmu_src/fmi_guard.py", "pythonfmu.enums"): "an FMI 2 FMU bundles pythonfmu and not pythonfmu3",
    ("fmu_src/fmi_guard.py", "pythonfmu3"): "an FMI 3 FMU bundles pythonfmu3 and not pythonfmu",
    ("fmu_src/rise_cbf_filter/feasibility.py", "scipy.optimize"):
        "start-up: about 0.6 s in every controller FMU, which never validates a description",
    ("harness/runs/plot_style.py", "matplotlib"): "start-up: pyplot costs about 0.9 s, needed at the first plot only",
    ("harness/runs/plot_style.py", "matplotlib.pyplot"): "start-up (see matplotlib); after the backend is chosen",
    ("harness/engines/integration.py", "fmpy.sundials"):
        "platform: fmpy ships SUNDIALS for x86_64 Linux and Windows and macOS only (RK4 runs everywhere)",
    ("harness/build/file_lock.py", "msvcrt"): "platform: Windows only",
    ("harness/build/file_lock.py", "fcntl"): "platform: POSIX only",
    ("harness/fmi/fmi2_instance.py", "fmpy.logging"):
        "platform: loads fmpy's logger binary, which ships for darwin64, linux64, win32 and win64 only",
    ("harness/sweep/run.py", "resource"): "platform: POSIX only",
    ("harness/sweep/command.py", "rise_cbf.harness.sweep.run"):
        "start-up: dask.distributed costs about 0.5 s, loaded once the sweep's specification is accepted",
    ("harness/sweep/security.py", "distributed"): "start-up (see harness/sweep/command.py): a tls:// scheduler only",
}
#: Files held by other branches when the rule came in: their function-local imports, counted
#: (the comment check skips them). Fold them when merging and lower these counts; the goal is none.
OTHER_BRANCHES = {}


@dataclass(frozen=True)
class LocalImport:
    """One import statement inside a function (``module``: each imported name's module)."""
    path: str
    line: int
    module: str
    commented: bool


def _comment_lines(source: str) -> set[int]:
    """Line numbers that hold a ``#`` comment (outside strings)."""
    return {tok.start[0] for tok in tokenize.generate_tokens(io.StringIO(source).readline)
            if tok.type == tokenize.COMMENT}


def local_imports_of(source: str, path: str) -> list[LocalImport]:
    """Every import statement inside a function or lambda of ``source``; ``commented`` when a
    comment is on one of its lines, on another import of its block (the run of import
    statements it belongs to) or on the line just above that block."""
    tree = ast.parse(source)
    comments = _comment_lines(source)
    found = []

    def visit(node, in_function: bool):
        body = [getattr(node, field, None) for field in ("body", "orelse", "finalbody", "handlers")]
        statements = [s for block in body if isinstance(block, list) for s in block]
        for i, child in enumerate(statements):
            if in_function and isinstance(child, (ast.Import, ast.ImportFrom)):
                first = last = i
                while first > 0 and isinstance(statements[first - 1], (ast.Import, ast.ImportFrom)):
                    first -= 1
                while last + 1 < len(statements) and isinstance(statements[last + 1], (ast.Import, ast.ImportFrom)):
                    last += 1
                lines = range(statements[first].lineno - 1, statements[last].end_lineno + 1)
                names = [a.name for a in child.names] if isinstance(child, ast.Import) else \
                    ["." * child.level + (child.module or "")]
                found.extend(LocalImport(path, child.lineno, n, bool(comments & set(lines))) for n in names)
        for child in ast.iter_child_nodes(node):
            visit(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    visit(tree, False)
    return found


def local_imports(root: Path = ROOT, folders=CODE_FOLDERS) -> list[LocalImport]:
    found = []
    for folder in folders:
        for file in sorted((root / folder).rglob("*.py")):
            found += local_imports_of(file.read_text(encoding="utf-8"), file.relative_to(root).as_posix())
    return found


def not_allowed(found: list[LocalImport]) -> list[str]:
    """What breaks the rule (outside OTHER_BRANCHES): an import neither optional nor listed, a
    listed one twice, one without a reason comment."""
    problems = []
    listed = collections.Counter()
    for imp in found:
        if imp.path in OTHER_BRANCHES:
            continue
        where = f"{imp.path}:{imp.line}: import of {imp.module}"
        if imp.module.split(".")[0] in OPTIONAL_DEPENDENCIES:
            pass
        elif (imp.path, imp.module) in LOCAL_IMPORTS:
            listed[imp.path, imp.module] += 1
            if listed[imp.path, imp.module] > 1:
                problems.append(f"{where} again (LOCAL_IMPORTS allows it once in this file)")
        else:
            problems.append(f"{where} inside a function: move it to the top of the module (or, for an optional "
                            "dependency or a measured start-up cost, list it with its reason)")
        if not imp.commented:
            problems.append(f"{where} inside a function without a comment saying why")
    return problems


LOCAL = local_imports()


def test_function_local_imports_are_optional_dependencies_or_listed_with_a_reason():
    assert not_allowed(LOCAL) == []


def test_the_other_branches_files_hold_what_is_counted():
    per_file = collections.Counter(imp.path for imp in LOCAL if imp.path in OTHER_BRANCHES)
    assert dict(per_file) == OTHER_BRANCHES, "fold them, then lower OTHER_BRANCHES (the goal is none)"


def test_function_local_imports_stay_under_the_target():
    # the whole tree once OTHER_BRANCHES is empty
    ours = [imp for imp in LOCAL if imp.path not in OTHER_BRANCHES]
    assert len(ours) <= MAX_LOCAL_IMPORTS, [f"{i.path}:{i.line} {i.module}" for i in ours]
    assert set(LOCAL_IMPORTS) <= {(i.path, i.module) for i in ours}, "LOCAL_IMPORTS lists imports that are gone"


def test_the_counter_finds_a_planted_local_import(tmp_path):
    # negative control: a module with a top-level import, a function-local one in a method and
    # a nested function, an optional dependency with and without a reason
    planted = tmp_path / "harness" / "planted.py"
    planted.parent.mkdir()
    planted.write_text(textwrap.dedent('''\
        import json


        class Thing:
            def method(self):
                import csv
                return csv, json


        def outer():
            def inner():
                from pathlib import Path
                return Path
            import torch  # optional dependency: training only
            import casadi
            return inner, torch, casadi
        '''))
    found = local_imports(tmp_path, ("harness",))
    assert [(i.line, i.module, i.commented) for i in found] == [
        (6, "csv", False), (14, "torch", True), (15, "casadi", True), (12, "pathlib", False)]
    problems = not_allowed(found)
    assert any("planted.py:6: import of csv inside a function: move it" in p for p in problems), problems
    assert any("planted.py:12: import of pathlib inside a function: move it" in p for p in problems), problems
    assert not any("torch" in p or "casadi" in p for p in problems), problems  # the block's comment covers casadi
    lone = local_imports_of("def f():\n    x = 1\n    import torch\n    return x, torch\n", "harness/lone.py")
    assert not_allowed(lone) == ["harness/lone.py:3: import of torch inside a function without a comment saying why"]
