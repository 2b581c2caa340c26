"""SSP export: valid SSP 1.0 (fmpy's copy of the standard's schema) and what OMSimulator's loader requires.

OMSimulator (acb56d9, src/OMSimulatorLib) refuses a model, system or component whose name does not match
``^[a-zA-Z][a-zA-Z0-9_]*$`` (ComRef.cpp ``re_ident``: "is not a valid ident"), and a system without
``ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/oms:Annotations/oms:SimulationInformation``
naming a master (Model.cpp ``getSystemTypeHelper``: no type, then "[NewSystem] internal error"); for a
fixed-step master the ``description`` must be ``oms-ma`` (SystemWC.cpp ``setSolverMethod``) and
``stepSize`` its step; a ``DefaultExperiment`` without the same annotation loads with a warning of
deprecated content (Model.cpp ``importFromSnapshot``). These rules are restated here as the test's truth.
"""

import io
import re
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd

from cfmu.build import build_c_fmu
from cfmu3.build import build_fmu3
from fracimp_fmu.cosim.export import identifiers, to_osp, to_ssp
from fracimp_fmu.cosim.system import Signal, System

OMS_IDENT = re.compile(r"^[a-zA-Z][a-zA-Z0-9_]*$")
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
      "fracimp": "urn:fracimp-fmu:ssp"}
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"


def _system(fmu, names=("a", "b"), steps=(1e-3, 5e-3)):
    system = System(start_time=0.0, stop_time=0.2)
    system.add(names[0], fmu, steps[0], tau=0.05)
    system.add(names[1], fmu, steps[1], k=2.0)
    system.connect(f"{names[0]}.y", f"{names[1]}.u").drive(f"{names[0]}.u", Signal("constant", {"value": 1.0}))
    return system


def test_identifiers_are_what_omsimulator_accepts():
    names = ["plant", "my-plant", "2nd", "my_plant", "ü", "root"]
    got = identifiers(names, taken={"root"})
    assert got["plant"] == "plant" and got["my-plant"] == "my_plant" and got["2nd"] == "x2nd"
    assert got["my_plant"] == "my_plant_2" and got["root"] == "root_2"
    assert all(OMS_IDENT.match(v) for v in got.values()) and len(set(got.values())) == len(names)


def test_ssp_is_valid_ssp_and_loads_by_omsimulators_rules(tmp_path):
    fmu = build_c_fmu(tmp_path)
    ssp = to_ssp(_system(fmu, names=("lag-1", "2nd")), tmp_path / "fracimp-system.ssp")
    ssd = read_ssd(str(ssp), validate=True)  # the SSP 1.0 schema
    assert [e.name for e in ssd.system.elements] == ["lag_1", "x2nd"]
    assert [(c.startElement, c.endElement) for c in ssd.system.connections] == [("lag_1", "x2nd")]
    with zipfile.ZipFile(ssp) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
        names = set(z.namelist())
    system = root.find("ssd:System", NS)
    for name in [root.get("name"), system.get("name")] + [c.get("name") for c in system.iterfind(
            "ssd:Elements/ssd:Component", NS)]:
        assert OMS_IDENT.match(name), name
    assert root.get("name") == "fracimp_system"
    for c in system.iterfind("ssd:Elements/ssd:Component", NS):
        assert c.get("source") in names
    [oms] = system.findall("ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/oms:Annotations/"
                           "oms:SimulationInformation/oms:FixedStepMaster", NS)
    assert root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/"
                     "oms:Annotations", NS) is not None  # Model.cpp warns of deprecated content without it
    assert oms.get("description") == "oms-ma" and float(oms.get("stepSize")) == 1e-3
    steps = system.findall("ssd:Annotations/ssc:Annotation[@type='org.fracimp-fmu']/fracimp:Steps/fracimp:Element",
                           NS)
    assert [(e.get("name"), e.get("instance"), float(e.get("step"))) for e in steps] == [
        ("lag_1", "lag-1", 1e-3), ("x2nd", "2nd", 5e-3)]


def test_fixed_step_is_the_common_divisor_of_the_steps(tmp_path):
    fmu = build_c_fmu(tmp_path)
    ssp = to_ssp(_system(fmu, steps=(4e-4, 6e-4)), tmp_path / "s.ssp", name="loop")
    with zipfile.ZipFile(ssp) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    assert root.get("name") == "loop"
    [oms] = root.findall(".//oms:FixedStepMaster", NS)
    assert float(oms.get("stepSize")) == 2e-4


def test_fmi3_fmus_and_linear_tables_export_as_ssp_1_0(tmp_path):
    fmu = build_fmu3(tmp_path)  # Float64, Int32, Boolean variables and two Clocks
    (tmp_path / "w.csv").write_text("time,w\n0.05,1.5\n0.1,-2.0\n")
    system = System(start_time=0.0, stop_time=0.2).add("s", fmu, 5e-4, a=0.25)
    system.drive("s.u", 0.5).drive("s.w", Signal("table", {"file": str(tmp_path / "w.csv"), "column": "w"}))
    ssp = to_ssp(system, tmp_path / "s.ssp")
    ssd = read_ssd(str(ssp), validate=True)
    component, table = ssd.system.elements
    assert (table.name, table.type) == ("table_s_w", "application/table")
    assert [(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections] \
        == [("table_s_w", "y", "s", "w")]
    with zipfile.ZipFile(ssp) as z:
        rows = z.read(table.source).decode()
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    types = {e.get("name"): [(c.get("name"), c.get("kind"), c[0].tag.split("}")[1])
                             for c in e.iterfind("ssd:Connectors/ssd:Connector", NS)]
             for e in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NS)}
    assert types == {"s": [("u", "input", "Real"), ("y", "output", "Real"), ("n", "output", "Integer"),
                           ("w", "input", "Real"), ("on", "input", "Boolean")],  # no Clock in SSP 1.0
                     "table_s_w": [("y", "output", "Real")]}
    assert rows == "time,y\n0.0,1.5\n0.05,1.5\n0.1,-2.0\n0.2,-2.0\n"  # held at both ends, as the master holds it
    t = np.linspace(0.0, 0.2, 41)
    times, values = np.loadtxt(io.StringIO(rows), delimiter=",", skiprows=1, unpack=True)
    assert np.array_equal(np.interp(t, times, values), system.inputs["s.w"].evaluate(t))
    bound = {p.get("name"): [(v.tag.split("}")[1], v.get("value")) for v in p]
             for p in root.iterfind(".//ssv:Parameter", NS | {"ssv": SSV})}
    assert bound == {"a": [("Real", "0.25")], "u": [("Real", "0.5")]}
    system.inputs["s.w"] = Signal("table", {"file": str(tmp_path / "w.csv"), "column": "w", "interpolation": "hold"})
    with pytest.raises(ValueError, match=r"input 's.w' is driven by a table signal \(hold interpolation\), which an "
                                         r"SSP file cannot hold; only constant inputs and tables with linear"):
        to_ssp(system, tmp_path / "t.ssp")
    system.inputs["s.w"] = Signal("table", {"file": str(tmp_path / "w.csv"), "column": "w"})
    with pytest.raises(ValueError, match=r"which an OSP file cannot hold; only constant inputs export"):
        to_osp(system, tmp_path / "osp")
