"""The FMI 3.0 pythonfmu FMUs (``fracimp build --fmi-version 3``, variant A, pythonfmu3 0.3.4 behind loader3.c).

Against the FMI 2.0 pythonfmu FMUs (tests/conftest.py ``fmus``): the paper's loops in our master to the bit,
the same statuses for the same bad calls; their own FMU state round trip; fmpy's FMI 3.0 validation and
simulate_fmu; ``fracimp check``; a plain C host with no Python (tests/chost3/loop3.c, empty environment)
running the felt-impedance loop, which gives the library's loop of the cores (control.simulate_loop) to the
bit; the modelDescription against the FMI 3.0 standalone build's. The FMUs run in child processes.
"""

import json
import math
import shutil
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fracimp_fmu import control
from fracimp_fmu.fmi.build import build_fmus
from fracimp_fmu.fmi.standalone import build_standalone

ROOT = Path(__file__).resolve().parents[1]
NAMES = ("FractionalImpedance", "DobPowerAssist", "MotorPlant")
CC = shutil.which("gcc")
FMI2_ERROR = FMI3_ERROR = 3  # fmi2Error, fmi3Error


@pytest.fixture(scope="module")
def fmi3(tmp_path_factory):
    out = tmp_path_factory.mktemp("pythonfmu3")
    return {p.stem: p for p in build_fmus(out, NAMES, fmi_version=3)}


@pytest.fixture(scope="module")
def fmi2(fmus, tmp_path_factory):
    out = tmp_path_factory.mktemp("pythonfmu2")
    for name in NAMES:
        shutil.copy(fmus[name], out)
    return out


@pytest.fixture(scope="module")
def side_by_side(case, fmi2, fmi3):
    return case("case_pythonfmu3.py", {"fmi2": str(fmi2), "fmi3": str(fmi3["MotorPlant"].parent),
                                       "orchestration": str(ROOT / "orchestration"), "stop_time": 0.3})


def test_the_papers_loops_give_the_fmi2_fmus_values_bit_for_bit(side_by_side):
    loops = side_by_side["loops"]
    assert set(loops) == {f"{loop} {mix}" for loop in ("impedance_loop", "power_assist") for mix in ("33", "32")}
    for run, variables in loops.items():
        assert len(variables) >= 3, run
        for name, v in variables.items():
            assert v["range"] > 0, (run, name)  # the loop moves
            assert v["bitwise"], (run, name)


def test_bad_calls_give_the_fmi2_fmus_statuses(side_by_side):
    bad = side_by_side["bad"]
    assert bad["3"] == bad["2"]
    for case, (status, logged) in bad["3"].items():
        assert (status, logged) == ((0, False) if case == "good_step" else (FMI3_ERROR, True)), case


def test_fmu_state_round_trip(side_by_side):
    state = side_by_side["state"]
    assert state == {"restored": 0, "same": True, "same_from_bytes": True, "moves": True}


def test_fmpy_validates_and_simulates_them(side_by_side):
    assert side_by_side["validate"] == {name: [] for name in NAMES}
    assert side_by_side["simulate"]["rows"] == 501
    assert side_by_side["simulate"]["moves"] > 0
    assert side_by_side["simulate"]["same_as_fmi2"]


def test_fracimp_check_passes_them(fmi3, tmp_path):
    """... as ours, against the Cross-Check files the build wrote (FMI 3.0 layout), the tick contract checked
    on all three (the plant's as exact integration)."""
    reference = fmi3["MotorPlant"].parent / "cross-check"
    assert sorted(p.name for p in reference.glob("fmus/3.0/cs/x86_64-linux/fracimp-fmu/*/*")) == sorted(NAMES)
    for name in NAMES:
        report = tmp_path / f"{name}.json"
        done = subprocess.run([sys.executable, "-m", "fracimp_fmu.cli", "check", str(fmi3[name]), "--json",
                               str(report), "--reference", str(reference)], capture_output=True, text=True,
                              timeout=600)
        assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
        findings = json.loads(report.read_text())["fmus"][0]["findings"]
        for rule in ("dynamic.tick-contract", "crosscheck"):
            assert {f["outcome"] for f in findings if f["rule"] == rule} == {"pass"}, (name, rule)


def _unzipped(fmu, where):
    folder = where / fmu.stem
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
        token = ET.fromstring(z.read("modelDescription.xml")).get("instantiationToken")
    return folder, token


@pytest.fixture(scope="module")
def loop3(tmp_path_factory):
    """tests/chost3/loop3.c compiled: an FMI 3.0 C host."""
    import fmpy

    if CC is None:
        pytest.skip("needs gcc")
    host = tmp_path_factory.mktemp("chost3") / "loop3"
    subprocess.run([CC, "-O2", "-Wall", "-Werror", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(ROOT / "tests" / "chost3" / "loop3.c"), "-o", str(host), "-ldl", "-lm", "-lpthread"],
                   check=True)
    return host


def test_a_c_host_without_python_runs_the_loop_and_gets_the_statuses(fmi3, loop3, tmp_path):
    host = loop3
    ctrl, ctrl_token = _unzipped(fmi3["FractionalImpedance"], tmp_path)
    plant, plant_token = _unzipped(fmi3["MotorPlant"], tmp_path)
    n, every, f_h = 2000, 5, 0.7
    # SIGINT at its default in the host, however the suite was started (a background job inherits it ignored)
    done = subprocess.run([str(host), str(ctrl), ctrl_token, str(plant), plant_token, str(n), str(every), str(f_h)],
                          capture_output=True, text=True, timeout=300, env={},
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert done.returncode == 0 and done.stdout.endswith("DONE\n"), done.stderr[-3000:]
    rows = np.array([[float(v) for v in line.split()[1:]] for line in done.stdout.splitlines()
                     if line.startswith("ROW ")])
    want = control.simulate_loop(control.FractionalImpedance(), control.MotorPlant(), lambda t: f_h, n * 1e-4,
                                 h_plant=1e-4, h_ctrl=every * 1e-4)
    assert np.ptp(want.x) > 0 and np.ptp(want.F_m) > 0
    assert np.array_equal(rows, np.column_stack([want.x, want.v, want.F_m]))
    bad = dict(line.split()[1:3] for line in done.stdout.splitlines() if line.startswith("BAD "))
    assert bad.pop("usable_after_reset") == "0"
    assert bad == {case: str(FMI3_ERROR) for case in ("null_values", "null_vrs", "unknown_vr", "n_values", "nan_input",
                                                      "step_after_nan", "out_of_range_parameter", "null_step_results")}
    assert all(line.endswith(" 1") for line in done.stdout.splitlines() if line.startswith("BAD ") and "usable" not in line)
    assert "SIG 1\n" in done.stdout  # the Python the loader started took no signal handler
    missing = tmp_path / "no-libpython.so"
    done = subprocess.run([str(host), str(ctrl), ctrl_token, str(plant), plant_token, "1", "1", "0"],
                          capture_output=True, text=True, timeout=60, env={"FRACIMP_PYTHON_LIBRARY": str(missing)})
    assert done.returncode == 2 and "instantiate FractionalImpedance failed" in done.stderr
    assert str(missing) in done.stderr and "FRACIMP_PYTHON_LIBRARY" in done.stderr


def test_two_host_threads_step_two_instances(fmi3, loop3, tmp_path):
    """Each host thread gets its own Python thread state (loader_python.h); the FMU is dlclosed after."""
    plant, token = _unzipped(fmi3["MotorPlant"], tmp_path)
    n = 3000
    done = subprocess.run([str(loop3), "threads", str(plant), "MotorPlant", token, str(n)], capture_output=True,
                          text=True, timeout=120, env={})
    assert done.returncode == 0 and done.stdout.endswith("DONE\n"), done.stderr[-3000:]
    outs = [float(v) for v in done.stdout.split("THREADS ")[1].split("\n")[0].split()]
    truth = control.MotorPlant()
    for i in range(n):
        x = truth.step((i + 1) * 100000 / 1e9 - i * 100000 / 1e9, math.sin(i / 100.0), 0.0)[0]  # libm sin, as C
    assert outs == [x, x] and x != 0.0


def test_model_description_declares_what_the_standalone_a_build_does(fmi3, tmp_path):
    """Same variables, value references, types, causalities, variabilities, units, start values and
    capability flags as the FMI 3.0 standalone build without clocks; where they differ (the standalone
    FMU's parameters baked into its filters are constants; its ranges of the settable ones are what the C
    checks) is listed, not hidden."""
    standalone = {p.stem: p for p in build_standalone(tmp_path, NAMES, fmi_version=3)}

    def description(fmu):
        with zipfile.ZipFile(fmu) as z:
            return ET.fromstring(z.read("modelDescription.xml"))

    for name in NAMES:
        ours, theirs = description(fmi3[name]), description(standalone[name])
        assert ours.get("fmiVersion") == theirs.get("fmiVersion") == "3.0"
        cs, cs_theirs = ours.find("CoSimulation").attrib, theirs.find("CoSimulation").attrib
        assert {k: v for k, v in cs.items() if k != "fixedInternalStepSize"} == \
               {k: v for k, v in cs_theirs.items() if k != "fixedInternalStepSize"}
        assert "fixedInternalStepSize" not in cs  # T_in and rate_ratio are settable here
        mine = {v.get("name"): v for v in ours.find("ModelVariables")}
        other = {v.get("name"): v for v in theirs.find("ModelVariables")}
        assert list(mine) == list(other)
        for var, v in mine.items():
            w = other[var]
            assert (v.tag, v.get("valueReference"), v.get("unit"), v.get("start")) == \
                   (w.tag, w.get("valueReference"), w.get("unit"), w.get("start")), (name, var)
            if w.get("variability") == "constant":  # baked into the standalone build's filters
                assert (v.get("causality"), v.get("variability")) == ("parameter", "fixed"), (name, var)
            else:
                assert (v.get("causality"), v.get("variability")) == (w.get("causality"), w.get("variability"))
        assert [(o.tag, o.get("valueReference")) for o in ours.find("ModelStructure")] == \
               [(o.tag, o.get("valueReference")) for o in theirs.find("ModelStructure")]
        assert ours.find("Annotations/Annotation[@type='fracimp-fmu']/Build").get("kind") == "pythonfmu3"


def test_without_a_c_compiler_the_build_refuses(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.warns(UserWarning, match="no C compiler"), pytest.raises(RuntimeError, match="C compiler"):
        build_fmus(tmp_path, ["MotorPlant"], fmi_version=3)
    assert not [p for p in tmp_path.iterdir() if p.suffix == ".fmu"]


def test_set_bakes_the_start_values_and_fits_as_the_fmi2_build(tmp_path):
    """``--set`` on the FMI 3.0 build: the start value in the modelDescription, and the same baked fit and
    coefficients as the FMI 2.0 build with the same value."""
    starts = {"FractionalImpedance": {"r": 0.8}}
    got = {version: build_fmus(tmp_path / str(version), ["FractionalImpedance"], starts=starts,
                               fmi_version=version)[0] for version in (2, 3)}

    def baked(fmu):
        with zipfile.ZipFile(fmu) as z:
            files = {Path(n).name: z.read(n) for n in z.namelist()
                     if n.endswith(("data/baked_fits.json", ".coefficients.json"))}
            root = ET.fromstring(z.read("modelDescription.xml"))
        r = next(v for v in root.iter() if v.get("name") == "r")
        return {"r": r[0].get("start") if len(r) else r.get("start"),
                **{("coefficients" if k.endswith(".coefficients.json") else k): v for k, v in files.items()}}

    fmi2, fmi3 = baked(got[2]), baked(got[3])
    assert fmi3["r"] == "0.8" and set(fmi3) == {"r", "baked_fits.json", "coefficients"}
    assert fmi3 == fmi2


def test_a_python_host_exits_cleanly_with_instances_left(fmi3):
    """pythonfmu 0.7.0 can abort at exit (DESIGN.md §7); an FMI 3.0 FMU left instantiated and stepped does not."""
    code = ("import sys\nfrom fmpy import extract, read_model_description\nfrom fmpy.fmi3 import FMU3Slave\n"
            "md = read_model_description(sys.argv[1])\n"
            "f = FMU3Slave(guid=md.guid, unzipDirectory=extract(sys.argv[1]), modelIdentifier=md.coSimulation"
            ".modelIdentifier, instanceName='left')\n"
            "f.instantiate(); f.enterInitializationMode(); f.exitInitializationMode(); f.doStep(0.0, 5e-4)\n"
            "print('stepped', flush=True)\n")
    for name in NAMES:
        done = subprocess.run([sys.executable, "-c", code, str(fmi3[name])], capture_output=True, text=True,
                              timeout=120)
        assert (done.returncode, done.stdout) == (0, "stepped\n"), done.stderr[-2000:]


@pytest.mark.parametrize("name", NAMES)
def test_random_call_sequences_never_crash_and_every_refusal_says_why(case, fmi3, name):
    """Seeded random FMI 3.0 call sequences (fmu_cases/case_fuzz3.py: unknown value references, nValues
    unlike nValueReferences, NULL arrays and results, NaN, bad steps, foreign and junk FMU states, calls
    out of order, functions the FMU has not): the child survives, and no call returns a non-OK status
    without a message."""
    result = case("case_fuzz3.py", {"fmu": str(fmi3[name]), "seed": 17, "cases": 50, "calls": 40})
    assert result["calls"] == 2000
    assert result["silent"] == []
    assert result["_returncode"] == 0
