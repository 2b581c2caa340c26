"""Export a system so other tools run it: SSP 1.0 (``.ssp``) and the OSP system structure libcosim reads.

Parameter overrides and *constant* input signals become initial values / parameter bindings. In SSP, a
*table* signal with linear interpolation becomes a table component (``application/table``, its CSV under
``resources/``, held at its first and last value outside its rows, as our master does), the component
OMSimulator interpolates linearly (at a time a table repeats, a jump, OMSimulator takes the earlier row's
value, our master the later one; ComponentTable.cpp ``getReal``). Other time-varying signals have no place in either format: exporting a
system that has one raises ``ValueError`` naming it.

FMI 3.0 FMUs export too: their variables' types become SSP 1.0 connector types (``Float32``/``Float64``
``Real``, the integer types ``Integer``); a ``Clock`` has no SSP 1.0 type and no connector.

The SSP file is plain SSP 1.0 (it validates against the standard's schema) and also loads in OMSimulator,
which asks more of it than the standard does:

* the model, the system and the element names are identifiers (``[A-Za-z][A-Za-z0-9_]*``); our instance
  names are sanitised where they are not (:func:`identifiers`), and the mapping is written in the file
  (the ``org.fracimp-fmu`` annotation of the system, beside each element's step size);
* the system carries OMSimulator's annotation (``org.openmodelica``, ``oms:FixedStepMaster``) with one
  step for every element: the greatest common divisor of our instances' steps (OMSimulator steps all
  FMUs alike; our multirate master steps each at its own rate, the annotation records those); the
  ``DefaultExperiment`` carries an empty one (without it OMSimulator warns of "deprecated content").

Other SSP tools skip both annotations (an SSP tool ignores annotations of a type it does not know).
"""

import math
import os
import re
import shutil
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

from .validate import read_descriptions

__all__ = ["identifiers", "to_osp", "to_ssp"]

_OMS_NS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
_OUR_NS = "urn:fracimp-fmu:ssp"
_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


# SSP 1.0 types of FMI 2.0 and 3.0 variable types (SSP 1.0 predates FMI 3.0 and has no Clock)
_SSP_TYPE = {"Real": "Real", "Float32": "Real", "Float64": "Real", "Boolean": "Boolean", "String": "String",
             "Binary": "Binary", "Integer": "Integer", "Enumeration": "Integer",
             **{f"{s}Int{n}": "Integer" for s in ("", "U") for n in (8, 16, 32, 64)}}


def _initial_values(system, descriptions, tables=False):
    """``{instance: [(variable, type, value)]}`` from parameters and constant signals; with ``tables``,
    targets driven by a linear table signal are left out (the caller connects them to a table)."""
    values = {i.name: [] for i in system.instances}
    for inst in system.instances:
        md_vars = {v.name: v for v in descriptions[inst.name].modelVariables}
        for name, value in inst.parameters.items():
            values[inst.name].append((name, md_vars[name].type, value))
    for target, signal in system.inputs.items():
        if tables and _is_linear_table(signal):
            continue
        if signal.kind != "constant":
            kind = f"{signal.kind} signal" + (f" ({signal.params['interpolation']} interpolation)"
                                              if signal.kind == "table" else "")
            raise ValueError(f"input {target!r} is driven by a {kind}, which {'an SSP' if tables else 'an OSP'} "
                             f"file cannot hold; only constant inputs"
                             f"{' and tables with linear interpolation' if tables else ''} export")
        inst, _, var = target.partition(".")
        values[inst].append((var, "Real", signal.params["value"]))
    return values


def _is_linear_table(signal):
    return signal.kind == "table" and signal.params["interpolation"] == "linear"


def _table_csv(signal, start_time, stop_time):
    """The CSV of a table signal for an SSP table component: its rows, and its end values held at the start
    and stop times when its rows do not reach them."""
    times, values = signal.rows
    rows = list(zip(times.tolist(), values.tolist()))
    if rows[0][0] > start_time:
        rows.insert(0, (start_time, rows[0][1]))
    if rows[-1][0] < stop_time:
        rows.append((stop_time, rows[-1][1]))
    return rows


def _value_xml(ns, vtype, value):
    vtype = _SSP_TYPE[vtype]
    if vtype == "Boolean":
        value = "true" if value else "false"
    elif vtype == "Real":
        value = repr(float(value))
    return f"<{ns}{vtype} value={quoteattr(str(value))}/>"


def to_osp(system, path, copy_fmus=False):
    """Write ``OspSystemStructure.xml`` for libcosim (``path`` is a file or a directory).

    FMU sources are written relative to the file; with ``copy_fmus`` the FMUs are copied beside it.
    """
    path = Path(path)
    if path.is_dir() or not path.suffix:
        path.mkdir(parents=True, exist_ok=True)
        path = path / "OspSystemStructure.xml"
    descriptions, problems = read_descriptions(system)
    if problems:
        raise ValueError("; ".join(problems))
    values = _initial_values(system, descriptions)
    base = min(i.step for i in system.instances)
    lines = ['<?xml version="1.0" encoding="utf-8"?>',
             '<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">',
             f"  <StartTime>{system.start_time!r}</StartTime>",
             f"  <BaseStepSize>{base!r}</BaseStepSize>",
             "  <Algorithm>fixedStep</Algorithm>",
             "  <Simulators>"]
    for inst in system.instances:
        source = _fmu_source(inst.fmu, path.parent, copy_fmus)
        lines.append(f"    <Simulator name={quoteattr(inst.name)} source={quoteattr(source)} "
                     f"stepSize={quoteattr(repr(inst.step))}>")
        lines.append("      <InitialValues>")
        for var, vtype, value in values[inst.name]:
            lines.append(f"        <InitialValue variable={quoteattr(var)}>{_value_xml('', vtype, value)}</InitialValue>")
        lines += ["      </InitialValues>", "    </Simulator>"]
    lines += ["  </Simulators>", "  <Connections>"]
    for c in system.connections:
        (si, _, sv), (ti, _, tv) = c.source.partition("."), c.target.partition(".")
        lines += ["    <VariableConnection>",
                  f"      <Variable simulator={quoteattr(si)} name={quoteattr(sv)}/>",
                  f"      <Variable simulator={quoteattr(ti)} name={quoteattr(tv)}/>",
                  "    </VariableConnection>"]
    lines += ["  </Connections>", "</OspSystemStructure>", ""]
    path.write_text("\n".join(lines))
    return path


def _fmu_source(fmu, directory, copy):
    fmu = Path(fmu).resolve()
    if copy:
        shutil.copy2(fmu, directory / fmu.name)
        return fmu.name
    return Path(os.path.relpath(fmu, directory.resolve())).as_posix()


def identifiers(names, taken=()):
    """``{name: identifier}``: each name as an identifier OMSimulator accepts (``[A-Za-z][A-Za-z0-9_]*``),
    unchanged where it is one; other characters become ``_``, a name not starting with a letter gets an
    ``x`` in front, and a clash (with another name or with ``taken``) a suffix ``_2``, ``_3``, ..."""
    used = set(taken)
    out = {}
    for name in names:
        ident = name if _IDENT.fullmatch(name) else re.sub(r"[^A-Za-z0-9_]", "_", name)
        if not ident[:1].isalpha() or not ident.isascii():
            ident = "x" + ident
        base, k = ident, 1
        while ident in used:
            k += 1
            ident = f"{base}_{k}"
        used.add(ident)
        out[name] = ident
    return out


def _base_step(steps):
    """The greatest common divisor of the steps [s], on a grid of 1e-12 s (the steps are validated
    multiples of the system's resolution)."""
    ticks = [round(h * 1e12) for h in steps]
    return math.gcd(*ticks) / 1e12


def to_ssp(system, path, name=None):
    """Write an SSP 1.0 archive (``SystemStructure.ssd`` + the FMUs under ``resources/``).

    ``name`` is the model's name (default: the file's stem), sanitised like the instance names
    (:func:`identifiers`).
    """
    path = Path(path)
    descriptions, problems = read_descriptions(system)
    if problems:
        raise ValueError("; ".join(problems))
    values = _initial_values(system, descriptions, tables=True)
    model = identifiers([name or path.stem])[name or path.stem]
    ident = identifiers([i.name for i in system.instances], taken={"root"})
    tables = {target: signal for target, signal in system.inputs.items() if _is_linear_table(signal)}
    table_ident = identifiers([f"table_{t}" for t in tables], taken={"root", *ident.values()})
    base = _base_step([i.step for i in system.instances])
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription version="1.0" name={quoteattr(model)}',
             '    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"',
             '    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"',
             '    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"',
             f'    xmlns:oms={quoteattr(_OMS_NS)} xmlns:fracimp={quoteattr(_OUR_NS)}>',
             '  <ssd:System name="root">',
             "    <ssd:Elements>"]
    resources = {}
    for inst in system.instances:
        fmu = Path(inst.fmu).resolve()
        resources.setdefault(str(fmu), f"resources/{len(resources)}_{fmu.name}")
        lines.append(f"      <ssd:Component name={quoteattr(ident[inst.name])} "
                     f"type=\"application/x-fmu-sharedlibrary\" source={quoteattr(resources[str(fmu)])}>")
        md_vars = {v.name: v for v in descriptions[inst.name].modelVariables}
        ports = [v for v in descriptions[inst.name].modelVariables
                 if v.causality in ("input", "output") and v.type in _SSP_TYPE]
        if ports:
            lines.append("        <ssd:Connectors>")
            for v in ports:
                lines.append(f"          <ssd:Connector name={quoteattr(v.name)} kind={quoteattr(v.causality)}>"
                             f"<ssc:{_SSP_TYPE[v.type]}/></ssd:Connector>")
            lines.append("        </ssd:Connectors>")
        if values[inst.name]:
            lines += ["        <ssd:ParameterBindings>", "          <ssd:ParameterBinding>",
                      "            <ssd:ParameterValues>",
                      '              <ssv:ParameterSet version="1.0" name="parameters">',
                      "                <ssv:Parameters>"]
            for var, vtype, value in values[inst.name]:
                vtype = md_vars[var].type if var in md_vars else vtype
                lines.append(f"                  <ssv:Parameter name={quoteattr(var)}>"
                             f"{_value_xml('ssv:', vtype, value)}</ssv:Parameter>")
            lines += ["                </ssv:Parameters>", "              </ssv:ParameterSet>",
                      "            </ssd:ParameterValues>", "          </ssd:ParameterBinding>",
                      "        </ssd:ParameterBindings>"]
        lines.append("      </ssd:Component>")
    csvs = {}
    for target, signal in tables.items():
        component = table_ident[f"table_{target}"]
        csvs[f"resources/{component}.csv"] = _table_csv(signal, system.start_time, system.stop_time)
        lines += [f"      <ssd:Component name={quoteattr(component)} type=\"application/table\" "
                  f"source=\"resources/{component}.csv\">",
                  '        <ssd:Connectors><ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector>'
                  "</ssd:Connectors>",
                  "      </ssd:Component>"]
    lines.append("    </ssd:Elements>")
    links = [(*c.source.split(".", 1), *c.target.split(".", 1)) for c in system.connections]
    links += [(f"table_{target}", "y", *target.split(".", 1)) for target in tables]
    element = ident | table_ident
    if links:
        lines.append("    <ssd:Connections>")
        for se, sc, te, tc in links:
            lines.append(f"      <ssd:Connection startElement={quoteattr(element[se])} startConnector={quoteattr(sc)} "
                         f"endElement={quoteattr(element[te])} endConnector={quoteattr(tc)}/>")
        lines.append("    </ssd:Connections>")
    lines += ["    <ssd:Annotations>",
              '      <ssc:Annotation type="org.openmodelica">',
              "        <oms:Annotations>",
              "          <oms:SimulationInformation>",
              f'            <oms:FixedStepMaster description="oms-ma" stepSize="{base!r}" relativeTolerance="1e-4"/>',
              "          </oms:SimulationInformation>",
              "        </oms:Annotations>",
              "      </ssc:Annotation>",
              '      <ssc:Annotation type="org.fracimp-fmu">',
              f'        <fracimp:Steps baseStep="{base!r}" note="each element is stepped at its own step by '
              f'fracimp run; a fixed-step master steps all at baseStep; instance is the name in the system file">']
    lines += [f"          <fracimp:Element name={quoteattr(ident[i.name])} instance={quoteattr(i.name)} "
              f'step="{i.step!r}"/>' for i in system.instances]
    lines += ["        </fracimp:Steps>",
              "      </ssc:Annotation>",
              "    </ssd:Annotations>",
              "  </ssd:System>",
              f'  <ssd:DefaultExperiment startTime="{system.start_time!r}" stopTime="{system.stop_time!r}">',
              '    <ssd:Annotations><ssc:Annotation type="org.openmodelica"><oms:Annotations/></ssc:Annotation>'
              '</ssd:Annotations>',
              "  </ssd:DefaultExperiment>",
              "</ssd:SystemStructureDescription>", ""]
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", "\n".join(lines))
        for fmu, arcname in resources.items():
            z.write(fmu, arcname)
        for arcname, rows in csvs.items():
            z.writestr(arcname, "time,y\n" + "".join(f"{t!r},{y!r}\n" for t, y in rows))
    return path
