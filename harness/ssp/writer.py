"""Write a :class:`~rise_cbf.harness.ssp.system_structure.CoupledSystem` as an SSP 1.0 archive.

The archive holds ``SystemStructure.ssd`` and the FMUs under ``resources/``. The SSD
declares every input and output of each FMU as a connector (typed from its model
description), binds the parameters inline (``ssd:ParameterBinding`` /
``ssv:ParameterSet``), and gives the experiment as ``ssd:DefaultExperiment`` with the
Open Simulation Platform's fixed-step annotation, so libcosim, ecos, our fmpy engine
and other SSP tools read the same file. Harness-only settings (which components integrate,
the model-exchange solver) go in an annotation of type :data:`HARNESS_ANNOTATION`, which
other tools ignore.

FMI 3 arrays (:mod:`rise_cbf.harness.fmi.arrays`) are written element by element: an array input or
output is one connector per element (``y[1]``, ``y[2]`` ...), an array parameter one
binding per element (``A[1]`` ...), sized by the structural parameters bound with them
(written as ssv:Integer); SSP 1.0 has no array values.

libcosim matches element names with their prefixes literally (boost property_tree), so
the prefixes below are the SSP standard's own and must not change.
"""
from __future__ import annotations

import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path

from fmpy import read_model_description

from rise_cbf.harness.fmi.arrays import STRUCTURAL, flat_variables
from rise_cbf.harness.ssp.system_structure import CoupledSystem

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "rc": "https://github.com/rise-cbf-fmu/ssp-annotations",
}
OSP_ANNOTATION = "com.opensimulationplatform"
HARNESS_ANNOTATION = "org.rise-cbf-fmu.harness"
SSD_NAME = "SystemStructure.ssd"
#: The one ``ssv:ParameterSet`` name of every component's bindings: ecos applies one named set
#: per run (:mod:`rise_cbf.harness.engines.ecos_engine`), so all of them share it.
PARAMETER_SET = "parameters"

#: FMI variable types -> SSP connector / parameter types.
SSP_TYPES = {"Real": "Real", "Float64": "Real", "Integer": "Integer", "Int32": "Integer", "Boolean": "Boolean",
             "String": "String"}
#: The FMI 3 integer types of structural parameters, bound as ssv:Integer.
STRUCTURAL_TYPES = {kind: "Integer" for kind in ("UInt64", "Int64", "UInt32", "Int32", "UInt16", "Int16", "UInt8",
                                                 "Int8")}


def component_variables(md, parameters) -> dict:
    """{name: variable} of a component's FMU, arrays as their elements at the sizes its bound
    structural parameters give them (:func:`rise_cbf.harness.fmi.arrays.flat_variables`)."""
    by_name = {v.name: v for v in md.modelVariables}
    structural = {k: v for k, v in (parameters or {}).items()
                  if getattr(by_name.get(k), "causality", None) == STRUCTURAL}
    return flat_variables(md, structural)

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def _q(tag: str) -> str:
    prefix, local = tag.split(":")
    return f"{{{NS[prefix]}}}{local}"


def format_value(value, fmi_type: str = None) -> tuple:
    """(SSP type, attribute text) of a parameter value; floats round-trip exactly.

    With the variable's ``fmi_type``, a number bound to a Real variable is written as
    ssv:Real (``beta=2`` as 2.0): libcosim drops an Integer binding for a Real variable.
    """
    if SSP_TYPES.get(fmi_type) == "Real" and isinstance(value, (int, float)) and not isinstance(value, bool):
        return "Real", repr(float(value))
    if isinstance(value, bool):
        return "Boolean", "true" if value else "false"
    if isinstance(value, int):
        return "Integer", str(value)
    if isinstance(value, float):
        return "Real", repr(value)
    return "String", str(value)


def _component_element(parent, comp, archive_name: str, md) -> None:
    el = ET.SubElement(parent, _q("ssd:Component"), name=comp.name, source=archive_name,
                       type="application/x-fmu-sharedlibrary")
    connectors = ET.SubElement(el, _q("ssd:Connectors"))
    variables = component_variables(md, comp.parameters)
    for name, v in variables.items():
        if v.causality in ("input", "output") and v.type in SSP_TYPES:
            c = ET.SubElement(connectors, _q("ssd:Connector"), name=name, kind=v.causality)
            ET.SubElement(c, _q(f"ssc:{SSP_TYPES[v.type]}"))
    if comp.parameters:
        types = {name: v.type for name, v in variables.items()}
        binding = ET.SubElement(ET.SubElement(el, _q("ssd:ParameterBindings")), _q("ssd:ParameterBinding"))
        pset = ET.SubElement(ET.SubElement(binding, _q("ssd:ParameterValues")), _q("ssv:ParameterSet"),
                             version="1.0", name=PARAMETER_SET)
        params = ET.SubElement(pset, _q("ssv:Parameters"))
        for key, value in comp.parameters.items():
            kind, text = format_value(value, types.get(key))
            ET.SubElement(ET.SubElement(params, _q("ssv:Parameter"), name=key), _q(f"ssv:{kind}"), value=text)
    annotations = ET.SubElement(el, _q("ssd:Annotations"))
    ann = ET.SubElement(annotations, _q("ssc:Annotation"), type=HARNESS_ANNOTATION)
    ET.SubElement(ann, _q("rc:Component"), integrating="true" if comp.integrating else "false",
                  interface=comp.interface, meSolver=comp.me_solver, substeps=str(comp.substeps))


def system_structure_xml(spec: CoupledSystem, sources: dict) -> bytes:
    """The SSD document of ``spec``; ``sources`` maps component name -> archive path."""
    root = ET.Element(_q("ssd:SystemStructureDescription"), version="1.0", name=spec.name)
    system = ET.SubElement(root, _q("ssd:System"), name=spec.name)
    if spec.description:
        system.set("description", spec.description)
    elements = ET.SubElement(system, _q("ssd:Elements"))
    for comp in spec.components:
        md = read_model_description(str(comp.fmu), validate=False)
        _component_element(elements, comp, sources[comp.name], md)
    connections = ET.SubElement(system, _q("ssd:Connections"))
    for k in spec.connections:
        ET.SubElement(connections, _q("ssd:Connection"), startElement=k.src, startConnector=k.src_var,
                      endElement=k.dst, endConnector=k.dst_var)
    experiment = ET.SubElement(root, _q("ssd:DefaultExperiment"), startTime=repr(float(spec.start_time)),
                               stopTime=repr(float(spec.stop_time)))
    ann = ET.SubElement(ET.SubElement(experiment, _q("ssd:Annotations")), _q("ssc:Annotation"), type=OSP_ANNOTATION)
    ET.SubElement(ET.SubElement(ann, _q("osp:Algorithm")), _q("osp:FixedStepAlgorithm"),
                  baseStepSize=repr(float(spec.step)))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def write_ssp(spec: CoupledSystem, path: Path) -> Path:
    """Write ``spec`` as an ``.ssp`` archive (FMUs copied into ``resources/``).

    Parameters
    ----------
    spec : CoupledSystem
    path : Path
        The archive to write (suffix ``.ssp``).

    Returns
    -------
    Path
    """
    path = Path(path)
    if path.suffix != ".ssp":
        raise ValueError(f"SSP archive: got {path.name!r}, expected a file name ending in .ssp")
    sources, files = {}, {}
    for comp in spec.components:
        fmu = Path(comp.fmu)
        if not fmu.is_file():
            raise FileNotFoundError(f"component '{comp.name}': no such FMU {fmu}")
        name = f"resources/{fmu.name}"
        if name in files and files[name] != fmu.resolve():
            raise ValueError(f"component '{comp.name}': two different FMUs are named {fmu.name}, expected "
                             "distinct file names in one system")
        files[name] = fmu.resolve()
        sources[comp.name] = name
    xml = system_structure_xml(spec, sources)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(SSD_NAME, xml)
        for name, fmu in files.items():
            zf.write(fmu, name)
    tmp.replace(path)
    return path
