"""``modelDescription.xml`` of the FMI 3.0 pythonfmu FMUs (``fracimp build --fmi-version 3``, variant A).

pythonfmu3 0.3.4 writes no units, ranges, dependencies nor exact start values, and its own capability flags;
as the FMI 2.0 build does (:mod:`.model_description`) this module writes the file from the slave's variable
list (:func:`~.variables.core_variables`) after checking that pythonfmu3 registered the same variables with
the same value references: the FMI 2.0 FMU's variables, value references, units, ``min``/``max``, start
values (``repr``: exact), descriptions and dependencies, typed (``Float64``, ``Int32``, ``String``), the
independent variable ``time`` after them; Co-Simulation without Event Mode (no clocks), the capability flags
of the FMI 3.0 standalone build (:data:`~.standalone.description.CAPABILITIES3`: every flag says what the
slave does), and the build's facts in ``Annotations/Annotation[@type='fracimp-fmu']/Build``.
"""

import xml.etree.ElementTree as ET

from .. import __version__
from .model_description import typed_attributes, units_logs_experiment, variable_attributes
from .slave3 import TYPES3

__all__ = ["complete_model_description3"]


def _check_registration(variables, specs):
    got = [(v.get("name"), int(v.get("valueReference"))) for v in variables]
    want = [(s.name, i) for i, s in enumerate(specs)] + [("time", len(specs))]
    if got != want:
        raise RuntimeError(f"pythonfmu3 registered {got}, the variable list says {want}")


def complete_model_description3(xml, slave, token, vendor):
    """The ``modelDescription.xml`` (bytes) of the FMI 3.0 FMU of the :class:`~.slave3.CoreSlave3` subclass
    ``slave``, from the one pythonfmu3 wrote (``xml``), with the instantiation token ``token`` and the build
    facts ``vendor`` (a dict)."""
    from .standalone.description import CAPABILITIES3

    specs = slave.variables()
    old = ET.fromstring(xml)
    _check_registration(old.find("ModelVariables"), specs)
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": old.get("modelName"), "instantiationToken": token,
        "description": slave.model_description_text(),
        "generationTool": f"{old.get('generationTool')} + fracimp-fmu {__version__}", "version": __version__,
        "variableNamingConvention": "flat"})
    ET.SubElement(root, "CoSimulation", {"modelIdentifier": old.find("CoSimulation").get("modelIdentifier"),
                                         **CAPABILITIES3, "hasEventMode": "false"})
    units_logs_experiment(root, specs, slave, old)

    variables = ET.SubElement(root, "ModelVariables")
    for i, s in enumerate(specs):
        typed = typed_attributes(s)
        start = typed.pop("start") if s.type == "String" and "start" in typed else None  # an element in FMI 3.0
        var = ET.SubElement(variables, TYPES3[s.type], {**variable_attributes(i, s), **typed})
        if start is not None:
            ET.SubElement(var, "Start", {"value": start})
    ET.SubElement(variables, "Float64", {"name": "time", "valueReference": str(len(specs)),
                                         "causality": "independent", "variability": "continuous",
                                         "description": "simulation time [s]"})

    structure = ET.SubElement(root, "ModelStructure")
    index = {s.name: i for i, s in enumerate(specs)}
    parameters = [str(i) for i, s in enumerate(specs) if s.causality == "parameter"]
    for i, s in enumerate(specs):
        if s.causality == "output":
            ET.SubElement(structure, "Output", {"valueReference": str(i), "dependencies": ""})
    for i, s in enumerate(specs):
        if s.causality == "output":
            deps = [str(index[n]) for n in sorted(slave.initial_dependencies.get(s.name, ()), key=index.get)]
        elif s.causality == "calculatedParameter":
            deps = parameters
        else:
            continue
        ET.SubElement(structure, "InitialUnknown", {"valueReference": str(i), "dependencies": " ".join(deps)})

    annotation = ET.SubElement(ET.SubElement(root, "Annotations"), "Annotation", {"type": "fracimp-fmu"})
    ET.SubElement(annotation, "Build", {k: str(v) for k, v in vendor.items()})
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"
