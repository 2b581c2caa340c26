"""Complete the ``modelDescription.xml`` pythonfmu writes (DESIGN.md §5, §7).

pythonfmu 0.7.0 writes no ``UnitDefinitions``, units, ``InitialUnknowns`` or ``dependencies``, writes
start values with 16 significant digits (not always exact) and its own capability flags. This module
rebuilds the file from the slave's variable list (:func:`~.variables.core_variables`), after checking that
pythonfmu registered the same variables with the same value references:

* every Real has a ``unit`` declared in ``UnitDefinitions`` (SI base-unit exponents where the unit is a
  product of powers of SI units; FMI 2.0 has no units on Integer/String variables);
* start values are ``repr`` of the Python value: floats round-trip exactly;
* ``Outputs`` declare ``dependencies=""``: the controllers have no direct feedthrough (their outputs are
  those of the last internal tick) and the plant's outputs ``x``, ``v`` are states;
* ``InitialUnknowns`` list the outputs (a controller's held output is 0 before its first tick; the plant's
  ``x``, ``v`` are ``x0``, ``v0``) and the calculated parameters (the filter coefficients, which depend on
  the parameters);
* ``DefaultExperiment`` steps at the fast tick; the capability flags say what the slave really does.
"""

import re
import xml.etree.ElementTree as ET

from .. import __version__

__all__ = ["CAPABILITIES", "base_unit", "complete_model_description", "model_structure", "typed_attributes",
           "unit_definitions", "units_logs_experiment", "variable_attributes"]

CAPABILITIES = {
    "needsExecutionTool": "false",
    "canHandleVariableCommunicationStepSize": "true",
    "canInterpolateInputs": "false",
    "maxOutputDerivativeOrder": "0",
    "canRunAsynchronuously": "false",
    "canBeInstantiatedOnlyOncePerProcess": "false",
    "canNotUseMemoryManagementFunctions": "true",
    "canGetAndSetFMUstate": "true",
    "canSerializeFMUstate": "true",
    "providesDirectionalDerivative": "false",
}

_SI = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_DERIVED = {
    "kg": {"kg": 1}, "g": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "K": {"K": 1},
    "mol": {"mol": 1}, "cd": {"cd": 1}, "rad": {"rad": 1}, "Hz": {"s": -1},
    "N": {"kg": 1, "m": 1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2}, "W": {"kg": 1, "m": 2, "s": -3},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
}
_FACTOR = {"g": 1e-3}


def base_unit(unit):
    """SI base-unit exponents and factor of a unit string (``"N.s/m"``, ``"m/s2"``, ``"s^-1"``, ``"1"``).

    Returns ``(exponents, factor)`` or ``None`` when the unit is not a product of integer powers of known
    units (it is then declared without a ``BaseUnit``).
    """
    if unit == "1":
        return {}, 1.0
    exps, factor = {}, 1.0
    for sign, side in ((1, 0), (-1, 1)):
        parts = unit.split("/")
        if len(parts) > 2:
            return None
        if side >= len(parts):
            continue
        for token in parts[side].split("."):
            m = re.fullmatch(r"([A-Za-z]+)(?:\^?(-?\d+))?", token)
            if m is None:
                if token == "1" and side == 0:
                    continue
                return None
            sym, p = m.group(1), int(m.group(2) or 1)
            if sym not in _DERIVED:
                return None
            for base, e in _DERIVED[sym].items():
                exps[base] = exps.get(base, 0) + sign * p * e
            factor *= _FACTOR.get(sym, 1.0) ** (sign * p)
    return {k: v for k, v in exps.items() if v}, factor


def _start_text(spec):
    if spec.type == "Real":
        return repr(float(spec.start))
    if spec.type == "Boolean":
        return "true" if spec.start else "false"
    return str(spec.start)


def _check_registration(variables, specs):
    got = [(sv.get("name"), int(sv.get("valueReference"))) for sv in variables.findall("ScalarVariable")]
    want = [(s.name, i) for i, s in enumerate(specs)]
    if got != want:
        raise RuntimeError(f"pythonfmu registered {got}, the variable list says {want}")


def unit_definitions(root, specs):
    """Append ``UnitDefinitions``: every unit of a Real variable, with its SI base units where known."""
    units = ET.SubElement(root, "UnitDefinitions")
    for name in sorted({s.unit for s in specs if s.type == "Real"}):
        u = ET.SubElement(units, "Unit", {"name": name})
        base = base_unit(name)
        if base is not None:
            exps, factor = base
            attrib = {k: str(exps[k]) for k in _SI if k in exps}
            if factor != 1.0:
                attrib["factor"] = repr(factor)
            ET.SubElement(u, "BaseUnit", attrib)


def model_structure(root, specs, slave, parameters=None):
    """Append ``ModelStructure``: outputs without direct feedthrough, and the initial unknowns (outputs
    on the parameters ``slave.initial_dependencies`` names, calculated parameters on every parameter;
    ``parameters``: their names, default those of causality ``parameter``)."""
    index = {s.name: i + 1 for i, s in enumerate(specs)}
    if parameters is None:
        parameters = {s.name for s in specs if s.causality == "parameter"}
    structure = ET.SubElement(root, "ModelStructure")
    outputs = [s for s in specs if s.causality == "output"]
    if outputs:
        node = ET.SubElement(structure, "Outputs")
        for s in outputs:
            ET.SubElement(node, "Unknown", {"index": str(index[s.name]), "dependencies": ""})
    params = [index[s.name] for s in specs if s.name in parameters]
    initial = []
    for s in specs:
        if s.causality == "output":
            deps = sorted(index[n] for n in slave.initial_dependencies.get(s.name, ()))
        elif s.causality == "calculatedParameter":
            deps = params
        else:
            continue
        initial.append((index[s.name], " ".join(map(str, deps))))
    if initial:
        node = ET.SubElement(structure, "InitialUnknowns")
        for i, deps in sorted(initial):
            ET.SubElement(node, "Unknown", {"index": str(i), "dependencies": deps})


def units_logs_experiment(root, specs, slave, old):
    """Append ``UnitDefinitions``, pythonfmu's ``LogCategories`` (of its modelDescription ``old``) and the
    ``DefaultExperiment`` (the slave's stop time, its default step)."""
    unit_definitions(root, specs)
    logs = old.find("LogCategories")
    if logs is not None:
        root.append(logs)
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stopTime": repr(float(slave.stop_time)),
                                              "stepSize": repr(slave.default_step())})


def variable_attributes(vr, spec):
    """Name, value reference ``vr``, description, causality, variability (and initial) of a variable."""
    attrib = {"name": spec.name, "valueReference": str(vr), "description": spec.description,
              "causality": spec.causality, "variability": spec.variability}
    if spec.initial:
        attrib["initial"] = spec.initial
    return attrib


def typed_attributes(spec):
    """The unit (of a Real), the ``min``/``max`` (the cores' declared closed bounds, control/core.py Param,
    Port) and the start value (``repr``: exact) of a variable."""
    typed = {}
    if spec.type == "Real":
        typed["unit"] = spec.unit
    for bound in ("min", "max"):
        value = getattr(spec, bound)
        if value is not None:
            typed[bound] = repr(float(value)) if spec.type == "Real" else str(int(value))
    if spec.start is not None:
        typed["start"] = _start_text(spec)
    return typed


def complete_model_description(xml, slave, guid, vendor=None):
    """Return the completed ``modelDescription.xml`` (bytes) for the slave class ``slave``.

    Parameters
    ----------
    xml : bytes
        The file pythonfmu wrote.
    slave : type
        The :class:`~.slave.CoreSlave` subclass of the FMU.
    guid : str
        The GUID to write (the build derives it from the bundle hash).
    vendor : dict, optional
        Build facts written under ``VendorAnnotations/Tool[@name='fracimp-fmu']``.
    """
    specs = slave.variables()
    old = ET.fromstring(xml)
    _check_registration(old.find("ModelVariables"), specs)

    root = ET.Element("fmiModelDescription", dict(old.attrib))
    root.set("guid", guid)
    root.set("description", slave.model_description_text())
    root.set("generationTool", f"{old.get('generationTool')} + fracimp-fmu {__version__}")
    root.set("version", __version__)

    cs = ET.SubElement(root, "CoSimulation", {"modelIdentifier": old.find("CoSimulation").get("modelIdentifier")})
    for key, value in CAPABILITIES.items():
        cs.set(key, value)

    units_logs_experiment(root, specs, slave, old)

    if vendor:
        tool = ET.SubElement(ET.SubElement(root, "VendorAnnotations"), "Tool", {"name": "fracimp-fmu"})
        ET.SubElement(tool, "Build", {k: str(v) for k, v in vendor.items()})

    variables = ET.SubElement(root, "ModelVariables")
    for i, s in enumerate(specs):
        sv = ET.SubElement(variables, "ScalarVariable", variable_attributes(i, s))
        ET.SubElement(sv, s.type, typed_attributes(s))

    model_structure(root, specs, slave)

    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"
