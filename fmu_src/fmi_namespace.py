"""The private module namespace of one FMU build (bundled into every FMU we build).

pythonfmu and pythonfmu3 FMUs run inside the host's interpreter, which has one
``sys.modules``: two FMUs that bundle different versions of ``rise_cbf`` (or a
host that imported the installed project first) would all run whichever copy was
imported first. The builders therefore copy this file into the FMU's ``resources/`` as
``_rcfmu_<tag>.py``, where ``<tag>`` is a hash of everything the FMU bundles, and the
generated slave module imports it first. It makes itself a package whose submodules are
the FMU's bundled packages: ``_rcfmu_<tag>.rise_cbf.rise_cbf_filter`` is loaded from
``resources/rise_cbf/rise_cbf_filter/``, and inside those sources every absolute import of a
bundled package (``from rise_cbf.rise_cbf_filter.config import ...``, ``from rise_cbf import fmi_units``)
is rewritten, when the source is compiled, to the private name. The bundled sources on
disk are unchanged; two builds, and the host's own copy, never share a module.

Which top-level names are private, and the build's runtime requirements, come from
``fmu_manifest.json`` beside this file (written by :func:`rise_cbf.harness.build.bundle.stage`).

It also holds what the generated slave module needs before anything else is imported
(standard library only): :func:`hold_module_refs` (pythonfmu 0.7's lost references) and
:func:`unavailable_slave` (the slave class that refuses instantiation with the missing
requirement and the ``pip install`` line, when the FMU's code cannot be imported).
"""
from __future__ import annotations

import ast
import importlib.abc
import importlib.machinery
import json
import os
import sys

#: Name of the build manifest beside this module in ``resources/``.
MANIFEST = "fmu_manifest.json"

_ROOT = __name__
_HERE = os.path.dirname(os.path.abspath(__file__))


def _read_manifest(folder: str) -> dict:
    try:
        with open(os.path.join(folder, MANIFEST), encoding="utf-8") as f:
            data = json.load(f)
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


#: The build manifest (``{}`` when it is missing).
manifest = _read_manifest(_HERE)
#: Top-level names of the bundled packages and modules that are loaded privately.
PRIVATE_NAMES = frozenset(manifest.get("private", ()))

# this module is the private package: its submodules are found in resources/ (the folders
# of every extraction of this build seen so far, newest first: see register_resources)
__path__ = [_HERE]


def register_resources(folder) -> None:
    """Look for this build's modules in ``folder`` first (an instance's own extraction),
    and forget folders that no longer exist (an extraction a host deleted, as
    ``fmpy.simulate_fmu`` does): for the namespace and every subpackage already imported."""
    folder = os.path.abspath(str(folder))
    root = sys.modules.get(_ROOT)
    if root is None:
        return
    roots = [folder] + [p for p in root.__path__ if p != folder and os.path.isdir(p)]
    root.__path__[:] = roots
    prefix = _ROOT + "."
    for name, module in list(sys.modules.items()):
        path = getattr(module, "__path__", None) if name.startswith(prefix) else None
        if isinstance(path, list):
            parts = name[len(prefix):].split(".")
            found = [os.path.join(r, *parts) for r in roots if os.path.isdir(os.path.join(r, *parts))]
            if found:
                path[:] = found


def _private(name: str) -> str:
    return f"{_ROOT}.{name}"


class _ImportRewriter(ast.NodeTransformer):
    """Absolute imports of a private top-level name -> the same import under ``_ROOT``."""

    def visit_Import(self, node):
        out = []
        for alias in node.names:
            top = alias.name.partition(".")[0]
            if top not in PRIVATE_NAMES:
                out.append(ast.Import(names=[alias]))
            elif alias.asname or "." not in alias.name:
                out.append(ast.Import(names=[ast.alias(name=_private(alias.name), asname=alias.asname or top)]))
            else:  # ``import a.b`` imports a.b and binds a
                out.append(ast.Import(names=[ast.alias(name=_private(alias.name), asname=None)]))
                out.append(ast.Import(names=[ast.alias(name=_private(top), asname=top)]))
        for new in out:
            ast.copy_location(new, node)
        return out

    def visit_ImportFrom(self, node):
        if node.level == 0 and node.module and node.module.partition(".")[0] in PRIVATE_NAMES:
            node.module = _private(node.module)
        return node


class PrivateSourceLoader(importlib.machinery.SourceFileLoader):
    """Loads a bundled source with its imports of bundled packages made private.

    Always compiles from source (no ``__pycache__``): a cached file written by an
    ordinary import of the same folder would hold the unrewritten code.
    """

    #: The private package this loader belongs to (``rise_cbf.rise_cbf_filter.system`` loads the
    #: system description with the loader of its own module when this is set).
    private_namespace = _ROOT

    def get_code(self, fullname):
        path = self.get_filename(fullname)
        return self.source_to_code(self.get_data(path), path)

    def source_to_code(self, data, path, *, _optimize=-1):
        tree = _ImportRewriter().visit(ast.parse(data, filename=path))
        return compile(ast.fix_missing_locations(tree), path, "exec", dont_inherit=True, optimize=_optimize)


class _PrivateFinder(importlib.abc.MetaPathFinder):
    """Finds ``_ROOT.<name>...`` in the package's ``__path__`` with :class:`PrivateSourceLoader`."""

    namespace = _ROOT

    def find_spec(self, fullname, path=None, target=None):
        if not fullname.startswith(_ROOT + "."):
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is not None and isinstance(spec.loader, importlib.machinery.SourceFileLoader):
            spec.loader = PrivateSourceLoader(fullname, spec.origin)
        return spec


if not any(getattr(f, "namespace", None) == _ROOT for f in sys.meta_path):
    sys.meta_path.insert(0, _PrivateFinder())


# --- pythonfmu 0.7's lost references ------------------------------------------------------
# pythonfmu 0.7's C++ loader drops one reference to the slave module's globals dict and to
# every value in it on each instantiation (it re-runs the slave module's source in the
# module's namespace to find its class and releases references it borrowed). A value whose
# count reaches zero is freed while the module still holds it. One extra reference per
# instantiation compensates; taken with Py_IncRef, it costs no memory (a held tuple per
# instantiation grew the process by about 6 KiB a cycle, with the class it then re-created).
import ctypes as _ctypes

_incref = _ctypes.pythonapi.Py_IncRef
_incref.argtypes = [_ctypes.py_object]
_incref.restype = None


def hold_module_refs(module_globals: dict) -> None:
    """One extra reference to the module dict and to each of its values."""
    _incref(module_globals)
    for value in list(module_globals.values()):
        _incref(value)


# --- the slave class of a pythonfmu (FMI 2) FMU ------------------------------------------
_CLASSES = {}


def slave_class(module: str, name: str, base: str, doc: str = "", fmi_version: int = 2, **attributes):
    """The FMU's slave class ``name``: a subclass of ``base`` (``"package.module:Class"``,
    bundled) defined in ``module`` (the slave module), created once.

    pythonfmu 0.7 runs the slave module's source again at every instantiation, in the
    module's namespace, to find the class, and keeps part of what that run creates: a
    slave module that is a single call to this function creates nothing new after the
    first run (a class statement there created a new class every time, about 2 KiB a
    cycle kept for good). When ``base`` cannot be imported (a runtime requirement missing
    in the host) the class is built on :func:`unavailable_slave` instead.
    """
    key = (module, name)
    if key not in _CLASSES:
        module_name, _, attribute = base.partition(":")
        try:
            parent = getattr(importlib.import_module(_private(module_name)), attribute)
        except Exception as error:  # noqa: BLE001 -- whatever the import raised is reported
            parent = unavailable_slave(fmi_version, error)
        namespace = {"__module__": module, "__qualname__": name, "__doc__": doc, **attributes}
        _CLASSES[key] = type(parent)(name, (parent,), namespace)
    return _CLASSES[key]


# --- an FMU whose code cannot be imported in this host -----------------------------------

def requirements_text(data: dict = None) -> str:
    """What the FMU needs in the host, and the ``pip install`` line, from the manifest."""
    data = manifest if data is None else data
    packages = list(data.get("requirements", ()))
    python = data.get("python", "")
    needs = f"Python {python}" if python else "Python 3"
    if not packages:
        return f"this FMU needs {needs} (its other dependencies are bundled)"
    quoted = " ".join(f"'{p}'" for p in packages)
    return f"this FMU needs {needs} with {', '.join(packages)}: pip install {quoted}"


def unavailable_slave(fmi_version: int, error: BaseException):
    """A slave class for an FMU whose code could not be imported (see
    :func:`rise_cbf.fmi_guard.unavailable_slave`): it instantiates, says why, and refuses to run.

    The generated slave module imports its facade inside ``try``; when that fails (a
    runtime requirement missing in the host, most often) it defines its class on this
    base instead, so that the FMU's import always succeeds: pythonfmu3 0.3.4 crashes the
    host when the slave module raises at import, and libcosim crashes when
    ``fmi2Instantiate`` returns NULL.
    """
    guard = importlib.import_module(_ROOT + ".rise_cbf.fmi_guard")
    return guard.unavailable_slave(fmi_version, error, requirements_text())
