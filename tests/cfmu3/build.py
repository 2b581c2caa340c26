"""Build the FMI 3.0 C test FMUs of ``csample.c`` (and the FMI 2.0 twin ``csample2.c``) with the machine's gcc,
each with its modelDescription.

The FMI 3.0 headers are fmpy's (``fmpy/c-code/fmi3Functions.h``); :data:`VARIANTS` names what each FMU is.
"""

import shutil
import subprocess
import uuid
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import fmpy

HERE = Path(__file__).parent
T_IN, RATIO = 1e-3, 2

VARIANTS = {
    "CSample3": {"clocks": "constant",
                 "about": "two-rate sampled filter; inClock (1 ms) and outClock (0.5 ms) constant input clocks"},
    "CSample3Fixed": {"clocks": "fixed",
                     "about": "as CSample3, fixed intervals the FMU reports (fmi3GetIntervalDecimal)"},
    "CSample3Tunable": {"clocks": "tunable",
                        "about": "as CSample3, tunable clocks the importer asks after each tick (unchanged)"},
    "CSample3Plain": {"clocks": None, "about": "the same filter without clocks or Event Mode (internal ticks)"},
    "CSample3Stop": {"clocks": "constant", "defines": ["WITH_STOP"], "about": "as CSample3, ends itself at 5 ms"},
    "CSample3Events": {"clocks": "constant", "defines": ["WITH_STEP_EVENT"],
                       "about": "as CSample3, asks for an Event Mode after steps ending at 0.25 ms + j 2 ms"},
    "CSample3Early": {"clocks": "constant", "defines": ["DEFECT_EARLY"],
                      "about": "as CSample3, returns early from 5 ms on though not allowed (a defect)"},
    "CSample3Restless": {"clocks": "constant", "defines": ["DEFECT_RESTLESS"],
                         "about": "as CSample3, its discrete states never settle (a defect)"},
    "CSample3LostState": {"clocks": None, "defines": ["DEFECT_STATE"],
                          "about": "as CSample3Plain, its FMU state loses the filter state (a defect)"},
    "CSample3NoReset": {"clocks": None, "defines": ["DEFECT_RESET"],
                        "about": "as CSample3Plain, fmi3Reset keeps the filter state (a defect)"},
    "CSample3Shared": {"clocks": None, "defines": ["DEFECT_SHARED"],
                       "about": "as CSample3Plain, one filter state for all instances (a defect)"},
    "CSample3FixedStep": {"clocks": None, "defines": ["DEFECT_FIXED_STEP"],
                          "about": "as CSample3Plain, refuses steps other than 0.5 ms though it says it handles "
                                   "variable ones (a defect)"},
    "CSample3Order": {"clocks": None, "defines": ["DEFECT_ORDER"],
                      "about": "as CSample3Plain, steps in Initialization Mode (a defect)"},
    "CSample3Lax": {"clocks": None, "defines": ["DEFECT_LAX"],
                    "about": "as CSample3Plain, its input w accepts NaN and inf (beyond the standard)"},
    "CSample3Hang": {"clocks": None, "defines": ["DEFECT_HANG"],
                     "about": "as CSample3Plain, fmi3DoStep with a NaN step size never returns (a defect)"},
    "CSample3Crash": {"clocks": None, "defines": ["DEFECT_CRASH"],
                      "about": "as CSample3Plain, fmi3Reset crashes the process (SIGSEGV; a defect)"},
    "CSample3EventReset": {"clocks": "constant", "defines": ["DEFECT_EVENT_RESET"],
                           "about": "as CSample3, fmi3Reset keeps the filter state with eventModeUsed (a defect)"},
    "CSample3Stuck": {"clocks": None, "defines": ["DEFECT_STUCK"],
                      "about": "as CSample3Plain, fmi3DoStep never returns from 1 ms on (a defect)"},
    "CSample3NoExport": {"clocks": None, "defines": ["DEFECT_NO_EXPORT"],
                         "about": "as CSample3Plain, fmi3GetOutputDerivatives is not exported (a defect)"},
    "CSample3Feedthrough": {"clocks": None, "defines": ["DEFECT_FEEDTHROUGH"], "y_dependencies": "10",
                            "about": "as CSample3Plain, w moves y at once, but y is declared to depend on u only "
                                     "(a defect)"},
    "CSample3Ticks": {"clocks": "constant", "defines": ["DEFECT_TICKS"],
                      "about": "as CSample3, without Event Mode one tick per step whatever its size (a defect)"},
    "CSample3ClockedSet": {"clocks": "constant", "defines": ["DEFECT_CLOCKED_SET"],
                           "about": "as CSample3, u is accepted in Step Mode with eventModeUsed (beyond the standard)"},
    "CSample3InactiveSet": {"clocks": "constant", "defines": ["DEFECT_INACTIVE_SET"],
                            "about": "as CSample3, u is accepted in an Event Mode where inClock is not active "
                                     "(beyond the standard)"},
    "CSample3Array": {"clocks": "constant", "defines": ["WITH_ARRAY"],
                      "about": "as CSample3, with the array input g (k = 3 elements, k a structural parameter) "
                               "and the array output gy (2 elements)"},
    "CSample3ArrayState": {"clocks": None, "defines": ["WITH_ARRAY", "DEFECT_ARRAY_STATE"],
                           "about": "as CSample3Array without clocks, its FMU state loses gy[1] (a defect)"},
    "CSample3EventLax": {"clocks": "constant", "defines": ["DEFECT_EVENT_LAX"],
                         "about": "as CSample3, u and w accept NaN and inf in Event Mode (beyond the standard)"},
    "CSample3EventGap": {"clocks": "constant", "defines": ["DEFECT_EVENT_GAP"],
                         "about": "as CSample3, with eventModeUsed a step that does not start where the last one "
                                  "ended is accepted (a defect)"},
    "CSample3EventFixedStep": {"clocks": "constant", "defines": ["DEFECT_FIXED_STEP"],
                               "about": "as CSample3, refuses steps other than 0.5 ms though it says it handles "
                                        "variable ones (a defect)"},
}
"""The FMI 3.0 test FMUs: name -> the clocks' intervalVariability (``None``: no clocks), compile-time
switches of ``csample.c`` and what it is."""


def _clock(name, vr, variability, interval):
    attrs = f' intervalDecimal="{interval!r}"' if variability in ("constant", "tunable") else ""
    return (f'    <Clock name="{name}" valueReference="{vr}" causality="input" '
            f'intervalVariability="{variability}"{attrs}/>')


def model_description(name, guid):
    """The modelDescription.xml of the variant ``name``."""
    variant = VARIANTS[name]
    clocks = variant["clocks"]

    def by(clock_vr):
        return f' clocks="{clock_vr}"' if clocks else ""

    rows = ['    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>']
    if clocks:
        rows += [_clock("inClock", 1, clocks, T_IN), _clock("outClock", 2, clocks, T_IN / RATIO)]
    rows += [
        f'    <Float64 name="u" valueReference="10" causality="input" variability="discrete" start="0"{by(1)}/>',
        f'    <Float64 name="y" valueReference="11" causality="output" variability="discrete"{by(2)}/>',
        f'    <Int32 name="n" valueReference="12" causality="output" variability="discrete"{by(2)}/>',
        '    <Float64 name="w" valueReference="13" causality="input" start="0"/>',
        '    <Boolean name="on" valueReference="14" causality="input" variability="discrete" start="true"/>',
        '    <Float64 name="a" valueReference="20" causality="parameter" variability="fixed" start="0.5" '
        'min="0" max="0.999"/>',
    ]
    arrays = "WITH_ARRAY" in variant.get("defines", [])
    if arrays:
        rows += [
            '    <UInt64 name="k" valueReference="30" causality="structuralParameter" variability="fixed" start="3"/>',
            f'    <Float64 name="g" valueReference="31" causality="input" variability="discrete" start="1 2 3"{by(1)}>'
            '<Dimension valueReference="30"/></Float64>',
            f'    <Float64 name="gy" valueReference="32" causality="output" variability="discrete"{by(2)}>'
            '<Dimension start="2"/></Float64>',
        ]
    # Clocked outputs are not initial unknowns (FMI 3.0 §2.4.8).
    initial = ("" if clocks else '    <InitialUnknown valueReference="11" dependencies=""/>\n'
               '    <InitialUnknown valueReference="12" dependencies=""/>\n'
               + ('    <InitialUnknown valueReference="32" dependencies=""/>\n' if arrays else ""))
    array_output = '    <Output valueReference="32" dependencies="31"/>\n' if arrays else ""
    event_mode = ' hasEventMode="true"' if clocks else ""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="{name}" instantiationToken="{guid}"
  description={quoteattr(variant["about"] + " (test FMU)")} generationTool="fracimp-fmu tests"
  variableNamingConvention="flat">
  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="true" canSerializeFMUState="true"{event_mode}/>
  <DefaultExperiment startTime="0" stopTime="0.02" stepSize="0.0005"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="11" dependencies="{variant.get("y_dependencies", "10 13")}"/>
    <Output valueReference="12" dependencies=""/>
{array_output}{initial}  </ModelStructure>
</fmiModelDescription>
"""


def build_fmu3(out_dir, name="CSample3", xml=None):
    """Compile the variant ``name`` of :data:`VARIANTS` into ``out_dir/<name>.fmu``; ``xml`` replaces its
    modelDescription (a broken FMU for checkers)."""
    if shutil.which("gcc") is None:
        raise RuntimeError("gcc is needed to build the C test FMUs")
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"fracimp-fmu/tests/cfmu3/{name}")) + "}"
    out_dir = Path(out_dir)
    lib = out_dir / (name + ".build") / "binaries" / "x86_64-linux" / f"{name}.so"
    lib.parent.mkdir(parents=True, exist_ok=True)
    headers = Path(fmpy.__file__).parent / "c-code"
    variant = VARIANTS[name]
    defines = (["CLOCKED"] if variant["clocks"] else []) + variant.get("defines", [])
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{headers}",
                    f'-DMODEL_GUID="{guid}"', *(f"-D{d}" for d in defines), str(HERE / "csample.c"),
                    "-o", str(lib), "-lm"], check=True)
    fmu = out_dir / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml if xml is not None else model_description(name, guid))
        z.write(lib, f"binaries/x86_64-linux/{name}.so")
        z.write(HERE / "csample.c", "sources/csample.c")
        z.write(HERE / "sample.h", "sources/sample.h")
    return fmu


def build_fmu2_twin(out_dir, name="CSample2"):
    """Compile ``csample2.c``, the FMI 2.0 twin of ``CSample3Plain`` (the same filter, ``sample.h``), into
    ``out_dir/<name>.fmu``."""
    if shutil.which("gcc") is None:
        raise RuntimeError("gcc is needed to build the C test FMUs")
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"fracimp-fmu/tests/cfmu3/{name}")) + "}"
    out_dir = Path(out_dir)
    lib = out_dir / (name + ".build") / "binaries" / "linux64" / f"{name}.so"
    lib.parent.mkdir(parents=True, exist_ok=True)
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{headers}",
                    f'-DMODEL_GUID="{guid}"', str(HERE / "csample2.c"), "-o", str(lib), "-lm"], check=True)
    xml = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{guid}"
  description="the FMI 2.0 twin of CSample3Plain (test FMU)" generationTool="fracimp-fmu tests"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="0.02" stepSize="0.0005"/>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="10" causality="input" variability="discrete"><Real start="0"/>
    </ScalarVariable>
    <ScalarVariable name="y" valueReference="11" causality="output" variability="discrete" initial="calculated">
      <Real/></ScalarVariable>
    <ScalarVariable name="n" valueReference="12" causality="output" variability="discrete" initial="calculated">
      <Integer/></ScalarVariable>
    <ScalarVariable name="w" valueReference="13" causality="input" variability="continuous"><Real start="0"/>
    </ScalarVariable>
    <ScalarVariable name="on" valueReference="14" causality="input" variability="discrete"><Boolean start="true"/>
    </ScalarVariable>
    <ScalarVariable name="a" valueReference="20" causality="parameter" variability="fixed" initial="exact">
      <Real start="0.5" min="0" max="0.999"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies="1 4"/>
      <Unknown index="3" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""
    fmu = out_dir / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml)
        z.write(lib, f"binaries/linux64/{name}.so")
        z.write(HERE / "csample2.c", "sources/csample2.c")
        z.write(HERE / "sample.h", "sources/sample.h")
    return fmu
