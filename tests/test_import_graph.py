"""The project's import graph: no circles, and every room imports only rooms below it.

Every import counts, module level or inside a function (a function-local import hides a
circle, it does not open it). The graph is read from the sources with ``ast``; nothing is
imported.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: top-level package or module -> the folder holding it
SOURCE_ROOTS = {"harness": ROOT, "plants": ROOT, "scenarios": ROOT,
                "rise_cbf_filter": ROOT / "fmu_src", "rise_cbf_fmu": ROOT / "fmu_src",
                "native_controller": ROOT / "fmu_src", "native_plant": ROOT / "fmu_src",
                "fmi_units": ROOT / "fmu_src", "fmi_guard": ROOT / "fmu_src", "fmi_namespace": ROOT / "fmu_src",
                "fmi_glue": ROOT / "fmu_src", "casadi_trace": ROOT / "fmu_src"}
FMI_LIBRARIES = {"fmpy", "pythonfmu", "pythonfmu3", "libcosimpy"}

#: The rooms, top to bottom: a room may import its own modules and any room on a lower floor.
FLOORS = [
    ["harness.cli"],
    ["harness.cross_check", "harness.sweep"],
    ["harness.runs"],
    ["harness.engines"],
    ["harness.build", "harness.ssp"],
    ["harness.fmi", "harness.training"],
    ["scenarios", "native_controller"],
    ["rise_cbf_fmu"],
    ["plants.fmu", "native_plant"],
    ["plants.models"],
    ["plants.plant_model"],
    ["plants.numeric_perturbation"],
    ["rise_cbf_filter", "fmi_namespace", "fmi_guard", "fmi_glue", "casadi_trace"],
    ["fmi_units"],
]
#: Packages that are only a name over their rooms: they import nothing.
UMBRELLAS = ("harness", "plants")


def _modules() -> dict[str, Path]:
    found = {}
    for top, base in SOURCE_ROOTS.items():
        path = base / top
        if path.with_suffix(".py").is_file():
            found[top] = path.with_suffix(".py")
            continue
        for file in sorted(path.rglob("*.py")):
            parts = list(file.relative_to(base).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = file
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
    return project, other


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
    assert "harness.runs.scenario_run" in GRAPH["harness.cli"][0]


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
        for target in edges - set(UMBRELLAS):  # ``import plants`` for its folder
            t_floor, t_room = _room(target)
            if t_room != room and t_floor <= floor:
                upward.append(f"{module} ({room}) -> {target} ({t_room})")
    assert upward == [], "imports up or sideways:\n" + "\n".join(sorted(upward))


@pytest.mark.parametrize("package", ["rise_cbf_filter", "plants.models", "plants.plant_model", "scenarios"])
def test_no_fmi_library_below_the_facades(package):
    users = sorted(m for m, (_, other) in GRAPH.items()
                   if (m == package or m.startswith(package + ".")) and other & FMI_LIBRARIES)
    assert users == [], f"{package} imports an FMI library in {users}"


def test_the_method_imports_nothing_of_the_project_above_it():
    for module, (edges, _) in GRAPH.items():
        if module.startswith("rise_cbf_filter"):
            assert all(t.startswith("rise_cbf_filter") or t == "fmi_units" for t in edges), (module, edges)


def test_the_plants_know_nothing_of_the_controller():
    # a plant FMU bundles ``plants`` alone: no method, no facades, no scenarios, no harness
    above = sorted((m, t) for m, (edges, _) in GRAPH.items() if m.startswith("plants")
                   for t in edges if not (t.startswith("plants") or t in ("fmi_units", "fmi_guard")))
    assert above == []
