"""What one FMU build bundles: its private namespace, its manifest and its runtime requirements.

Every builder of this project (:mod:`rise_cbf.harness.build.paper_fmus`, :mod:`rise_cbf.harness.build.controller`,
:mod:`rise_cbf.harness.build.plants`) stages the FMU's ``resources/`` in a temporary folder with
:func:`stage` and hands pythonfmu / pythonfmu3 the staged files:

* the bundled parts of the ``rise_cbf`` package (``rise_cbf/rise_cbf_filter``, ``rise_cbf/plants``,
  ``rise_cbf/fmi_units.py``, ``rise_cbf/fmi_guard.py``, ...) under ``rise_cbf/``, and a user's own
  packages beside a description at the top, copied without ``__pycache__``;
* ``_rcfmu_<tag>.py``, a copy of ``fmi_namespace.py``: the build's private namespace.
  ``<tag>`` is a SHA-256 of everything staged, so two builds with different code get
  different module names (the generated slave module carries the tag as well), and an
  FMU never shares a module with another build or with the host's installed project;
* ``fmu_manifest.json``: the tag, the digest of the staged code (``code``, the same for the
  FMI 2 and FMI 3 builds of one source: the build identity an FMU state carries,
  :func:`rise_cbf.fmi_guard.seal_state`), the privately loaded names, the FMI version, the kind
  of FMU, the versions of pythonfmu/pythonfmu3 it was built with, and the runtime
  requirements (:func:`runtime_requirements`). After the build :func:`finish` adds the
  model description's GUID (checked at instantiation by :mod:`rise_cbf.fmi_guard`) and writes the
  requirements into the model description (FMI 2 ``VendorAnnotations``, FMI 3
  ``Annotations``), from where the documentation page shows them.

The runtime requirements are found by reading the imports of every staged source the
FMU's entry modules reach (lazy imports inside functions included; an import in a
``try`` that catches ImportError is optional and not one): the third-party
top-level modules among them, as distributions, with this project's own version
specifiers where it has one (``osqp>=1.0,<2``).
"""
from __future__ import annotations

import ast
import contextlib
import hashlib
import importlib.metadata
import importlib.util
import json
import re
import shutil
import sys
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Optional, Sequence

from rise_cbf import fmi_units

from rise_cbf.harness.fmi.archive import replace_members

#: The dependency-free top-level modules of ``fmu_src/`` beside ``fmi_units``. They are
#: located by path (they are bundled, never imported by the harness): ``fmi_namespace.py``
#: becomes each build's namespace module, ``fmi_guard.py`` is bundled into every FMU.
_FMU_SRC = Path(fmi_units.__file__).resolve().parent
NAMESPACE_SOURCE = _FMU_SRC / "fmi_namespace.py"
#: Name of the manifest in ``resources/`` (``rise_cbf.fmi_namespace.MANIFEST``).
MANIFEST = "fmu_manifest.json"
#: Prefix of the private namespace module (``_rcfmu_<tag>``).
NAMESPACE_PREFIX = "_rcfmu_"
#: Modules every FMU bundles besides its packages (dependency-free, top level).
GUARD_MODULES = (Path(fmi_units.__file__).resolve(), _FMU_SRC / "fmi_guard.py")
#: Bundled by pythonfmu / pythonfmu3 themselves: never requirements, never private (their
#: builders find the slave class by its pythonfmu base class).
FMI_LIBRARIES = ("pythonfmu", "pythonfmu3")
#: The distribution whose dependency pins give the version specifiers.
PROJECT = "rise-cbf-fmu"
#: Tool name of the model-description annotation.
ANNOTATION_TOOL = "rise-cbf-fmu"

_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc")


@dataclass
class StagedBundle:
    """The staged ``resources/`` of one build.

    Attributes
    ----------
    folder : Path
        The staging folder (the future ``resources/``).
    tag : str
        12 hex digits of the SHA-256 of the staged files.
    namespace : str
        ``_rcfmu_<tag>``: import it first; bundled names live under it.
    manifest : dict
    items : list of Path
        The staged files and folders to pass as project files (not the slave script).
    """

    folder: Path
    tag: str
    namespace: str
    manifest: dict
    items: list = field(default_factory=list)

    def private(self, dotted: str) -> str:
        """``rise_cbf.rise_cbf_filter.config`` -> ``_rcfmu_<tag>.rise_cbf_filter.config``."""
        return f"{self.namespace}.{dotted}"

    def write_script(self, module_name: str, source: str) -> Path:
        """Write the slave script ``<module_name>.py`` into the staging folder."""
        script = self.folder / f"{module_name}.py"
        script.write_text(source, encoding="utf-8")
        return script


def _top_level_name(path: Path) -> Optional[str]:
    if path.is_dir():
        return path.name if (path / "__init__.py").is_file() else None
    return path.stem if path.suffix == ".py" else None


#: The project's one top-level package. Its parts an FMU bundles are staged under
#: ``resources/rise_cbf/`` (with the package's own ``__init__.py``) and loaded privately.
PROJECT_PACKAGE = "rise_cbf"
_PACKAGE_INIT = _FMU_SRC / "__init__.py"


def bundled_name(path: Path) -> str:
    """The dotted name a bundled package folder or module file is imported by:
    ``rise_cbf.<name>`` for a part of this project (``plants/`` -> ``rise_cbf.plants``),
    else its own top-level name (a user's package beside a description)."""
    path = Path(path).resolve()
    name = path.name if path.is_dir() else path.stem
    try:
        spec = importlib.util.find_spec(f"{PROJECT_PACKAGE}.{name}")
    except (ImportError, ValueError):
        spec = None
    if spec is not None:
        where = list(spec.submodule_search_locations or ()) or ([spec.origin] if spec.origin else [])
        if any(Path(w).resolve() == path for w in where):
            return f"{PROJECT_PACKAGE}.{name}"
    return name


def _digest(folder: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        h.update(path.relative_to(folder).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:12]


def stage(folder: Path, files: Iterable[Path], entry_modules: Sequence[str], fmi_version: int, kind: str,
          extra_sources: Sequence[Path] = (), salt: str = "") -> StagedBundle:
    """Copy what an FMU bundles into ``folder`` and add its namespace module and manifest.

    Parameters
    ----------
    folder : Path
        An empty (or new) folder.
    files : iterable of Path
        Packages (folders) and files to bundle; :data:`GUARD_MODULES` are added.
    entry_modules : sequence of str
        Dotted names (of bundled modules) the FMU imports first, for
        :func:`runtime_requirements` (e.g. ``rise_cbf.rise_cbf_fmu.fmi2_controller``).
    fmi_version : int
    kind : str
        'controller', 'plant' or 'tracker' (recorded in the manifest).
    extra_sources : sequence of Path
        Staged files that are sources too but loaded by path (``system_description.py``).
    salt : str
        Mixed into the tag (the slave template, so that a new template is a new build).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    staged, private = [], set()
    for src in [*map(Path, files), *GUARD_MODULES]:
        src = Path(src).resolve()
        in_project = bundled_name(src).startswith(PROJECT_PACKAGE + ".")
        dst = (folder / PROJECT_PACKAGE if in_project else folder) / src.name
        if dst.exists():
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_dir():
            shutil.copytree(src, dst, ignore=_IGNORE)
        else:
            shutil.copy2(src, dst)
        if in_project:
            if not (folder / PROJECT_PACKAGE / "__init__.py").exists():
                shutil.copy2(_PACKAGE_INIT, folder / PROJECT_PACKAGE / "__init__.py")
                staged.append(folder / PROJECT_PACKAGE)
            private.add(PROJECT_PACKAGE)
            continue
        staged.append(dst)
        name = _top_level_name(dst)
        if name is not None and name not in FMI_LIBRARIES:
            private.add(name)
    for name in ("system_description",):
        private.discard(name)
    code = _digest(folder)
    h = hashlib.sha256(f"{code}|{salt}|{fmi_version}".encode())
    h.update(NAMESPACE_SOURCE.read_bytes())
    tag = h.hexdigest()[:12]
    namespace = NAMESPACE_PREFIX + tag
    python, packages = runtime_requirements(folder, entry_modules, sorted(private),
                                            [folder / Path(p).name for p in extra_sources])
    manifest = {
        "tag": tag,
        "code": code,
        "namespace": namespace,
        "private": sorted(private),
        "fmi": fmi_version,
        "kind": kind,
        "built_with": _built_with(fmi_version),
        "python": python,
        "requirements": packages,
    }
    shutil.copy2(NAMESPACE_SOURCE, folder / f"{namespace}.py")
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    items = [*staged, folder / f"{namespace}.py", folder / MANIFEST]
    items += [folder / Path(p).name for p in extra_sources if (folder / Path(p).name) not in items]
    return StagedBundle(folder=folder, tag=tag, namespace=namespace, manifest=manifest, items=items)


def _built_with(fmi_version: int) -> dict:
    name = "pythonfmu" if fmi_version == 2 else "pythonfmu3"
    try:
        return {name: importlib.metadata.version(name)}
    except importlib.metadata.PackageNotFoundError:
        return {}


# --- runtime requirements -----------------------------------------------------------------

def _imports(source: Path, package: str) -> list:
    """(absolute dotted name, is_from) of every import in one file, relative ones resolved."""
    try:
        tree = ast.parse(source.read_text(encoding="utf-8"), filename=str(source))
    except (SyntaxError, UnicodeDecodeError):
        return []
    found = []
    optional = _optional_imports(tree)
    for node in ast.walk(tree):
        if id(node) in optional:
            continue
        if isinstance(node, ast.Import):
            found.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)] if package else []
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            if module:
                found.append(module)
                found.extend(f"{module}.{alias.name}" for alias in node.names if alias.name != "*")
    return found


def _optional_imports(tree: ast.AST) -> set:
    """ids of the import statements in a ``try`` whose handlers catch ImportError (or
    ModuleNotFoundError): optional at run time (e.g. DAQP in the QP), not requirements."""
    optional = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Try):
            continue
        caught = set()
        for handler in node.handlers:
            kinds = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
            caught.update(k.id for k in kinds if isinstance(k, ast.Name))
        if caught & {"ImportError", "ModuleNotFoundError"}:
            for statement in node.body:
                optional.update(id(n) for n in ast.walk(statement) if isinstance(n, (ast.Import, ast.ImportFrom)))
    return optional


def _module_file(folder: Path, dotted: str) -> Optional[Path]:
    parts = dotted.split(".")
    candidate = folder.joinpath(*parts)
    if (candidate / "__init__.py").is_file():
        return candidate / "__init__.py"
    if candidate.with_suffix(".py").is_file():
        return candidate.with_suffix(".py")
    return None


def runtime_requirements(folder: Path, entry_modules: Sequence[str], private: Sequence[str],
                         extra_sources: Sequence[Path] = ()) -> tuple:
    """The Python version and the third-party distributions an FMU's code imports.

    Parameters
    ----------
    folder : Path
        The staged ``resources/``.
    entry_modules : sequence of str
        Dotted names of bundled modules the FMU imports.
    private : sequence of str
        The bundled top-level names (followed, never requirements).
    extra_sources : sequence of Path
        Sources loaded by path (the system description), followed too.

    Returns
    -------
    (str, list of str)
        ``Requires-Python`` of this project (``">=3.10"``) and the requirement specifiers,
        sorted (``["numpy>=1.24", "osqp<2,>=1.0", "scipy>=1.10"]``).

    Raises
    ------
    ValueError
        An entry module that is not bundled in ``folder`` (its imports could not be read).
    """
    private = set(private)
    stdlib = set(getattr(sys, "stdlib_module_names", ())) | set(sys.builtin_module_names)
    todo = []
    for module in entry_modules:
        path = _module_file(folder, module)
        if path is None:
            # a module that is not there would leave its imports, hence requirements, unread
            bundled = sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))
            raise ValueError(f"entry_modules: got {module!r}, expected a module bundled in "
                             f"{folder} (it holds {', '.join(bundled) or 'nothing'})")
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        todo.append((path, package))
    todo += [(Path(p), "") for p in extra_sources if Path(p).is_file()]
    seen, third_party = set(), set()
    while todo:
        path, package = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        for dotted in _imports(path, package):
            top = dotted.partition(".")[0]
            if top in private:
                # the package itself and every parent package run too
                parts = dotted.split(".")
                for k in range(1, len(parts) + 1):
                    sub = ".".join(parts[:k])
                    file = _module_file(folder, sub)
                    if file is not None:
                        todo.append((file, sub if file.name == "__init__.py" else sub.rpartition(".")[0]))
            elif top and top not in stdlib and top not in FMI_LIBRARIES and not top.startswith("_"):
                third_party.add(top)
    return _python_requirement(), sorted(_specifier(name) for name in third_party)


def _python_requirement() -> str:
    try:
        return importlib.metadata.metadata(PROJECT)["Requires-Python"] or ""
    except importlib.metadata.PackageNotFoundError:
        return ""


def _project_pins() -> dict:
    try:
        requires = importlib.metadata.requires(PROJECT) or []
    except importlib.metadata.PackageNotFoundError:
        requires = []
    pins = {}
    for line in requires:
        if ";" in line:
            continue
        match = re.match(r"\s*([A-Za-z0-9_.\-]+)(\[[^\]]*\])?\s*(.*)", line)
        if match:
            pins[match.group(1).lower().replace("_", "-")] = match.group(1) + match.group(3).replace(" ", "")
    return pins


def _specifier(module: str) -> str:
    distributions = importlib.metadata.packages_distributions().get(module) or [module]
    distribution = distributions[0]
    return _project_pins().get(distribution.lower().replace("_", "-"), distribution)


def pip_line(manifest: dict) -> str:
    """``pip install 'numpy>=1.24' ...`` for a manifest ('' when it needs nothing)."""
    packages = manifest.get("requirements") or []
    return "pip install " + " ".join(f"'{p}'" for p in packages) if packages else ""


# --- after the build ----------------------------------------------------------------------

def read_manifest(fmu_path: Path) -> dict:
    """The manifest inside a built FMU (``{}`` for an FMU without one)."""
    with zipfile.ZipFile(fmu_path) as z:
        try:
            return json.loads(z.read(f"resources/{MANIFEST}").decode("utf-8"))
        except KeyError:
            return {}


def _annotation(manifest: dict) -> ET.Element:
    element = ET.Element("RuntimeRequirements", python=manifest.get("python", ""),
                         install=pip_line(manifest))
    for spec in manifest.get("requirements", ()):
        ET.SubElement(element, "Package", requirement=spec)
    ET.SubElement(element, "Build", tag=manifest.get("tag", ""), namespace=manifest.get("namespace", ""))
    return element


def annotate_requirements(xml: bytes, manifest: dict) -> bytes:
    """The model description with the runtime requirements as a tool annotation (FMI 2
    ``VendorAnnotations/Tool``, FMI 3 ``Annotations/Annotation``); the rest of the document,
    its indentation included, is left as it was."""
    root = ET.fromstring(xml)
    version = root.get("fmiVersion", "")
    content = _annotation(manifest)
    children = list(root)
    indent = (children[0].tail if len(children) > 1 else None) or "\n\t"
    unit = indent.lstrip("\n")[:1] if indent.lstrip("\n") else "\t"
    if version.startswith("2"):
        tag, child_tag, key = "VendorAnnotations", "Tool", "name"
        position = children.index(root.find("ModelVariables"))  # FMI 2: just before ModelVariables
    else:
        tag, child_tag, key = "Annotations", "Annotation", "type"
        position = len(children)  # FMI 3: the last child
    holder = root.find(tag)
    if holder is None:
        holder = ET.Element(tag)
        root.insert(position, holder)
        if position < len(children):
            holder.tail = children[position - 1].tail if position else indent
        else:
            holder.tail = children[-1].tail
            children[-1].tail = indent
    for old in holder.findall(f"{child_tag}[@{key}='{ANNOTATION_TOOL}']"):
        holder.remove(old)
    entry = ET.SubElement(holder, child_tag, {key: ANNOTATION_TOOL})
    entry.append(content)
    tail = holder.tail
    ET.indent(holder, space=unit, level=1)
    holder.tail = tail
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def finish(fmu_path: Path) -> Path:
    """Record the model description's GUID in the manifest and the requirements in the
    model description (after the build and :func:`rise_cbf.harness.build.model_annotations.annotate_fmu`)."""
    fmu_path = Path(fmu_path)
    with zipfile.ZipFile(fmu_path) as z:
        xml = z.read("modelDescription.xml")
        try:
            manifest = json.loads(z.read(f"resources/{MANIFEST}").decode("utf-8"))
        except KeyError:
            return fmu_path
    root = ET.fromstring(xml)
    manifest["guid"] = root.get("guid") or root.get("instantiationToken") or ""
    return replace_members(fmu_path, {
        "modelDescription.xml": annotate_requirements(xml, manifest),
        f"resources/{MANIFEST}": json.dumps(manifest, indent=1) + "\n",
    })


def forget_build_modules(namespace: str, *module_names: str) -> None:
    """Drop what a builder imported into this process: the private namespace (its modules
    and its import finder) and the generated slave modules."""
    for name in list(sys.modules):
        if name == namespace or name.startswith(namespace + ".") or name in module_names:
            sys.modules.pop(name, None)
    sys.meta_path[:] = [f for f in sys.meta_path if getattr(f, "namespace", None) != namespace]


@contextlib.contextmanager
def isolated_build(bundle: StagedBundle, module_name: str):
    """Around a pythonfmu / pythonfmu3 build: undo the ``sys.path`` entries the builders
    add and forget the modules they import (:func:`forget_build_modules`)."""
    saved = list(sys.path)
    try:
        yield
    finally:
        sys.path[:] = saved
        forget_build_modules(bundle.namespace, module_name)
