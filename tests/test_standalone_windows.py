"""The standalone FMUs' own sources build for Windows (MinGW-w64, C99, warnings as errors) into DLLs that
export the FMI 2.0 functions and need only the Windows C runtime; under wine the same closed loop gives
the Linux build's values bit for bit (tests/winhost/loop.c, one host for both systems, calling no libm
itself). The C libraries' ``expm1`` differ (MinGW's is 2.7e-13 off glibc's at -2e-4, several hundred
ulps): the FMUs call none, but ``fracimp_fmu.control.maths``' functions of basic IEEE operations.

Needs ``x86_64-w64-mingw32-gcc`` (Debian: gcc-mingw-w64-x86-64; `.ci/run` installs it where it can);
the loop under Windows also needs ``wine``. Without them the tests skip.
"""

import re
import shutil
import struct
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from fracimp_fmu.fmi.standalone import build_standalone

MINGW = shutil.which("x86_64-w64-mingw32-gcc")
OBJDUMP = shutil.which("x86_64-w64-mingw32-objdump")
WINE = shutil.which("wine") or shutil.which("wine64")
GCC = shutil.which("gcc")
HOST = Path(__file__).parent / "winhost" / "loop.c"
MODELS = ("MotorPlant", "FractionalImpedance", "DobPowerAssist")
FMI2_FUNCTIONS = ("fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
                  "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
                  "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal", "fmi2GetInteger",
                  "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
                  "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
                  "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
                  "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives",
                  "fmi2GetRealOutputDerivatives", "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus",
                  "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus", "fmi2GetStringStatus")

pytestmark = pytest.mark.skipif(MINGW is None or OBJDUMP is None, reason="needs MinGW-w64 (x86_64-w64-mingw32-gcc)")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """The standalone FMUs, each unpacked, with its sources compiled to a Windows DLL."""
    out = tmp_path_factory.mktemp("winbuild")
    units = {}
    for fmu in build_standalone(out / "fmus", MODELS):
        folder = out / fmu.stem
        with zipfile.ZipFile(fmu) as z:
            z.extractall(folder)
        dll = folder / f"{fmu.stem}.dll"
        proc = subprocess.run([MINGW, "-std=c99", "-pedantic", "-Wall", "-Werror", "-O2", "-shared", "-o", str(dll),
                               *map(str, sorted((folder / "sources").glob("*.c"))), "-lm"],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        units[fmu.stem] = (fmu, folder, dll)
    return units


def _pe(dll):
    text = subprocess.run([OBJDUMP, "-p", str(dll)], capture_output=True, text=True, check=True).stdout
    exports = set(re.findall(r"^\s*\[\s*\d+\]\s+(fmi2\w+)", text, re.M))
    imports = set(re.findall(r"DLL Name: (\S+)", text))
    return exports, imports


@pytest.mark.parametrize("model", MODELS)
def test_the_sources_build_a_windows_dll_with_the_fmi2_functions_and_no_python(built, model):
    exports, imports = _pe(built[model][2])
    assert exports == set(FMI2_FUNCTIONS)
    assert {name.lower() for name in imports} <= {"kernel32.dll", "msvcrt.dll"}, imports


def _vrs(fmu):
    return {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}


def _loop(command, plant, controller, steps=2000):
    pvr, cvr = _vrs(plant[0]), _vrs(controller[0])
    args = [steps, pvr["F_m"], pvr["F_h"], pvr["x"], pvr["v"], cvr["x"], cvr["F_m"]]
    proc = subprocess.run([*command[:1], *command[1:], *[str(a) for a in args]], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    values = [struct.unpack("<d", bytes.fromhex(word))[0] for word in proc.stdout.split()]
    assert len(values) == 3 * steps
    return np.array(values).reshape(steps, 3)


@pytest.mark.skipif(WINE is None or GCC is None, reason="needs wine and gcc")
@pytest.mark.parametrize("controller", ["FractionalImpedance", "DobPowerAssist"])
def test_the_windows_build_runs_the_loop_of_the_linux_build(built, controller, tmp_path):
    plant, ctrl = built["MotorPlant"], built[controller]
    linux_host, windows_host = tmp_path / "loop", tmp_path / "loop.exe"
    subprocess.run([GCC, "-std=c99", "-O2", "-o", str(linux_host), str(HOST), "-ldl", "-lm"], check=True)
    subprocess.run([MINGW, "-std=c99", "-O2", "-o", str(windows_host), str(HOST), "-lm"], check=True)
    so = {name: next((folder / "binaries" / "linux64").glob("*.so")) for name, (_, folder, _) in built.items()}
    guid = {name: read_model_description(str(fmu)).guid for name, (fmu, _, _) in built.items()}
    linux = _loop([str(linux_host), str(so["MotorPlant"]), guid["MotorPlant"], str(so[controller]), guid[controller]],
                  plant, ctrl)
    windows = _loop([WINE, str(windows_host), str(plant[2]), guid["MotorPlant"], str(ctrl[2]), guid[controller]],
                    plant, ctrl)
    scale = np.abs(linux).max(axis=0)
    error = np.abs(windows - linux).max(axis=0) / scale
    assert np.array_equal(windows, linux), f"max error / range (x, v, F_m): {error}"
    assert np.all(scale > 0) and len(set(linux[:, 2])) > 100  # the loop moves: not trivially equal
