"""The standalone FMUs' sources under other C compilers: Clang (C99, pedantic, warnings as errors) and TCC
build them, and the closed loop of tests/winhost/loop.c gives the GCC build's values bit for bit, also
with fused multiply-adds available (``-march=haswell`` on a CPU that has them): the sources turn
contraction off (``fracimp_fp.h``), and without that pragma the FMA build's loop differs.

Not covered: ``clang -ffp-contract=fast`` overrides the pragma (it contracts anyway), so the sources are
not to be built with it (measured with ``-march=haswell``: the loop then drifts to 4.3e-12 of the range of
x on the impedance loop, 1.6e-12 of F_m on the DOB loop, in 2000 controller steps). Compilers that are
missing skip (`.ci/run` installs clang and tcc where it can).
"""

import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from fracimp_fmu.fmi.standalone import build_standalone
from test_standalone_windows import HOST, MODELS, _loop

GCC, CLANG, TCC = shutil.which("gcc"), shutil.which("clang"), shutil.which("tcc")
STRICT = ("-std=c99", "-pedantic", "-Wall", "-Werror", "-O2", "-fPIC", "-shared")
FMA = ("-march=haswell",)  # a target with fused multiply-add instructions
BUILDS = {  # name -> compiler command before the sources
    "clang": [CLANG, *STRICT],
    "clang, fma": [CLANG, *STRICT, *FMA],
    "gcc gnu17, fma": [GCC, *STRICT[1:], "-std=gnu17", *FMA],
    "tcc": [TCC, "-std=c99", "-Wall", "-Werror", "-fPIC", "-shared"],
}


def _has_fma():
    try:
        return " fma " in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


pytestmark = pytest.mark.skipif(GCC is None, reason="needs gcc (the reference build and the loop host)")


@pytest.fixture(scope="module")
def unpacked(tmp_path_factory):
    """The standalone FMUs unpacked (sources/ and the GCC binary), and the loop host built with GCC."""
    out = tmp_path_factory.mktemp("compilers")
    folders = {}
    for fmu in build_standalone(out / "fmus", MODELS):
        with zipfile.ZipFile(fmu) as z:
            z.extractall(out / fmu.stem)
        folders[fmu.stem] = (fmu, out / fmu.stem)
    host = out / "loop"
    subprocess.run([GCC, "-std=c99", "-O2", "-o", str(host), str(HOST), "-ldl", "-lm"], check=True)
    return folders, host


def _compile(command, sources, lib):
    proc = subprocess.run([*command, *map(str, sorted(sources.glob("*.c"))), "-o", str(lib), "-lm"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return lib


def _run(host, folders, libs, controller):
    (plant, _), (ctrl, _) = folders["MotorPlant"], folders[controller]
    guid = {name: read_model_description(str(fmu)).guid for name, (fmu, _) in folders.items()}
    return _loop([str(host), str(libs["MotorPlant"]), guid["MotorPlant"], str(libs[controller]), guid[controller]],
                 (plant,), (ctrl,))


@pytest.mark.parametrize("build", BUILDS)
def test_other_compilers_run_the_loop_of_the_gcc_build_bit_for_bit(unpacked, build, tmp_path):
    command = BUILDS[build]
    if command[0] is None:
        pytest.skip(f"needs {build.split()[0]}")
    if "-march=haswell" in command and not _has_fma():
        pytest.skip("needs a CPU with fused multiply-add")
    folders, host = unpacked
    gcc = {name: next((folder / "binaries" / "linux64").glob("*.so")) for name, (_, folder) in folders.items()}
    libs = {name: _compile(command, folder / "sources", tmp_path / f"{name}.so")
            for name, (_, folder) in folders.items()}
    for controller in ("FractionalImpedance", "DobPowerAssist"):
        want, got = _run(host, folders, gcc, controller), _run(host, folders, libs, controller)
        assert len(set(want[:, 2])) > 100  # the loop moves
        assert np.array_equal(got, want), (build, controller, np.abs(got - want).max(axis=0))


@pytest.mark.skipif(CLANG is None or not _has_fma(), reason="needs clang and a CPU with fused multiply-add")
def test_without_the_pragma_an_fma_build_differs(unpacked, tmp_path):
    """The check above can fail: the same Clang FMA build of sources without the pragma contracts."""
    folders, host = unpacked
    libs = {}
    for name, (_, folder) in folders.items():
        sources = tmp_path / name
        shutil.copytree(folder / "sources", sources)
        header = sources / "fracimp_fp.h"
        header.write_text(header.read_text().replace("#pragma STDC FP_CONTRACT OFF", ""))
        libs[name] = _compile(BUILDS["clang, fma"], sources, tmp_path / f"{name}.so")
    gcc = {name: next((folder / "binaries" / "linux64").glob("*.so")) for name, (_, folder) in folders.items()}
    got, want = _run(host, folders, libs, "DobPowerAssist"), _run(host, folders, gcc, "DobPowerAssist")
    assert not np.array_equal(got, want)
