"""The names and paths that the project's prose refers to, and whether each resolves.

Read by ``tests/test_references.py``, in the manner of python-control's docstring test: every
module, function, class and file that a docs page, the README, a docstring or a comment of the
project names must exist in the tree as it is. Nothing is imported: modules are found as files
and their names read with ``ast``, so the check needs no optional dependency and runs no code.

What counts as a reference
--------------------------
* **In Markdown** (every ``*.md`` of the repository): in inline code and in Sphinx-style roles,
  every dotted name (``rise_cbf.harness.build.bundle``, ``SafetyFilter.step_values``), ``module:ATTR``
  (``rise_cbf.plants.models.paper:PAPER_PLANT``), file name with a source extension (``config.py``), path
  (``plants/fmu/core.py``) and pytest node (``tests/test_references.py::test_the_tree_has_no_stale_reference``). A dotted name must be
  ours (its first part one of our packages, modules, classes or module names) or start with a
  name listed in :data:`EXTERNAL` (stdlib modules are external by rule). Outside inline code,
  in prose and code blocks: dotted names that start with one of our top-level packages, and
  paths that start with a folder of the repository (or of the page's own folder), except the
  value of an output option (``--out results``). Links ``[text](engines.md#the-three-engines)``
  must name an existing file and, for a Markdown target, a heading.
* **In Python** (our packages, ``tests/``, ``bench/``, ``examples/``, ``docs/``): docstrings as Markdown
  (``double backticks`` and ``:role:`target``` are inline code; a role's bare name must be defined
  in the module, in its classes or anywhere in the project), comments as prose, and inline code
  in comments as inline code.
* **In C** (``*.c``, ``*.h`` under ``fmu_src/``): comments as prose.

A name written in capitals (``DESC.py``, ``OUT/ssp``, ``SCENARIO.name``) is a placeholder, and
``<...>``, ``{...}`` and ``*`` in a path are wildcards. Anything else that does not resolve is
either a stale reference or belongs in :data:`EXTERNAL` / :data:`NOT_OURS` with its reason.
"""
from __future__ import annotations

import ast
import glob
import io
import re
import sys
import tokenize
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Iterable, Optional

ROOT = Path(__file__).resolve().parents[1]
#: Our one top-level package and its parts, by source folder (pyproject's ``package-dir``).
PACKAGE_FOLDERS = {"rise_cbf": "fmu_src", "rise_cbf.harness": "harness", "rise_cbf.plants": "plants",
                   "rise_cbf.scenarios": "scenarios"}
#: The folders a relative file path in the text may start from, besides the file's own.
SOURCE_FOLDERS = (".", "fmu_src")
#: Folders whose Python files are scanned besides our packages (not packages themselves).
SCRIPT_FOLDERS = ("tests", "bench", "examples", "docs")
#: Folders never walked for Markdown or sources.
SKIPPED_PARTS = {".git", ".venv", "venv", "__pycache__", "node_modules", ".pytest_cache", ".hypothesis"}

#: First parts of dotted names that are not ours (other projects, instances named in the text),
#: with why they appear.
EXTERNAL = {
    "np": "numpy, imported as np",
    "numpy": "the numeric library of the method",
    "scipy": "linear algebra of the description checks",
    "osqp": "the QP solver",
    "daqp": "the exact active-set QP fallback",
    "fmpy": "the FMI importer of the harness",
    "pythonfmu": "the FMI 2 exporter",
    "pythonfmu3": "the FMI 3 exporter",
    "libcosimpy": "libcosim's Python binding",
    "ecospy": "ecos' Python binding",
    "casadi": "the tracer of the native controller",
    "ca": "casadi, imported as ca",
    "torch": "the trainer of the secondary model",
    "nn": "torch.nn",
    "control": "python-control, of the linear scenario",
    "dask": "the sweep's scheduler",
    "distributed": "dask.distributed",
    "pytest": "the test runner",
    "hypothesis": "the property tests",
    "matplotlib": "the plots",
    "plt": "matplotlib.pyplot, imported as plt",
    "filelock": "a dependency of the test tools",
    "setuptools": "the packaging tool",
    "importlib_metadata": "the backport of importlib.metadata",
    "self": "an instance attribute in the text of a method",
    # instances and SSP components named in the text by what they are
    "plant": "an SSP component's variable (plant.x) or a plant model's attribute",
    "controller": "an SSP component's variable (controller.u)",
    "tracker": "an SSP component's variable (tracker.u_nom)",
    "measured": "an SSP component's variable (measured.p1)",
    "model": "a plant model's attribute (model.x0)",
    "settings": "a settings object's field",
    "options": "a RunOptions' field",
    "src": "the source end of a connection (src.src_var)",
    "dst": "the destination end of a connection (dst.dst_var)",
    "owner": "the object a port reads (owner.attribute)",
    "robot": "a scenario's parameter in --vary (robot.k_p)",
    "cls": "a class attribute in the text of a class method",
    "org": "part of a web address or a Java-style name (org.fmi-standard)",
    "com": "part of a web address",
    "e": "the abbreviation e.g.",
    "i": "the abbreviation i.e.",
}

#: Names that look like ours but are not, with why they appear.
NOT_OURS = {
    "FMU2Slave": "fmpy.fmi2.FMU2Slave",
    "FMU3Slave": "fmpy.fmi3.FMU3Slave",
    "FMU3Model": "fmpy.fmi3.FMU3Model",
    "FmuBuilder": "pythonfmu's builder",
    "Fmi2Slave": "pythonfmu's slave base class",
    "Fmi3SlaveBase": "pythonfmu3's slave base class",
    "CosineAnnealingLR": "torch.optim.lr_scheduler",
    "DaeBuilder": "casadi's DaeBuilder",
}

#: Whole references that are not in the tree on purpose, with why.
HYPOTHETICAL = {
    "module.path": "the form of a model reference, 'module.path:ATTRIBUTE'",
    "my_plant": "a user's own module in an example",
    "my_package": "a user's own package in an example",
    "mine.py": "a user's own description in an example",
    "system_description.py": "the name a controller FMU gives its description in resources/",
    "slavemodule.txt": "pythonfmu's file in resources/",
    "model.h": "generated by the native controller's build",
    "sysglue.c": "generated by the native controller's build",
    "tracker.h": "generated by the native tracker's build",
    "fg_identity.h": "generated by every native build: the build's GUID in sources/ (harness/build/native_platforms.py)",
    "m.s": "a unit (m.s-1), not a name",
    "a.b": "an import in the abstract (import a.b)",
    "package.module": "the form of a class reference, 'package.module:Class'",
}

#: References in one file that do not resolve on purpose: (file, reference) -> why. Each entry
#: must still be needed (tests/test_references.py fails on an entry that matches nothing).
KNOWN = {
    ("tests/test_paper_pipeline.py", "rise_cbf.harness.evaluate"):
        "the paper's former evaluator, named as what the stored reference was recorded with",
    ("bench/bench_step_instructions.py", "plants.paper_system"):
        "the module of before issue 13, which the script still accepts",
    ("docs/developers.md",
     "test_paper_pipeline.py::test_negative_control_another_coupling_changes_the_record"):
        "the 'before' column of the 30 slowest tests names the tests of that run",
    ("harness/build/model_annotations.py", "rise_cbf.plants.fmu.fmi2_plant.variable_annotations"):
        "the parameter helper's file (issue 19, branch i19-params): rise_cbf.plants.fmu.core.variable_annotations; "
        "drop this entry at the merge",
}

#: Options of a command whose value is a file the command writes (not in the tree).
OUTPUT_OPTIONS = ("--out", "--json", "--csv", "--output", "-o", ">")

#: Extensions of files a bare name (``config.py``) refers to in the tree.
SOURCE_EXTENSIONS = (".py", ".c", ".h", ".md")
#: Extensions that make a dotted token a file name, not a Python name.
FILE_EXTENSIONS = {"py", "pyc", "c", "h", "md", "json", "jsonl", "csv", "npz", "npy", "png", "svg", "txt",
                   "fmu", "ssp", "ssd", "xml", "so", "dll", "dylib", "toml", "cfg", "ini", "sh", "yml",
                   "yaml", "html", "zip", "log", "gz", "tar", "whl", "lock", "pkl", "o", "a", "exe", "pdf",
                   "parquet", "pem", "key", "crt", "csr", "opt"}

_ROLE = re.compile(r":(?:py:)?(?:mod|func|class|meth|attr|data|obj|exc|const):`~?([^`<>]+?)`")
_CODE = re.compile(r"``([^`\n]+?)``|`([^`\n]+?)`")
_FENCE = re.compile(r"^( {0,3})(```|~~~).*?^\1\2[ \t]*$", re.S | re.M)
_LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(([^()\s]+)\)")
_PATH = re.compile(r"(?<![\w./<>{}*~-])((?:\.{1,2}/)?[\w.<>{}*-]+(?:/[\w.<>{}*-]*)+(?:::[\w\[\].-]+)?)")
_DOTTED = re.compile(r"(?<![\w./<>{}*@-])([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)(?::([A-Za-z_]\w*))?(?![\w/<{-])")
_NODE = re.compile(r"(?<![\w./-])([\w.-]+\.py)::([\w\[\].-]+)")
_FILENAME = re.compile(r"(?<![\w./<>{}*-])([\w-]+(?:\.[\w-]+)*\.(?:py|c|h|md))(?![\w/-])")


@dataclass(frozen=True)
class Finding:
    """One reference that does not resolve."""

    file: str
    line: int
    reference: str
    why: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.reference!r}: {self.why}"


# --- the tree's names, read with ast -------------------------------------------------------

@dataclass
class ClassInfo:
    name: str
    module: str
    members: dict = field(default_factory=dict)   # name -> ClassInfo (nested class) or None
    bases: tuple = ()


@dataclass
class ModuleInfo:
    name: str
    path: Path
    names: dict = field(default_factory=dict)     # name -> ClassInfo, or "import:<dotted>", or None
    dynamic: bool = False                         # defines a module __getattr__


def _bound_names(target: ast.AST) -> Iterable[str]:
    if isinstance(target, ast.Name):
        yield target.id
    elif isinstance(target, (ast.Tuple, ast.List)):
        for element in target.elts:
            yield from _bound_names(element)
    elif isinstance(target, ast.Starred):
        yield from _bound_names(target.value)


def _assigned_names(statement: ast.stmt) -> Iterable[str]:
    """The names an assignment statement binds (none for other statements)."""
    if isinstance(statement, ast.Assign):
        for target in statement.targets:
            yield from _bound_names(target)
    elif isinstance(statement, ast.AnnAssign):
        yield from _bound_names(statement.target)


def _instance_attributes(node: ast.AST) -> Iterable[str]:
    """Names assigned as ``self.<name>`` or ``cls.<name>`` anywhere in a method."""
    for sub in ast.walk(node):
        targets = []
        if isinstance(sub, ast.Assign):
            targets = sub.targets
        elif isinstance(sub, (ast.AnnAssign, ast.AugAssign)):
            targets = [sub.target]
        for target in targets:
            for element in ast.walk(target):
                if (isinstance(element, ast.Attribute) and isinstance(element.value, ast.Name)
                        and element.value.id in ("self", "cls")):
                    yield element.attr


def _class_info(node: ast.ClassDef, module: str) -> ClassInfo:
    info = ClassInfo(node.name, module, bases=tuple(ast.unparse(b) for b in node.bases))
    for statement in _flatten(node.body):
        if isinstance(statement, ast.ClassDef):
            info.members[statement.name] = _class_info(statement, module)
        elif isinstance(statement, (ast.FunctionDef, ast.AsyncFunctionDef)):
            info.members[statement.name] = None
            for name in _instance_attributes(statement):
                info.members.setdefault(name, None)
        for name in _assigned_names(statement):
            info.members[name] = None
    return info


def _flatten(body: list) -> Iterable[ast.stmt]:
    """The statements of a body, with those inside if/try/with/for blocks."""
    for statement in body:
        yield statement
        if isinstance(statement, (ast.If, ast.For, ast.While, ast.With, ast.Try)):
            for part in ("body", "orelse", "finalbody"):
                yield from _flatten(getattr(statement, part, []))
            for handler in getattr(statement, "handlers", []):
                yield from _flatten(handler.body)


def _package_of(module: str, path: Path) -> str:
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def _module_info(name: str, path: Path) -> ModuleInfo:
    info = ModuleInfo(name, path)
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    except (SyntaxError, UnicodeDecodeError):
        return info
    package = _package_of(name, path)
    for statement in _flatten(tree.body):
        if isinstance(statement, ast.ClassDef):
            info.names[statement.name] = _class_info(statement, name)
        elif isinstance(statement, (ast.FunctionDef, ast.AsyncFunctionDef)):
            info.names[statement.name] = None
            info.dynamic |= statement.name == "__getattr__"
        elif isinstance(statement, (ast.Assign, ast.AnnAssign)):
            for bound in _assigned_names(statement):
                info.names[bound] = None
        elif isinstance(statement, ast.Import):
            for alias in statement.names:
                if alias.asname:
                    info.names[alias.asname] = f"import:{alias.name}"
                else:
                    info.names[alias.name.partition(".")[0]] = f"import:{alias.name.partition('.')[0]}"
        elif isinstance(statement, ast.ImportFrom):
            base = statement.module or ""
            if statement.level:
                anchor = package.split(".")[: len(package.split(".")) - statement.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            for alias in statement.names:
                if alias.name != "*":
                    info.names[alias.asname or alias.name] = f"import:{base}.{alias.name}"
    return info


class Tree:
    """The repository's modules, classes, files and Markdown headings."""

    def __init__(self, root: Path = ROOT):
        self.root = Path(root).resolve()
        self.source_roots = tuple((self.root / folder).resolve() for folder in SOURCE_FOLDERS)
        self._anchors = {}

    # -- files

    def walk(self, pattern: str) -> list:
        """Files under the root matching a glob pattern, outside :data:`SKIPPED_PARTS`."""
        return sorted(p for p in self.root.glob(pattern)
                      if p.is_file() and not SKIPPED_PARTS.intersection(p.relative_to(self.root).parts))

    @cached_property
    def files_by_name(self) -> dict:
        found = {}
        for path in self.walk("**/*"):
            if path.suffix in SOURCE_EXTENSIONS:
                found.setdefault(path.name, []).append(path)
        return found

    # -- modules

    @cached_property
    def modules(self) -> dict:
        """Dotted name -> file of every module of our packages (and of the top-level modules)."""
        found = {}
        for package, folder in PACKAGE_FOLDERS.items():
            base = self.root / folder
            for file in sorted(base.rglob("*.py")):
                parts = list(file.relative_to(base).with_suffix("").parts)
                if SKIPPED_PARTS.intersection(parts) or any(p.endswith(".egg-info") for p in parts):
                    continue
                if parts[-1] == "__init__":
                    parts.pop()
                found.setdefault(".".join([package, *parts]), file)
        for folder in SCRIPT_FOLDERS:  # scripts and test helpers, named by their path
            for file in self.walk(f"{folder}/**/*.py"):
                parts = list(file.relative_to(self.root).with_suffix("").parts)
                if parts[-1] == "__init__":
                    parts.pop()
                found.setdefault(".".join(parts), file)
        return found

    @cached_property
    def top_levels(self) -> set:
        return {name.partition(".")[0] for name in self.modules}

    @cached_property
    def module_infos(self) -> dict:
        return {name: _module_info(name, path) for name, path in self.modules.items()}

    @cached_property
    def by_basename(self) -> dict:
        found = {}
        for name in self.modules:
            found.setdefault(name.rpartition(".")[2], []).append(name)
        return found

    @cached_property
    def classes(self) -> dict:
        """Class name -> [ClassInfo] over every module (nested classes included)."""
        found = {}

        def add(info: ClassInfo):
            found.setdefault(info.name, []).append(info)
            for member in info.members.values():
                if isinstance(member, ClassInfo):
                    add(member)
        for module in self.module_infos.values():
            for value in module.names.values():
                if isinstance(value, ClassInfo) and value.module == module.name:
                    add(value)
        return found

    @cached_property
    def member_names(self) -> set:
        """Every name defined in a class of ours."""
        return {name for infos in self.classes.values() for info in infos for name in info.members}

    @cached_property
    def defined_names(self) -> set:
        """Every name defined at the top level of a module or in a class, anywhere."""
        names = set()
        for module in self.module_infos.values():
            names.update(k for k, v in module.names.items() if not (isinstance(v, str)))
        for infos in self.classes.values():
            for info in infos:
                names.update(info.members)
        return names

    def script_module(self, path: Path) -> Optional[str]:
        """The dotted name a file of ours is imported as (None for a script)."""
        for name, file in self.modules.items():
            if file == path:
                return name
        return None

    # -- resolution

    def resolve(self, dotted: str, attribute: Optional[str] = None) -> Optional[str]:
        """None if ``dotted`` (and ``module:attribute``) is ours and exists, else why not."""
        parts = dotted.split(".")
        if attribute is not None:
            if dotted not in self.modules:
                return f"no module {dotted} in the tree"
            return self._attributes(dotted, [attribute])
        if parts[0] in self.top_levels:
            for k in range(len(parts), 0, -1):
                module = ".".join(parts[:k])
                if module in self.modules:
                    return self._attributes(module, parts[k:])
            return f"no module {parts[0]} in the tree"
        if parts[0] in self.classes:
            whys = [self._members(info, parts[1:]) for info in self.classes[parts[0]]]
            return None if None in whys else whys[0]
        if parts[0] in self.by_basename:
            whys = [self._attributes(module, parts[1:]) for module in self.by_basename[parts[0]]]
            # ``scenario.name``, ``master.run``: a variable named like a module, whose attribute
            # is a member of one of our classes
            if None in whys or (len(parts) == 2 and parts[1] in self.member_names):
                return None
            return whys[0]
        return "not a name of ours, and not a known name of another project"

    def _attributes(self, module: str, rest: list, depth: int = 0) -> Optional[str]:
        if not rest:
            return None
        info = self.module_infos[module]
        head, tail = rest[0], rest[1:]
        if head not in info.names:
            sub = f"{module}.{head}"
            if sub in self.modules:
                return self._attributes(sub, tail, depth)
            return None if info.dynamic else f"{module} has no {head}"
        value = info.names[head]
        if isinstance(value, ClassInfo):
            return self._members(value, tail)
        if isinstance(value, str) and depth < 8:  # imported: follow it when it is ours
            target = value.partition(":")[2]
            if target.partition(".")[0] in self.top_levels:
                return self._follow(target, tail, depth + 1)
        return None  # a function or a value: its attributes are not followed

    def _follow(self, target: str, tail: list, depth: int) -> Optional[str]:
        """An imported name: resolved where it comes from."""
        parts = target.split(".")
        for k in range(len(parts), 0, -1):
            module = ".".join(parts[:k])
            if module in self.modules:
                return self._attributes(module, parts[k:] + tail, depth)
        return f"imported from {target}, which is not in the tree"

    def _members(self, info: ClassInfo, rest: list, depth: int = 0) -> Optional[str]:
        if not rest:
            return None
        head, tail = rest[0], rest[1:]
        if head in info.members:
            member = info.members[head]
            return self._members(member, tail) if isinstance(member, ClassInfo) else None
        external_base = False
        for base in info.bases:
            name = base.partition("[")[0].rpartition(".")[2]
            if name in self.classes and depth < 8:
                if any(self._members(b, rest, depth + 1) is None for b in self.classes[name]):
                    return None
            elif name not in ("object", "Protocol", "ABC"):
                external_base = True
        # attributes of another project's base class (Exception, NamedTuple, Fmi2Slave) are not read
        return None if external_base else f"{info.module}.{info.name} has no {head}"

    def resolve_bare(self, name: str, module: Optional[str]) -> Optional[str]:
        """A role's bare name: defined in the module, in its classes, or anywhere in the project."""
        if module is not None:
            info = self.module_infos.get(module)
            if info is not None:
                if name in info.names:
                    return None
                if any(isinstance(v, ClassInfo) and name in v.members for v in info.names.values()):
                    return None
        if name in self.defined_names or name in self.classes or name in self.modules or name in self.by_basename:
            return None
        if name in sys.stdlib_module_names or name in EXTERNAL or name in NOT_OURS:
            return None
        return f"no {name} defined in the project"

    # -- paths

    def path_exists(self, path: str, base: Path) -> Optional[bool]:
        """Whether a path names something in the tree (None when it is not a path into the tree)."""
        path = path.split("::")[0].split("#")[0].rstrip("/.,:;")
        if not path:
            return None
        first = path.split("/")[0]
        candidates = [r for r in (base, *self.source_roots) if (r / first).exists()]
        if not candidates:
            return None
        pattern = re.sub(r"<[^>/]*>|\{[^}/]*\}|\[[^\]/]*\]", "*", path)
        for root in candidates:
            if "*" in pattern:
                if glob.glob(str(root / pattern)):
                    return True
            elif (root / path).exists():
                return True
        return False

    def node_exists(self, file: Path, name: str) -> bool:
        """Whether a pytest node ``file::name[param]`` names a function or class of the file."""
        name = name.partition("[")[0].split("::")[0]
        try:
            tree = ast.parse(file.read_text(encoding="utf-8"))
        except (SyntaxError, UnicodeDecodeError, OSError):
            return False
        return any(isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and n.name == name
                   for n in ast.walk(tree))

    def anchors(self, markdown: Path) -> set:
        """GitHub's anchors of a Markdown file's headings."""
        if markdown not in self._anchors:
            text = _FENCE.sub("", markdown.read_text(encoding="utf-8"))
            seen, found = {}, set()
            for match in re.finditer(r"^#{1,6}\s+(.+?)\s*#*\s*$", text, re.M):
                slug = heading_anchor(match.group(1))
                count = seen.get(slug, 0)
                seen[slug] = count + 1
                found.add(slug if count == 0 else f"{slug}-{count}")
            self._anchors[markdown] = found
        return self._anchors[markdown]


def heading_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


# --- the checker ----------------------------------------------------------------------------

def _placeholder(token: str) -> bool:
    """``DESC.py``, ``OUT/ssp``, ``SCENARIO.name``: a name in capitals stands for the reader's own."""
    first = re.split(r"[./:]", token.lstrip("./"))[0]
    return len(first) >= 1 and first.upper() == first and any(c.isalpha() for c in first)


def _hypothetical(token: str) -> bool:
    return any(token == name or token.startswith(name + ".") or token.startswith(name + "/")
               or token.startswith(name + ":") for name in HYPOTHETICAL)


class Checker:
    """Find the references of a text that do not resolve in a :class:`Tree`."""

    def __init__(self, tree: Optional[Tree] = None):
        self.tree = tree or Tree()

    def _relative(self, path: Path) -> str:
        try:
            return path.relative_to(self.tree.root).as_posix()
        except ValueError:
            return str(path)

    # -- one token

    def check_code(self, span: str, where: Path, line: int) -> list:
        """A span of inline code: every dotted name, file name, path and pytest node in it."""
        findings = []
        base = where.parent
        taken = []
        for match in _NODE.finditer(span):
            taken.append(match.span())
            findings += self._node(match.group(1), match.group(2), base, where, line)
        for match in _PATH.finditer(span):
            if any(a <= match.start() < b for a, b in taken):
                continue
            taken.append(match.span())
            findings += self._path(match.group(1), base, where, line, strict=True)
        for match in _DOTTED.finditer(span):
            if any(a <= match.start() < b for a, b in taken):
                continue
            token, attribute = match.group(1), match.group(2)
            if token.rpartition(".")[2].lower() in FILE_EXTENSIONS:
                continue  # a file name: the source ones are checked below
            findings += self._dotted(token, attribute, where, line, strict=True)
        for match in _FILENAME.finditer(span):
            if any(a <= match.start() < b for a, b in taken):
                continue
            findings += self._filename(match.group(1), where, line)
        return findings

    def check_prose(self, text: str, where: Path, line: int) -> list:
        """Prose or a code block: paths into the tree and dotted names of our packages."""
        findings = []
        base = where.parent
        for match in _NODE.finditer(text):
            if "/" in match.group(1) or self._node_file(match.group(1), base):
                findings += self._node(match.group(1), match.group(2), base, where, line)
        for match in _PATH.finditer(text):
            option = text[:match.start()].rstrip().rpartition(" ")[2].rstrip("=")
            if option in OUTPUT_OPTIONS:
                continue
            findings += self._path(match.group(1), base, where, line, strict=False)
        for match in _DOTTED.finditer(text):
            token, attribute = match.group(1), match.group(2)
            if token.partition(".")[0] in self.tree.top_levels and \
                    token.rpartition(".")[2].lower() not in FILE_EXTENSIONS:
                findings += self._dotted(token, attribute, where, line, strict=False)
        return findings

    def _finding(self, where: Path, line: int, reference: str, why: str) -> list:
        return [Finding(self._relative(where), line, reference, why)]

    def _dotted(self, token: str, attribute, where: Path, line: int, strict: bool) -> list:
        if _placeholder(token) or _hypothetical(token):
            return []
        first = token.partition(".")[0]
        if first in EXTERNAL and first not in self.tree.top_levels and first not in self.tree.classes:
            return []
        ours = first in self.tree.top_levels or first in self.tree.classes or first in self.tree.by_basename
        if not ours:
            if not strict or first in EXTERNAL or first in NOT_OURS or first in sys.stdlib_module_names:
                return []
        elif first in NOT_OURS or (first in sys.stdlib_module_names and first not in self.tree.top_levels):
            return []
        why = self.tree.resolve(token, attribute)
        if why is None:
            return []
        shown = token + (f":{attribute}" if attribute else "")
        return self._finding(where, line, shown, why)

    def _filename(self, name: str, where: Path, line: int) -> list:
        if _placeholder(name) or _hypothetical(name) or name in self.tree.files_by_name:
            return []
        if (where.parent / name).exists():
            return []
        return self._finding(where, line, name, "no file of that name in the tree")

    def _path(self, path: str, base: Path, where: Path, line: int, strict: bool) -> list:
        if _placeholder(path) or _hypothetical(path) or "://" in path or path.startswith(("http", "www.")):
            return []
        if path.startswith(("./", "../")):
            return []  # the reader's working folder (links, which are relative to the page, are checked)
        if "::" in path:
            file, _, name = path.partition("::")
            return self._node(file, name, base, where, line)
        exists = self.tree.path_exists(path, base)
        if exists is False:
            return self._finding(where, line, path, "no such file or folder in the tree")
        return []

    def _node_file(self, file: str, base: Path) -> Optional[Path]:
        for root in (base, self.tree.root, self.tree.root / "tests"):
            if (root / file).is_file():
                return root / file
        return None

    def _node(self, file: str, name: str, base: Path, where: Path, line: int) -> list:
        if _placeholder(file):
            return []
        path = self._node_file(file, base)
        if path is None:
            return self._finding(where, line, f"{file}::{name}", "no such test file")
        if not self.tree.node_exists(path, name):
            return self._finding(where, line, f"{file}::{name}", f"{self._relative(path)} defines no "
                                                                  f"{name.partition('[')[0]}")
        return []

    # -- texts

    def check_markup(self, text: str, where: Path, module: Optional[str] = None, first_line: int = 1,
                     prose: bool = True) -> list:
        """Markdown or a docstring: roles and inline code strictly, the rest as prose."""
        findings = []
        fences = []
        for match in _FENCE.finditer(text):
            fences.append(match.span())
            findings += self.check_prose(match.group(0), where, first_line + text.count("\n", 0, match.start()))
        spans = list(fences)

        def line_of(offset: int) -> int:
            return first_line + text.count("\n", 0, offset)

        for match in _ROLE.finditer(text):
            if any(a <= match.start() < b for a, b in spans):
                continue
            spans.append(match.span())
            target = match.group(1).strip().lstrip(".")  # ``.name``: Sphinx's search by suffix
            if "." in target:
                findings += self._dotted(target, None, where, line_of(match.start()), strict=True)
            elif not _placeholder(target):
                why = self.tree.resolve_bare(target, module)
                if why is not None:
                    findings += self._finding(where, line_of(match.start()), target, why)
        for match in _CODE.finditer(text):
            if any(a <= match.start() < b for a, b in spans):
                continue
            spans.append(match.span())
            findings += self.check_code(match.group(1) or match.group(2), where, line_of(match.start()))
        for match in _LINK.finditer(text):
            if any(a <= match.start() < b for a, b in spans):
                continue
            findings += self._link(match.group(1), where, line_of(match.start()))
        if prose:
            rest = list(text)
            for a, b in spans:
                rest[a:b] = " " * (b - a)
            rest = re.sub(r"\]\([^)]*\)", "]", "".join(rest))  # link targets: checked above
            for number, content in enumerate(rest.split("\n")):
                findings += self.check_prose(content, where, first_line + number)
        return findings

    def _link(self, target: str, where: Path, line: int) -> list:
        if re.match(r"[a-z][a-z+.-]*:", target):  # http:, mailto:
            return []
        path, _, anchor = target.partition("#")
        file = (where.parent / path) if path else where
        if not file.exists():
            return self._finding(where, line, target, "the link's file does not exist")
        if anchor and file.suffix == ".md" and anchor not in self.tree.anchors(file):
            return self._finding(where, line, target, f"{self._relative(file)} has no heading #{anchor}")
        return []

    def check_markdown_file(self, path: Path) -> list:
        return self.check_markup(path.read_text(encoding="utf-8"), path)

    def check_python_file(self, path: Path) -> list:
        source = path.read_text(encoding="utf-8")
        module = self.tree.script_module(path)
        findings = []
        try:
            tree = ast.parse(source, filename=str(path))
        except SyntaxError:
            return findings
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                body = node.body
                if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                        and isinstance(body[0].value.value, str):
                    findings += self.check_markup(body[0].value.value, path, module, body[0].lineno)
        for token in tokenize.generate_tokens(io.StringIO(source).readline):
            if token.type == tokenize.COMMENT:
                findings += self.check_markup(token.string, path, module, token.start[0])
        return findings

    def check_c_file(self, path: Path) -> list:
        source = path.read_text(encoding="utf-8", errors="replace")
        findings = []
        for match in re.finditer(r"/\*.*?\*/|//[^\n]*", source, re.S):
            findings += self.check_markup(match.group(0), path, None, source.count("\n", 0, match.start()) + 1)
        return findings

    # -- the whole tree

    def markdown_files(self) -> list:
        return self.tree.walk("**/*.md")

    def python_files(self) -> list:
        files = set(self.tree.modules.values())
        for folder in SCRIPT_FOLDERS:
            files.update(self.tree.walk(f"{folder}/**/*.py"))
        return sorted(files)

    def c_files(self) -> list:
        return [p for p in self.tree.walk("fmu_src/**/*") if p.suffix in (".c", ".h")]

    def check_tree(self) -> list:
        """Every finding of the tree (the :data:`KNOWN` ones included)."""
        findings = []
        for path in self.markdown_files():
            findings += self.check_markdown_file(path)
        for path in self.python_files():
            findings += self.check_python_file(path)
        for path in self.c_files():
            findings += self.check_c_file(path)
        return findings


def split_known(findings: list) -> tuple:
    """(findings not in :data:`KNOWN`, entries of :data:`KNOWN` that no finding matched)."""
    matched = {(f.file, f.reference) for f in findings}
    return ([f for f in findings if (f.file, f.reference) not in KNOWN],
            sorted(key for key in KNOWN if key not in matched))
