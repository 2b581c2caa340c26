"""The built FMUs as files: validators, modelDescription contents (DESIGN.md §5), bundle contents.

Nothing here loads an FMU binary (the validators read the XML), so these tests run in-process.
"""

import ast
import json
import math
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmpy.validation import validate_fmu

from fracimp_fmu.control import MotorPlant
from fracimp_fmu.fmi.bundle import import_closure
from fracimp_fmu.fmi.build import SCRIPTS_DIR, load_slave_class
from fracimp_fmu.fmi.model_description import CAPABILITIES, base_unit

ALL = ("FractionalImpedance", "DobPowerAssist", "MotorPlant", "TickProbe")
PRODUCT = ("FractionalImpedance", "DobPowerAssist", "MotorPlant")

# DESIGN.md §5: name -> (causality, unit or FMI type) that must be there (more variables are allowed).
CONTRACT = {
    "FractionalImpedance": {
        "x": ("input", "m"), "v_ref": ("input", "m/s"), "F_m": ("output", "N"),
        "M_d": ("parameter", "kg"), "B_d": ("parameter", "N.s/m"), "K_d": ("parameter", None),
        "r": ("parameter", "1"), "J_n": ("parameter", "kg"), "B_n": ("parameter", "N.s/m"),
        "T_in": ("parameter", "s"), "rate_ratio": ("parameter", "Integer"), "f_low": ("parameter", "Hz"),
        "f_high": ("parameter", "Hz"), "order": ("parameter", "Integer"),
    },
    "DobPowerAssist": {
        "x": ("input", "m"), "F_m": ("output", "N"), "F_h_est": ("output", "N"),
        "M_n": ("parameter", "kg"), "B_n": ("parameter", "N.s/m"), "A": ("parameter", "N.s/m"),
        "tau_q": ("parameter", "s"), "q": ("parameter", "1"), "M_m": ("parameter", "kg"),
        "B_m": ("parameter", "N.s/m"), "K_m": ("parameter", None), "r_m": ("parameter", "1"),
        "T_in": ("parameter", "s"), "rate_ratio": ("parameter", "Integer"),
    },
    "MotorPlant": {
        "F_m": ("input", "N"), "F_h": ("input", "N"), "x": ("output", "m"), "v": ("output", "m/s"),
        "M": ("parameter", "kg"), "B": ("parameter", "N.s/m"), "x0": ("parameter", "m"),
        "v0": ("parameter", "m/s"),
    },
}


def _xml(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def _variables(root):
    out = {}
    for i, sv in enumerate(root.find("ModelVariables")):
        typed = sv[0]
        out[sv.get("name")] = {"index": i + 1, "vr": int(sv.get("valueReference")), **sv.attrib,
                               "type": typed.tag, **{f"t_{k}": v for k, v in typed.attrib.items()}}
    return out


@pytest.mark.parametrize("name", ALL)
def test_fmpy_validate_reports_no_problem(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name", ALL)
def test_fmutool_check_reports_no_error(fmus, name):
    """``fmutool -input X.fmu -check`` (fmu-manipulation-toolbox): XSD + FMI semantic checks."""
    fmutool = shutil.which("fmutool", path=str(Path(sys.executable).parent)) or "fmutool"
    proc = subprocess.run([fmutool, "-input", str(fmus[name]), "-check"], capture_output=True, text=True,
                          timeout=120)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text
    assert "ERROR" not in text and "compliant with FMI-2.0" in text and "No semantic error" in text, text


@pytest.mark.parametrize("name", PRODUCT)
def test_variables_names_causalities_units_as_design(fmus, name):
    variables = _variables(_xml(fmus[name]))
    for var, (causality, unit) in CONTRACT[name].items():
        assert var in variables, f"{name}: missing {var}"
        v = variables[var]
        assert v["causality"] == causality, (var, v)
        if unit in ("Integer", "String"):
            assert v["type"] == unit, (var, v)
        else:
            assert v["type"] == "Real", (var, v)
            if unit is not None:
                assert v["t_unit"] == unit, (var, v)


@pytest.mark.parametrize("name", ALL)
def test_model_description_is_complete(fmus, name):
    root = _xml(fmus[name])
    slave = load_slave_class(SCRIPTS_DIR / f"{name}.py" if name in PRODUCT else
                             Path(__file__).parent / "fmu_cases" / f"{name}.py")
    variables = _variables(root)
    units = {u.get("name"): u for u in root.find("UnitDefinitions")}
    for v in variables.values():
        assert v.get("description"), v
        if v["type"] == "Real":
            assert v["t_unit"] in units, v  # every Real has a declared unit
    # SI base units where the unit is a product of integer powers of SI units
    assert base_unit("N.s/m") == ({"kg": 1, "s": -1}, 1.0)
    assert base_unit("N.s^(1-r)/m") is None
    for uname, u in units.items():
        if base_unit(uname) is not None:
            assert u.find("BaseUnit") is not None, uname
    # capability flags
    cs = root.find("CoSimulation").attrib
    assert {k: cs[k] for k in CAPABILITIES} == CAPABILITIES
    assert cs["canGetAndSetFMUstate"] == cs["canSerializeFMUstate"] == "true"
    assert cs["needsExecutionTool"] == "false" and cs["canHandleVariableCommunicationStepSize"] == "true"
    # no direct feedthrough: every output declares dependencies=""
    structure = root.find("ModelStructure")
    outputs = {int(u.get("index")): u.get("dependencies") for u in structure.find("Outputs")}
    assert outputs == {v["index"]: "" for v in variables.values() if v["causality"] == "output"}
    # InitialUnknowns: outputs (calculated) and calculated parameters, in index order
    initial = [(int(u.get("index")), u.get("dependencies")) for u in structure.find("InitialUnknowns")]
    expected = [v["index"] for v in variables.values() if v["causality"] in ("output", "calculatedParameter")]
    assert [i for i, _ in initial] == sorted(expected)
    by_index = {v["index"]: n for n, v in variables.items()}
    for i, deps in initial:
        for d in deps.split():
            assert variables[by_index[int(d)]]["causality"] == "parameter"
    if name == "MotorPlant":  # x, v are states: initially x0, v0
        assert dict(initial) == {variables["x"]["index"]: str(variables["x0"]["index"]),
                                 variables["v"]["index"]: str(variables["v0"]["index"])}
    # DefaultExperiment steps at the fast tick
    step = float(root.find("DefaultExperiment").get("stepSize"))
    assert step == slave.default_step()
    if name != "MotorPlant":
        params = {p.name: p.default for p in slave.core.PARAMETERS}
        assert step == params["T_in"] / params["rate_ratio"]


@pytest.mark.parametrize("name", ALL)
def test_start_values_round_trip_exactly(fmus, name):
    """Start values in the XML are repr-exact: float(start) is the core's default, bit for bit."""
    variables = _variables(_xml(fmus[name]))
    slave = load_slave_class(SCRIPTS_DIR / f"{name}.py" if name in PRODUCT else
                             Path(__file__).parent / "fmu_cases" / f"{name}.py")
    for spec in slave.variables():
        v = variables[spec.name]
        assert v["vr"] == [s.name for s in slave.variables()].index(spec.name)
        if spec.start is None:
            assert "t_start" not in v
        elif spec.type == "Real":
            assert float(v["t_start"]) == spec.start and v["t_start"] == repr(spec.start)
            assert math.copysign(1, float(v["t_start"])) == math.copysign(1, spec.start)
        else:
            assert v["t_start"] == str(spec.start)
    if name == "MotorPlant":
        assert float(variables["M"]["t_start"]) == MotorPlant().M


@pytest.mark.parametrize("name", ALL)
def test_bundle_is_renamed_and_self_contained(fmus, name):
    """The FMU carries its own renamed copy of what it needs (relative imports) and pythonfmu's runtime."""
    with zipfile.ZipFile(fmus[name]) as z:
        names = z.namelist()
        root = ET.fromstring(z.read("modelDescription.xml"))
        build = root.find("VendorAnnotations/Tool/Build").attrib
        package, module = build["package"], build["entryModule"]
        assert package.startswith(f"fracimp_fmu_{name}_") and module.startswith(f"{name}_")
        assert z.read("resources/slavemodule.txt").decode() == module
        entry = ast.parse(z.read(f"resources/{module}.py"))
        imported = {n.module.split(".")[0] for n in ast.walk(entry) if isinstance(n, ast.ImportFrom)}
        assert imported == {package}
        assert f"resources/{package}/fmi/slave.py" in names
        assert f"resources/{package}/_pythonfmu/fmi2slave.py" in names
        assert not any(n.startswith("resources/pythonfmu/") for n in names)  # no process-wide pythonfmu
        for n in names:
            if n.startswith(f"resources/{package}/") and n.endswith(".py"):
                tree = ast.parse(z.read(n))
                for node in ast.walk(tree):
                    if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                        assert not node.module.startswith("fracimp_fmu"), (n, node.module)
        assert f"binaries/linux64/{name}.so" in names
        guid = root.get("guid")
        assert guid.strip("{}").replace("-", "") == build["sha256"][:32]


def test_bundle_names_differ_between_fmus(fmus):
    packages = {name: _xml(fmus[name]).find("VendorAnnotations/Tool/Build").get("package") for name in ALL}
    assert len(set(packages.values())) == len(ALL)


@pytest.mark.parametrize("name", PRODUCT)
def test_fmu_imports_only_numpy_when_it_loads(name):
    """The modules an FMU imports when it loads need only numpy, pythonfmu and the standard library.

    (Imports inside functions may need more: scipy for a fit of a new band.)
    """
    closure = import_closure(ast.parse((SCRIPTS_DIR / f"{name}.py").read_text()))
    assert closure.import_time == {}, f"{name}.fmu needs at load time: {closure.import_time}"


@pytest.mark.parametrize("name", ("FractionalImpedance", "DobPowerAssist"))
def test_coefficients_of_the_defaults_are_shipped(fmus, name):
    with zipfile.ZipFile(fmus[name]) as z:
        package = ET.fromstring(z.read("modelDescription.xml")).find("VendorAnnotations/Tool/Build").get("package")
        table = json.loads(z.read(f"resources/{package}.coefficients.json"))
    assert table["parameters"] == "defaults"
    for f in table["filters"]:
        assert len(f["den"]) == f["rate_ratio"] * (len(f["num"]) - 1) + 1


def test_fracimp_build_command(tmp_path):
    """``fracimp build --out DIR`` builds the three FMUs (and only knows those)."""
    fracimp = shutil.which("fracimp", path=str(Path(sys.executable).parent)) or "fracimp"
    proc = subprocess.run([fracimp, "build", "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([f"{n}.fmu" for n in PRODUCT] + ["cross-check"])
    for name in PRODUCT:
        assert f"built {tmp_path / name}.fmu" in proc.stdout
        assert validate_fmu(str(tmp_path / f"{name}.fmu")) == []
        # the FMI Cross-Check artefacts (fracimp_fmu.fmi.crosscheck; compared in tests/test_check.py)
        [folder] = (tmp_path / "cross-check").rglob(name)
        assert folder.relative_to(tmp_path).parts[:6] == ("cross-check", "fmus", "2.0", "cs", "linux64", "fracimp-fmu")
        assert {p.name for p in folder.iterdir()} == {f"{name}.fmu", f"{name}_in.csv", f"{name}_ref.csv",
                                                      f"{name}_ref.opt", "ReadMe.txt"}
        assert (folder / f"{name}.fmu").read_bytes() == (tmp_path / f"{name}.fmu").read_bytes()
    bad = subprocess.run([fracimp, "build", "--out", str(tmp_path), "Nope"], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2 and "unknown FMU Nope" in bad.stderr
