"""``modelDescription.xml`` of a standalone FMU: the pythonfmu FMU's variables, honest about what can change.

Same names, value references, units, descriptions and start values as :func:`~..variables.core_variables`
gives the pythonfmu FMU; the differences say what the C can do: a parameter the build baked into the
filters is ``causality="local" variability="constant"`` (its value is the one built with); the others stay
``parameter``/``fixed``, with ``min``/``max`` where the range is exact. ``SourceFiles`` lists the C sources.
:func:`model_description3` says the same in FMI 3.0 (with the build's clocks), :func:`build_description`
lists the sources of an FMI 3.0 FMU.
"""

import math
import xml.etree.ElementTree as ET

from ... import __version__
from ..model_description import CAPABILITIES, model_structure, unit_definitions

__all__ = ["build_description", "model_description", "model_description3"]

def _start(spec, value):
    if spec.type == "Real":
        return repr(float(value))
    return str(value)


def _units_logs_experiment(root, specs, slave):
    unit_definitions(root, specs)
    logs = ET.SubElement(root, "LogCategories")
    for cat, text in (("logStatusError", "errors (always reported)"), ("logStatusWarning", "warnings"),
                      ("logAll", "everything")):
        ET.SubElement(logs, "Category", {"name": cat, "description": text})
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stopTime": repr(float(slave.stop_time)),
                                              "stepSize": repr(slave.default_step())})


def _declare(s, attrib, typed, name, values, tunable, decls, core, options):
    """What the standalone build says of variable ``s``: a parameter baked into the filters becomes a
    constant (``attrib``), a settable one gets its exact bounds (``typed``); returns its start value."""
    from . import _range

    if s.causality != "parameter":
        return s.start
    if s.name not in tunable:
        attrib.update(causality="local", variability="constant")
        attrib["description"] += (f"; fixed when the FMU is built (fracimp build --standalone {options}--set "
                                  f"{name}.{s.name}=VALUE)")
    elif s.type == "Real":  # min and max are closed bounds: only those that are exact
        lo, hi, lo_closed, hi_closed = _range(decls[s.name], core, tunable)
        if math.isfinite(lo) and lo_closed:
            typed["min"] = repr(lo)
        if math.isfinite(hi) and hi_closed:
            typed["max"] = repr(hi)
    return values[s.name]


def model_description(name, slave, core, values, tunable, guid, sources):
    """The XML (bytes) of the standalone ``name`` FMU built with parameter ``values``."""
    from ..variables import core_variables

    specs = core_variables(slave.core)
    decls = {p.name: p for p in slave.core.PARAMETERS}
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": name, "guid": guid,
        "description": slave.model_description_text() + " (standalone C, no Python)",
        "generationTool": f"fracimp-fmu {__version__} (standalone)", "version": __version__,
        "variableNamingConvention": "flat", "numberOfEventIndicators": "0"})
    cs = ET.SubElement(root, "CoSimulation", {"modelIdentifier": name})
    for key, value in CAPABILITIES.items():
        cs.set(key, value)
    files = ET.SubElement(cs, "SourceFiles")
    for f in sources:
        ET.SubElement(files, "File", {"name": f})

    _units_logs_experiment(root, specs, slave)
    tool = ET.SubElement(ET.SubElement(root, "VendorAnnotations"), "Tool", {"name": "fracimp-fmu"})
    ET.SubElement(tool, "Build", {"kind": "standalone", "fracimpVersion": __version__,
                                  "importTimeNeeds": "", "onDemandNeeds": ""})

    variables = ET.SubElement(root, "ModelVariables")
    for i, s in enumerate(specs):
        attrib = {"name": s.name, "valueReference": str(i), "description": s.description,
                  "causality": s.causality, "variability": s.variability}
        typed = {}
        start = _declare(s, attrib, typed, name, values, tunable, decls, core, "")
        if s.initial:
            attrib["initial"] = s.initial
        sv = ET.SubElement(variables, "ScalarVariable", attrib)
        if s.type == "Real":
            typed = {"unit": s.unit, **typed}
        if start is not None:
            typed["start"] = _start(s, start)
        ET.SubElement(sv, s.type, typed)

    model_structure(root, specs, slave, set(tunable))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


# FMI 3.0 types of the FMI 2.0 variable types
_TYPES3 = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
CAPABILITIES3 = {
    "needsExecutionTool": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
    "canGetAndSetFMUState": "true", "canSerializeFMUState": "true", "providesDirectionalDerivatives": "false",
    "providesAdjointDerivatives": "false", "providesPerElementDependencies": "false",
    "canHandleVariableCommunicationStepSize": "true", "maxOutputDerivativeOrder": "0",
    "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
    "canReturnEarlyAfterIntermediateUpdate": "false", "providesEvaluateDiscreteStates": "false",
}


def model_description3(name, slave, core, values, tunable, token, clocks):
    """The XML (bytes) of the FMI 3.0 standalone ``name`` FMU: the variables of :func:`model_description`
    (same value references, units, start values, ranges, constants) as typed FMI 3.0 variables; with
    the independent variable ``time`` after them, and with ``clocks`` two constant periodic input clocks,
    ``inClock`` (every ``T_in``; the inputs are clocked by it) and ``outClock`` (every ``T_in /
    rate_ratio``; the outputs), and Event Mode. Clocked outputs are not initial unknowns (FMI 3.0)."""
    from ..variables import core_variables

    specs = core_variables(slave.core)
    decls = {p.name: p for p in slave.core.PARAMETERS}
    n = len(specs)
    in_clock, out_clock = str(n + 1), str(n + 2)
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": name, "instantiationToken": token,
        "description": slave.model_description_text() + " (standalone C, no Python; FMI 3.0"
                       + (", input and output clocks)" if clocks else ")"),
        "generationTool": f"fracimp-fmu {__version__} (standalone)", "version": __version__,
        "variableNamingConvention": "flat"})
    cs = ET.SubElement(root, "CoSimulation", {"modelIdentifier": name, **CAPABILITIES3,
                                              "hasEventMode": "true" if clocks else "false"})
    if not clocks and hasattr(core, "fast_period") and not {"T_in", "rate_ratio"} & set(tunable):
        cs.set("fixedInternalStepSize", repr(float(core.fast_period)))
    _units_logs_experiment(root, specs, slave)
    variables = ET.SubElement(root, "ModelVariables")
    for i, s in enumerate(specs):
        attrib = {"name": s.name, "valueReference": str(i), "description": s.description,
                  "causality": s.causality, "variability": s.variability}
        start = _declare(s, attrib, attrib, name, values, tunable, decls, core,
                         "--fmi-version 3 " + ("--clocks " if clocks else ""))
        if s.initial:
            attrib["initial"] = s.initial
        if clocks and s.causality in ("input", "output"):
            attrib.update(variability="discrete", clocks=in_clock if s.causality == "input" else out_clock)
        if s.type == "Real":
            attrib["unit"] = s.unit
        if start is not None and s.type != "String":
            attrib["start"] = _start(s, start)
        sv = ET.SubElement(variables, _TYPES3[s.type], attrib)
        if start is not None and s.type == "String":
            ET.SubElement(sv, "Start", {"value": str(start)})
    ET.SubElement(variables, "Float64", {"name": "time", "valueReference": str(n), "causality": "independent",
                                         "variability": "continuous", "description": "simulation time [s]"})
    if clocks:
        for vr, clock, period, text in (
                (in_clock, "inClock", core.T_in, "input partition: the inputs are sampled at its ticks"),
                (out_clock, "outClock", core.fast_period, "output partition: one fast tick of the controller "
                 "at each of its ticks (after the input partition when both tick at once)")):
            ET.SubElement(variables, "Clock", {
                "name": clock, "valueReference": vr, "description": text, "causality": "input",
                "variability": "discrete", "intervalVariability": "constant", "intervalDecimal": repr(float(period))})

    structure = ET.SubElement(root, "ModelStructure")
    params = [str(i) for i, s in enumerate(specs) if s.name in tunable]
    index = {s.name: str(i) for i, s in enumerate(specs)}
    for i, s in enumerate(specs):
        if s.causality == "output":
            ET.SubElement(structure, "Output", {"valueReference": str(i), "dependencies": ""})
    for i, s in enumerate(specs):
        if s.causality == "output" and not clocks:
            deps = sorted((index[p] for p in slave.initial_dependencies.get(s.name, ())), key=int)
        elif s.causality == "calculatedParameter":
            deps = params
        else:
            continue
        ET.SubElement(structure, "InitialUnknown", {"valueReference": str(i), "dependencies": " ".join(deps)})
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def build_description(name, c_files):
    """``sources/buildDescription.xml`` of an FMI 3.0 standalone FMU: its C99 sources, nothing else."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": name})
    files = ET.SubElement(config, "SourceFileSet", {"language": "C99"})
    for f in c_files:
        ET.SubElement(files, "SourceFile", {"name": f})
    ET.SubElement(config, "Library", {"name": "m"})
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"
