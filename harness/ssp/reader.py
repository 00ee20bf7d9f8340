"""Read an SSP archive (or an unpacked SSP folder) into a validated
:class:`~rise_cbf.harness.ssp.system_structure.CoupledSystem`.

Everything a run needs is checked against the FMUs' model descriptions before any FMU
is loaded, and each problem is reported as :class:`SspError` naming the element: a
missing or unreadable FMU, a connector or parameter that is not a variable of its FMU,
a declared type that differs from the FMU's, a connection from a non-output or to a
non-input, a connection between different types, an input fed twice. libcosim applies
such a file with warnings only (a misspelt parameter binding is skipped), so both
engines go through this check.

Semantics of a file without annotations (``docs/ssp.md``): components step in the order
of ``ssd:Elements``; each FMU's output timing is what its model description declares
(:mod:`rise_cbf.harness.fmi.output_timing`: our controllers and trackers are sampled, every other FMU
follows FMI's rule, outputs after ``doStep(t, h)`` at t + h); an FMU without
co-simulation is driven as model exchange; the step comes from the OSP
``FixedStepAlgorithm`` annotation or from the caller (``read_ssp(..., step=h)``, ``--step``).
Our own ``org.rise-cbf-fmu.harness`` annotation, when present, overrides timing and interface.

Nothing is executed while reading: the XML is parsed with :mod:`xml.etree` (expat,
which refuses external entities and limits entity expansion), the archive's members are
only extracted when their paths stay inside the target folder, and FMUs are read as
data (their model descriptions) until an engine loads them.
"""
from __future__ import annotations

import shutil
import tempfile
import zipfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Optional

from fmpy import read_model_description

from rise_cbf.harness.fmi.archive import UnsafeArchiveError, safe_extract
from rise_cbf.harness.fmi.output_timing import fmu_outputs_are_sampled
from rise_cbf.harness.fmi.arrays import ELEMENT, STRUCTURAL
from rise_cbf.harness.ssp.writer import HARNESS_ANNOTATION, NS, OSP_ANNOTATION, SSD_NAME, SSP_TYPES, STRUCTURAL_TYPES, \
    component_variables
from rise_cbf.harness.ssp.system_structure import ComponentSpec, ConnectionSpec, CoupledSystem


class SspError(ValueError):
    """An SSP file that cannot be run as written; the message names the element."""


@dataclass
class SspSystem:
    """A system read from SSP, with its FMUs on disk and their model descriptions.

    Attributes
    ----------
    spec : CoupledSystem
        Component FMU paths point into ``folder``.
    folder : Path
        Where the archive was unpacked (or the SSP folder itself).
    source : Path
        The .ssp archive or folder that was read.
    descriptions : dict
        Component name -> fmpy ModelDescription.
    variables : dict
        Component name -> {name: variable}: FMI 3 arrays as their elements, at the sizes the
        bound structural parameters give them (:func:`rise_cbf.harness.ssp.writer.component_variables`).
    """

    spec: CoupledSystem
    folder: Path
    source: Path
    descriptions: dict
    variables: dict = field(default_factory=dict)

    def variables_of(self, component: str) -> dict:
        """{name: variable} of a component's FMU, FMI 3 arrays as their elements (``variables``)."""
        if component not in self.variables:
            self.variables[component] = component_variables(self.descriptions[component],
                                                            self.spec.component(component).parameters)
        return self.variables[component]

    def fmi_version(self, component: str) -> str:
        return self.descriptions[component].fmiVersion

    def parameter_values(self, component: str) -> dict:
        """Every parameter's value as the run sees it: the FMU's start values, then the bindings."""
        md = self.descriptions[component]
        values = {v.name: _typed(v.type, v.start) for v in md.modelVariables
                  if v.causality == "parameter" and v.start is not None and not getattr(v, "dimensions", None)}
        values.update(self.spec.component(component).parameters)
        return values

    def outputs(self, component: str, kinds=("Real", "Float64")) -> list:
        """Names of the component's outputs of the given FMI types, in model-description order."""
        return [name for name, v in self.variables_of(component).items() if v.causality == "output" and v.type in kinds]


def _typed(fmi_type: str, text):
    kind = SSP_TYPES.get(fmi_type)
    if text is None or not isinstance(text, str):
        return text
    if kind == "Real":
        return float(text)
    if kind == "Integer":
        return int(text)
    if kind == "Boolean":
        return text.strip().lower() in ("true", "1")
    return text


def _q(tag: str) -> str:
    prefix, local = tag.split(":")
    return f"{{{NS[prefix]}}}{local}"


def _attr(el, key: str, where: str) -> str:
    value = el.get(key)
    if value is None:
        raise SspError(f"{where}: attribute '{key}' is missing")
    return value


def _float_attr(el, key: str, where: str, default: Optional[float] = None) -> Optional[float]:
    text = el.get(key)
    if text is None:
        return default
    try:
        return float(text)
    except ValueError:
        raise SspError(f"{where}: {key} got {text!r}, expected a number") from None


def _connector_type(el, where: str) -> str:
    for kind in ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary"):
        if el.find(_q(f"ssc:{kind}")) is not None:
            if kind in ("Enumeration", "Binary"):
                raise SspError(f"{where}: connector type {kind} is not supported, expected Real, Integer, "
                               "Boolean or String")
            return kind
    raise SspError(f"{where}: no connector type, expected one of ssc:Real, ssc:Integer, ssc:Boolean, ssc:String")


def _parameter(el, where: str):
    for kind, convert in (("Real", float), ("Integer", int), ("Boolean", None), ("String", str)):
        typed = el.find(_q(f"ssv:{kind}"))
        if typed is None:
            continue
        text = _attr(typed, "value", where)
        if kind == "Boolean":
            if text not in ("true", "false", "1", "0"):
                raise SspError(f"{where}: Boolean value got {text!r}, expected true or false")
            return kind, text in ("true", "1")
        try:
            return kind, convert(text)
        except ValueError:
            raise SspError(f"{where}: {kind} value got {text!r}") from None
    raise SspError(f"{where}: no value, expected ssv:Real, ssv:Integer, ssv:Boolean or ssv:String")


def _read_component(el, folder: Path):
    name = _attr(el, "name", "ssd:Component")
    where = f"component '{name}'"
    source = _attr(el, "source", where)
    rel = PurePosixPath(source)
    if "://" in source or rel.is_absolute() or ".." in rel.parts:
        raise SspError(f"{where}: source got {source!r}, expected a path inside the SSP (e.g. resources/X.fmu)")
    fmu = folder / rel
    if not fmu.is_file():
        raise SspError(f"{where}: source '{source}' is not in the SSP")
    try:
        md = read_model_description(str(fmu), validate=False)
    except Exception as err:  # fmpy raises several types for a broken FMU
        raise SspError(f"{where}: source '{source}' is not a readable FMU: {err}") from None
    parameters = _read_parameters(el, where, fmu, md)
    try:
        variables = component_variables(md, parameters)
    except ValueError as err:  # a structural size that is not a whole number
        raise SspError(f"{where}: {err}") from None
    declared = {}
    for c in el.iterfind(f"{_q('ssd:Connectors')}/{_q('ssd:Connector')}"):
        cname = _attr(c, "name", f"{where} connector")
        cwhere = f"{where} connector '{cname}'"
        kind = _connector_type(c, cwhere)
        if cname not in variables:
            raise SspError(f"{cwhere}: not a variable of {fmu.name}, expected one of its inputs/outputs: "
                           + ", ".join(k for k, v in variables.items() if v.causality in ("input", "output")))
        fmi_kind = SSP_TYPES.get(variables[cname].type, variables[cname].type)
        if kind != fmi_kind:
            raise SspError(f"{cwhere}: declared {kind}, but {fmu.name} has it as {fmi_kind}")
        declared[cname] = (c.get("kind"), kind)
    for pname in parameters:
        if pname not in variables:
            raise SspError(f"{where} parameter '{pname}': not a variable of {fmu.name}, expected one of its "
                           "parameters: " + ", ".join(k for k, v in variables.items()
                                                      if v.causality in ("parameter", STRUCTURAL)))
    options = _harness_options(el)
    # without our annotation, what the FMU declares: outputs sampled at the start of the
    # step (our controllers and trackers, rise_cbf.harness.fmi.output_timing), else FMI's own rule
    # (outputs after doStep(t, h) are at t + h); model exchange when the FMU has no co-simulation
    options.setdefault("integrating", not fmu_outputs_are_sampled(fmu))
    if "interface" not in options and md.coSimulation is None and md.modelExchange is not None:
        options["interface"] = "me"
    try:
        spec = ComponentSpec(name, fmu, parameters, **options)
    except ValueError as err:
        raise SspError(f"{where}: {err}") from None
    return spec, md, declared, variables


def _read_parameters(el, where: str, fmu: Path, md) -> dict:
    """The component's inline parameter bindings, checked against its FMU (array elements by
    name, ``A[1]`` ...; their range is checked once the sizes are known)."""
    by_name = {v.name: v for v in md.modelVariables}
    parameters = {}
    for p in el.iterfind(f"{_q('ssd:ParameterBindings')}/{_q('ssd:ParameterBinding')}"):
        if p.get("source"):
            raise SspError(f"{where}: parameter binding from a file ('{p.get('source')}') is not supported, "
                           "expected inline ssd:ParameterValues")
        for par in p.iterfind(f"{_q('ssd:ParameterValues')}/{_q('ssv:ParameterSet')}/{_q('ssv:Parameters')}/"
                              f"{_q('ssv:Parameter')}"):
            pname = _attr(par, "name", f"{where} parameter")
            pwhere = f"{where} parameter '{pname}'"
            kind, value = _parameter(par, pwhere)
            var = by_name.get(pname)
            element = ELEMENT.match(pname)
            if var is None and element and getattr(by_name.get(element["base"]), "dimensions", None):
                var = by_name[element["base"]]  # an element of an array (checked against its size later)
            if var is None:
                raise SspError(f"{pwhere}: not a variable of {fmu.name}, expected one of its parameters: "
                               + ", ".join(v.name for v in md.modelVariables if v.causality == "parameter"))
            if var.causality not in ("parameter", "input", STRUCTURAL):
                raise SspError(f"{pwhere}: {fmu.name} has it as {var.causality}, expected a parameter or input")
            fmi_kind = (STRUCTURAL_TYPES if var.causality == STRUCTURAL else SSP_TYPES).get(var.type, var.type)
            if kind != fmi_kind and not (kind == "Integer" and fmi_kind == "Real"):
                raise SspError(f"{pwhere}: bound as {kind}, but {fmu.name} has it as {fmi_kind}")
            parameters[pname] = float(value) if fmi_kind == "Real" else value
    return parameters


def _harness_options(el) -> dict:
    """Our ``org.rise-cbf-fmu.harness`` annotation of a component, as ComponentSpec options."""
    options = {}
    for ann in el.iterfind(f"{_q('ssd:Annotations')}/{_q('ssc:Annotation')}"):
        if ann.get("type") == HARNESS_ANNOTATION:
            rc = ann.find(_q("rc:Component"))
            if rc is not None:
                options = dict(integrating=rc.get("integrating", "true") == "true",
                               interface=rc.get("interface", "cs"), me_solver=rc.get("meSolver", "rk4"),
                               substeps=int(rc.get("substeps", "4")))
    return options


def _check_connection(k: ConnectionSpec, variables: dict, declared: dict) -> None:
    where = f"connection {k}"
    ends = []
    for comp, var, role in ((k.src, k.src_var, "output"), (k.dst, k.dst_var, "input")):
        if comp not in variables:
            raise SspError(f"{where}: unknown element '{comp}', expected one of {', '.join(variables)}")
        v = variables[comp].get(var)
        if v is None or (declared[comp] and var not in declared[comp]):
            raise SspError(f"{where}: element '{comp}' has no connector '{var}'")
        if v.causality != role:
            raise SspError(f"{where}: '{comp}.{var}' is {v.causality}, expected {role}")
        ends.append(SSP_TYPES.get(v.type, v.type))
    if ends[0] != ends[1]:
        raise SspError(f"{where}: type mismatch, {ends[0]} output connected to {ends[1]} input")


def read_ssp(path: Path, folder: Optional[Path] = None, stop_time: Optional[float] = None,
             step: Optional[float] = None) -> SspSystem:
    """Read and validate an ``.ssp`` archive or a folder holding ``SystemStructure.ssd``.

    Parameters
    ----------
    path : Path
    folder : Path, optional
        Where to unpack an archive; a new temporary folder by default (the caller may
        delete it after the run; FMUs loaded from it are extracted again by the engines).
    stop_time, step : float, optional
        The experiment, overriding the SSD's ``DefaultExperiment`` stopTime and its OSP
        ``FixedStepAlgorithm`` baseStepSize (SSP 1.0 itself has no step: a plain file
        needs ``step``).

    Raises
    ------
    SspError
        Naming the element that is wrong.
    """
    path, given_step = Path(path), step
    if path.is_dir():
        folder = path
    elif path.is_file():
        if not zipfile.is_zipfile(path):
            raise SspError(f"{path}: not an SSP archive (not a zip file)")
        folder = Path(folder) if folder is not None else Path(tempfile.mkdtemp(prefix="rise-cbf-ssp-"))
        folder.mkdir(parents=True, exist_ok=True)
        try:
            safe_extract(path, folder)
        except UnsafeArchiveError as err:
            raise SspError(str(err)) from None
    else:
        raise SspError(f"{path}: no such SSP archive or folder")
    ssd = folder / SSD_NAME
    if not ssd.is_file():
        raise SspError(f"{path}: no {SSD_NAME} in the SSP")
    try:
        root = ET.parse(ssd).getroot()
    except ET.ParseError as err:
        raise SspError(f"{path}: {SSD_NAME} is not well-formed XML: {err}") from None
    if root.tag != _q("ssd:SystemStructureDescription"):
        raise SspError(f"{path}: root element got {root.tag}, expected ssd:SystemStructureDescription")
    system = root.find(_q("ssd:System"))
    if system is None:
        raise SspError(f"{path}: no ssd:System element")
    components, descriptions, declared, flat = [], {}, {}, {}
    for el in system.iterfind(f"{_q('ssd:Elements')}/*"):
        if el.tag != _q("ssd:Component"):
            raise SspError(f"{path}: element {el.tag.split('}')[-1]} '{el.get('name')}' is not supported, "
                           "expected ssd:Component (no nested systems)")
        spec, md, decl, variables = _read_component(el, folder)
        if spec.name in descriptions:
            raise SspError(f"component '{spec.name}' appears more than once, expected unique names")
        components.append(spec)
        descriptions[spec.name] = md
        declared[spec.name] = decl
        flat[spec.name] = variables
    if not components:
        raise SspError(f"{path}: the system has no components")
    connections, fed = [], {}
    for c in system.iterfind(f"{_q('ssd:Connections')}/{_q('ssd:Connection')}"):
        where = "ssd:Connection"
        k = ConnectionSpec(_attr(c, "startElement", where), _attr(c, "startConnector", where),
                           _attr(c, "endElement", where), _attr(c, "endConnector", where))
        if c.find(_q("ssc:LinearTransformation")) is not None:
            raise SspError(f"connection {k}: linear transformations are not supported, expected plain connections")
        _check_connection(k, flat, declared)
        if (k.dst, k.dst_var) in fed:
            raise SspError(f"connection {k}: input '{k.dst}.{k.dst_var}' is already fed by {fed[(k.dst, k.dst_var)]}")
        fed[(k.dst, k.dst_var)] = f"{k.src}.{k.src_var}"
        connections.append(k)
    experiment = root.find(_q("ssd:DefaultExperiment"))
    start, stop, step = 0.0, None, None
    if experiment is not None:
        start = _float_attr(experiment, "startTime", "ssd:DefaultExperiment", 0.0)
        stop = _float_attr(experiment, "stopTime", "ssd:DefaultExperiment")
        for ann in experiment.iterfind(f"{_q('ssd:Annotations')}/{_q('ssc:Annotation')}"):
            if ann.get("type") == OSP_ANNOTATION:
                fixed = ann.find(f"{_q('osp:Algorithm')}/{_q('osp:FixedStepAlgorithm')}")
                if fixed is not None:
                    step = _float_attr(fixed, "baseStepSize", "osp:FixedStepAlgorithm")
    stop = stop_time if stop_time is not None else stop
    step = given_step if given_step is not None else step
    if stop is None or step is None:
        raise SspError(f"{path}: got stopTime {stop!r} and step {step!r}, expected both: a stopTime in "
                       "ssd:DefaultExperiment (or --stop-time) and a step, from an osp:FixedStepAlgorithm "
                       "baseStepSize annotation of the experiment (or --step)")
    try:
        spec = CoupledSystem(_attr(root, "name", "ssd:SystemStructureDescription"), tuple(components),
                          tuple(connections), stop_time=stop, step=step, start_time=start,
                          description=system.get("description", ""))
    except ValueError as err:
        raise SspError(str(err)) from None
    return SspSystem(spec, folder, path, descriptions, flat)


def remove_unpacked(system: SspSystem) -> None:
    """Delete the folder an archive was unpacked into (not a folder the user passed)."""
    if system.source.is_file():
        shutil.rmtree(system.folder, ignore_errors=True)
