"""When an FMU's outputs hold: declared in its model description, read by the harness.

FMI's co-simulation rule is that outputs read after ``doStep(t, h)`` are the values at
t + h. That is right for a plant (it integrates over the step), and it is how the
harness treats every FMU that declares nothing. A sampled controller is different: its
``doStep(t, h)`` computes u from the inputs at t and holds it over [t, t + h); its
outputs after the step belong to t, the start of the step. Reading them as values at
t + h would record every controller column one row late (row 0 would hold the outputs
after initialization, the step-0 values, twice) and, under Gauss-Seidel, gives the same loop
but a shifted record.

FMI 2 and 3 have no attribute for this, so the project's sampled FMUs (the controller
and the spiral tracker) declare it in the model description's tool annotation:

FMI 2 (``VendorAnnotations``, placed before ``ModelVariables`` as the schema requires)::

    <VendorAnnotations>
      <Tool name="org.rise-cbf-fmu"><OutputTiming outputs="sampled"/></Tool>
    </VendorAnnotations>

FMI 3 (``Annotations``, the last child of ``fmiModelDescription``)::

    <Annotations>
      <Annotation type="org.rise-cbf-fmu"><OutputTiming outputs="sampled"/></Annotation>
    </Annotations>

Other tools ignore the annotation. The harness reads it when an SSP file says nothing
about the component (:mod:`rise_cbf.harness.ssp.reader`); the SSP's own ``org.rise-cbf-fmu.harness``
annotation, when present, wins.
"""
from __future__ import annotations

import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path

#: The tool name (FMI 2) / annotation type (FMI 3) of the declaration.
TOOL = "org.rise-cbf-fmu"
SAMPLED = "sampled"


def declare_sampled_outputs(root: ET.Element) -> None:
    """Add the declaration to a parsed ``fmiModelDescription`` (FMI 2.0 or 3.0), in place."""
    timing = ET.Element("OutputTiming", outputs=SAMPLED)
    if root.get("fmiVersion", "").startswith("3."):
        annotations = root.find("Annotations")
        if annotations is None:
            annotations = ET.SubElement(root, "Annotations")
        ET.SubElement(annotations, "Annotation", type=TOOL).append(timing)
        return
    vendor = root.find("VendorAnnotations")
    if vendor is None:
        vendor = ET.Element("VendorAnnotations")
        children = list(root)
        position = next((i for i, child in enumerate(children) if child.tag == "ModelVariables"), len(children))
        root.insert(position, vendor)
    ET.SubElement(vendor, "Tool", name=TOOL).append(timing)


def outputs_are_sampled(model_description_xml: bytes) -> bool:
    """Whether a model description declares sampled outputs (the module docstring)."""
    root = ET.fromstring(model_description_xml)
    holders = root.findall("VendorAnnotations/Tool") + root.findall("Annotations/Annotation")
    for holder in holders:
        if (holder.get("name") or holder.get("type")) == TOOL:
            timing = holder.find("OutputTiming")
            if timing is not None and timing.get("outputs") == SAMPLED:
                return True
    return False


def fmu_outputs_are_sampled(fmu_path) -> bool:
    """:func:`outputs_are_sampled` of an ``.fmu`` file (or an unpacked FMU folder)."""
    path = Path(fmu_path)
    if path.is_dir():
        return outputs_are_sampled((path / "modelDescription.xml").read_bytes())
    with zipfile.ZipFile(path) as zf:
        return outputs_are_sampled(zf.read("modelDescription.xml"))
