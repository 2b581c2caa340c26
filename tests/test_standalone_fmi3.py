"""FMI 3.0 standalone FMUs (``fracimp build --standalone --fmi-version 3 [--clocks]``): the closed loops of
the FMI 2.0 standalone FMUs to the bit, A (no clocks) and B (input and output clocks, ticked by hand in
Event Mode), fmpy's FMI 3.0 validator, plain gcc on their own sources, and the argument checks.

No Python inside the FMUs: they load in this process (fmpy's FMU2Slave / FMU3Slave)."""

import math
import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from fracimp_fmu.fmi.standalone import build_standalone

CONTROLLERS = ("FractionalImpedance", "DobPowerAssist")
NAMES = (*CONTROLLERS, "MotorPlant")
GCC = shutil.which("gcc")
H_PLANT, H_CTRL, N_CTRL = 1e-4, 5e-4, 600  # 0.3 s; the controllers' fast tick is 0.5 ms


@pytest.fixture(scope="module")
def builds(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmi3")
    return {kind: {p.stem: p for p in build_standalone(out / kind, NAMES, fmi_version=version, clocks=clocks)}
            for kind, version, clocks in (("2", 2, False), ("A", 3, False), ("B", 3, True))}


class Fmu:
    """One FMU in the loop, by variable name, FMI 2.0 or 3.0."""

    def __init__(self, path, event_mode=False, log=None):
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.v3 = self.md.fmiVersion == "3.0"
        unzipdir = extract(str(path))
        if self.v3:
            self.f = FMU3Slave(guid=self.md.guid, unzipDirectory=unzipdir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=path.stem)
            if log is None:
                self.f.instantiate(eventModeUsed=event_mode)
            else:
                self.f.instantiate(eventModeUsed=event_mode,
                                   logMessage=lambda env, status, category, message: log.append(message.decode()))
            self.f.enterInitializationMode(startTime=0.0)
            self.f.exitInitializationMode()
            if event_mode:  # the initial event: no clock ticks
                self.f.updateDiscreteStates()
                self.f.enterStepMode()
        else:
            self.f = FMU2Slave(guid=self.md.guid, unzipDirectory=unzipdir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=path.stem)
            self.f.instantiate()
            self.f.setupExperiment(startTime=0.0)
            self.f.enterInitializationMode()
            self.f.exitInitializationMode()

    def set(self, **values):
        vrs, xs = [self.vr[n] for n in values], list(values.values())
        (self.f.setFloat64 if self.v3 else self.f.setReal)(vrs, xs)

    def get(self, *names):
        return (self.f.getFloat64 if self.v3 else self.f.getReal)([self.vr[n] for n in names])

    def close(self):
        self.f.terminate()
        self.f.freeInstance()


def _loop(plant_path, ctrl_path, clocked=False):
    """Plant (step 0.1 ms) and controller (step 0.5 ms) with a human force, position fed back; B's
    clocks ticked by hand: inClock every 1 ms, outClock every 0.5 ms, both at once on the 1 ms grid."""
    plant, ctrl = Fmu(plant_path), Fmu(ctrl_path, event_mode=clocked)
    rate = round(1e-3 / H_CTRL)
    rows = []
    for k in range(N_CTRL):
        t = k * H_CTRL
        x, = plant.get("x")
        if clocked:
            ctrl.f.enterEventMode()
            ticking = ["outClock"] + (["inClock"] if k % rate == 0 else [])
            ctrl.f.setClock([ctrl.vr[c] for c in ticking], [True] * len(ticking))
            if "inClock" in ticking:  # x is clocked by inClock: set only while it is active (FMI 3.0 §2.2.8)
                ctrl.set(x=x)
            ctrl.f.updateDiscreteStates()
            F, = ctrl.get("F_m")
            ctrl.f.enterStepMode()
            ctrl.f.doStep(t, H_CTRL)
            assert ctrl.get("F_m") == [F]  # held in Step Mode
        else:
            ctrl.set(x=x)
            ctrl.f.doStep(t, H_CTRL)
            F, = ctrl.get("F_m")
        for j in range(round(H_CTRL / H_PLANT)):
            tp = t + j * H_PLANT
            plant.set(F_m=F, F_h=5.0 * math.sin(2 * math.pi * 2.0 * tp))
            plant.f.doStep(tp, H_PLANT)
        rows.append([x, F, *plant.get("x", "v")])
    plant.close()
    ctrl.close()
    return np.array(rows)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_fmi3_loops_are_the_fmi2_loops_bit_for_bit(builds, name):
    want = _loop(builds["2"]["MotorPlant"], builds["2"][name])
    assert np.abs(want[:, 1]).max() > 0
    a = _loop(builds["A"]["MotorPlant"], builds["A"][name])
    b_internal = _loop(builds["B"]["MotorPlant"], builds["B"][name])  # eventModeUsed = false: its own ticks
    b_clocked = _loop(builds["B"]["MotorPlant"], builds["B"][name], clocked=True)
    assert np.array_equal(a, want)
    assert np.array_equal(b_internal, want)
    assert np.array_equal(b_clocked, want)


def test_a_and_b_run_in_fmpy_simulate_fmu_as_the_fmi2_build(builds):
    time = np.arange(0.0, 0.05, 1e-3)
    signal = np.array(list(zip(time, 1e-3 * np.sin(2 * np.pi * 20.0 * time))), dtype=[("time", float), ("x", float)])
    args = dict(stop_time=0.05, output_interval=5e-4, input=signal)
    want = simulate_fmu(str(builds["2"]["FractionalImpedance"]), **args)
    assert np.abs(want["F_m"]).max() > 0
    for kind in ("A", "B"):  # B falls back to its own ticks (simulate_fmu uses no Event Mode)
        got = simulate_fmu(str(builds[kind]["FractionalImpedance"]), **args)
        assert np.array_equal(got["F_m"], want["F_m"]) and np.array_equal(got["v_est"], want["v_est"]), kind


@pytest.mark.parametrize("kind", ("A", "B"))
def test_fmpy_fmi3_validator_passes(builds, kind):
    for path in builds[kind].values():
        assert validate_fmu(str(path)) == [], path.name


def _variables(path):
    import xml.etree.ElementTree as ET

    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return root, {v.get("name"): v for v in root.find("ModelVariables")}


def test_b_declares_its_clocks_and_the_plant_has_none(builds):
    root, by_name = _variables(builds["B"]["DobPowerAssist"])
    assert root.find("CoSimulation").get("hasEventMode") == "true"
    clocks = [by_name[n] for n in ("inClock", "outClock")]
    assert [(c.tag, c.get("causality"), c.get("intervalVariability"), float(c.get("intervalDecimal")))
            for c in clocks] == [("Clock", "input", "constant", 1e-3), ("Clock", "input", "constant", 5e-4)]
    assert by_name["x"].get("clocks") == clocks[0].get("valueReference")
    for out in ("F_m", "F_h_est", "v_est", "v_ref"):
        assert by_name[out].get("clocks") == clocks[1].get("valueReference")
    root, plant = _variables(builds["B"]["MotorPlant"])
    assert root.find("CoSimulation").get("hasEventMode") == "false"
    assert not [v for v in plant.values() if v.tag == "Clock" or v.get("clocks")]


@pytest.mark.skipif(GCC is None, reason="needs gcc")
@pytest.mark.parametrize("kind", ("A", "B"))
def test_rebuilt_from_its_own_sources_with_plain_gcc(builds, kind, tmp_path):
    path = builds[kind]["FractionalImpedance"]
    with zipfile.ZipFile(path) as z:
        z.extractall(tmp_path)
    src = tmp_path / "sources"
    binary = tmp_path / "binaries" / "x86_64-linux" / "FractionalImpedance.so"
    binary.unlink()
    files = [f"sources/{f.get('name')}" for f in _build_description(src)]
    subprocess.run([GCC, "-std=c99", "-pedantic", "-Wall", "-Werror", "-shared", "-fPIC",
                    *(str(tmp_path / f) for f in files), "-o", str(binary), "-lm"], check=True, capture_output=True)
    rebuilt = tmp_path / "rebuilt.fmu"
    shutil.make_archive(str(rebuilt.with_suffix("")), "zip", tmp_path, ".")
    rebuilt = rebuilt.with_suffix(".zip").rename(rebuilt)
    assert np.array_equal(_loop(builds[kind]["MotorPlant"], rebuilt), _loop(builds[kind]["MotorPlant"], path))


@pytest.mark.skipif(shutil.which("nm") is None, reason="needs nm")
def test_the_binary_exports_the_fmi3_functions_only_and_needs_libc_and_libm(builds, tmp_path):
    with zipfile.ZipFile(builds["B"]["FractionalImpedance"]) as z:
        binary = z.extract("binaries/x86_64-linux/FractionalImpedance.so", tmp_path)
    symbols = subprocess.run(["nm", "-D", "--defined-only", binary], capture_output=True, text=True, check=True)
    names = {line.split()[-1] for line in symbols.stdout.splitlines()}
    assert {"fmi3InstantiateCoSimulation", "fmi3DoStep", "fmi3SetClock", "fmi3UpdateDiscreteStates"} <= names
    assert not {n for n in names if not n.startswith("fmi3")}, names  # the FMI 2.0 layer is internal
    needed = subprocess.run(["readelf", "-d", binary], capture_output=True, text=True, check=True).stdout
    assert {line.split("[")[1].split("]")[0] for line in needed.splitlines() if "(NEEDED)" in line} <= {
        "libc.so.6", "libm.so.6"}


def test_a_wrong_instantiation_token_is_refused_with_fmi3_words(builds):
    path, log = builds["A"]["MotorPlant"], []
    f = FMU3Slave(guid="{not-ours}", unzipDirectory=extract(str(path)), modelIdentifier="MotorPlant",
                  instanceName="t")
    with pytest.raises(Exception, match="Failed to instantiate"):
        f.instantiate(logMessage=lambda env, status, category, message: log.append(message.decode()))
    assert len(log) == 1 and log[0].startswith("fmi3InstantiateCoSimulation: instantiationToken = {not-ours} "
                                               "does not match"), log


def _build_description(src):
    import xml.etree.ElementTree as ET

    return ET.parse(src / "buildDescription.xml").getroot().iter("SourceFile")


def _errors(path, calls):
    """Run ``calls(fmu, vr, log)`` on an instance in Step Mode; returns the logged errors."""
    log = []
    md = read_model_description(str(path))
    f = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=path.stem, instanceName="e")
    f.instantiate(logMessage=lambda env, status, category, message: log.append((status, message.decode())))
    f.enterInitializationMode(startTime=0.0)
    f.exitInitializationMode()
    calls(f, {v.name: v.valueReference for v in md.modelVariables}, log)
    f.terminate()
    f.freeInstance()
    return log


def test_argument_errors_are_refused_and_nothing_is_applied(builds):
    from ctypes import c_size_t

    from fmpy.fmi3 import fmi3Float64, fmi3ValueReference

    def calls(f, vr, log):
        vrs = (fmi3ValueReference * 2)(vr["x"], vr["v_ref"])
        values = (fmi3Float64 * 2)(0.25, 0.5)
        assert f.dll.fmi3SetFloat64(f.component, vrs, c_size_t(2), values, c_size_t(1)) == 3  # short: fmi3Error
        assert f.getFloat64([vr["x"], vr["v_ref"]]) == [0.0, 0.0]
        with pytest.raises(Exception):
            f.setFloat64([vr["F_m"]], [1.0])  # an output
        with pytest.raises(Exception):
            f.getInt32([vr["x"]])  # a Float64 as Int32
        with pytest.raises(Exception):
            f.setFloat64([vr["x"]], [float("nan")])  # a value error: kept
        with pytest.raises(Exception):
            f.doStep(0.0, 5e-4)
        assert f.getFloat64([vr["time"]]) == [0.0]

    log = _errors(builds["A"]["FractionalImpedance"], calls)
    messages = [m for _, m in log]
    assert any("nValues = 1 must equal nValueReferences = 2" in m for m in messages)
    assert any(m.startswith("fmi3SetFloat64: output F_m cannot be set") for m in messages)
    assert any("fmi3GetInt32: value reference 0 is not a variable of type Int32" in m for m in messages)
    assert any("fmi3DoStep" in m and "earlier error" in m for m in messages)
    assert not any("fmi2" in m for m in messages), messages


def test_b_without_event_mode_refuses_clocks_and_a_refuses_event_mode(builds):
    def calls(f, vr, log):
        with pytest.raises(Exception):
            f.setClock([vr["inClock"]], [True])
        with pytest.raises(Exception):
            f.enterEventMode()

    log = _errors(builds["B"]["FractionalImpedance"], calls)
    assert any("Event Mode (eventModeUsed = true)" in m for _, m in log)
    md = read_model_description(str(builds["A"]["FractionalImpedance"]))
    f = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(builds["A"]["FractionalImpedance"])),
                  modelIdentifier="FractionalImpedance", instanceName="a")
    with pytest.raises(Exception, match="Failed to instantiate"):
        f.instantiate(eventModeUsed=True)


def test_clocks_without_standalone_are_refused(tmp_path):
    """The FMI 3.0 pythonfmu build (tests/test_pythonfmu3.py) has no clocks: pythonfmu3 implements none."""
    done = subprocess.run([sys.executable, "-m", "fracimp_fmu.cli", "build", "--fmi-version", "3", "--clocks",
                           "--out", str(tmp_path)], capture_output=True, text=True)
    assert done.returncode != 0
    assert "pythonfmu3" in done.stderr and "no clocks" in done.stderr and "--standalone" in done.stderr
    assert not list(tmp_path.iterdir())


def test_b_clocked_state_round_trip_serialized(builds):
    ctrl = Fmu(builds["B"]["DobPowerAssist"], event_mode=True)
    f, vr = ctrl.f, ctrl.vr

    def ticks(k0, k1):
        out = []
        for k in range(k0, k1):
            f.enterEventMode()
            ticking = ["outClock"] + (["inClock"] if k % 2 == 0 else [])
            f.setClock([vr[c] for c in ticking], [True] * len(ticking))
            if "inClock" in ticking:
                ctrl.set(x=1e-3 * math.sin(0.05 * k))
            f.updateDiscreteStates()
            out.append(ctrl.get("F_m", "v_est"))
            f.enterStepMode()
            f.doStep(k * H_CTRL, H_CTRL)
        return out

    ticks(0, 101)  # ends after an output tick without an input tick
    state = f.getFMUState()
    data = f.serializeFMUState(state)
    want = ticks(101, 200)
    f.setFMUState(f.deserializeFMUState(data))
    assert ticks(101, 200) == want
    assert np.abs(np.array(want)).max() > 0
    ctrl.close()


def test_b_in_event_mode_refuses_bad_calls_and_stays_usable(builds):
    log = []
    ctrl = Fmu(builds["B"]["FractionalImpedance"], event_mode=True, log=log)
    f, vr = ctrl.f, ctrl.vr
    with pytest.raises(Exception):
        f.doStep(0.0, float("nan"))  # h not finite
    with pytest.raises(Exception):
        f.doStep(1e-3, H_CTRL)  # not where the instance is
    with pytest.raises(Exception):
        f.setClock([vr["inClock"]], [True])  # Step Mode
    f.doStep(0.0, H_CTRL)
    f.enterEventMode()
    f.setClock([vr["inClock"], vr["outClock"]], [True, True])  # at 0.5 ms: inClock is off its grid
    with pytest.raises(Exception):
        f.updateDiscreteStates()
    with pytest.raises(Exception):
        f.doStep(H_CTRL, H_CTRL)  # in Event Mode
    f.setClock([vr["outClock"]], [True])  # outClock's first tick is due at 0, not at 0.5 ms
    with pytest.raises(Exception):
        f.updateDiscreteStates()
    assert ctrl.get("F_m") == [0.0]
    f.enterStepMode()
    f.doStep(H_CTRL, H_CTRL)  # still usable
    ctrl.close()
    expected = ["h is outside the allowed range",
                "the step must start where the last one ended", "clocks are set only in Event Mode",
                "inClock ticked at t = 0.00050000000000000001 s, off its grid",
                "fmi3DoStep: called in Event Mode", "outClock ticked at t = 0.00050000000000000001 s, off its grid "
                "(its tick is due at t = 0 s"]
    assert len(log) == len(expected) and all(e in m for e, m in zip(expected, log)), log


def test_a_built_in_constant_says_how_to_rebuild_this_build(builds):
    def calls(f, vr, log):
        with pytest.raises(Exception):
            f.setFloat64([vr["r"]], [0.8])

    log = _errors(builds["B"]["FractionalImpedance"], calls)
    assert any("rebuild it: fracimp build --standalone --fmi-version 3 --clocks --set FractionalImpedance.r=0.8"
               in m for _, m in log), log


def test_the_dob_tick_grid_is_settable_without_clocks_and_built_in_with_them(builds):
    """A (no clocks): T_in is a fixed parameter as in the FMI 2.0 build, so no fixedInternalStepSize; B: the
    clocks' intervals are constant, so T_in is a constant and setting it says how to rebuild."""
    root, a = _variables(builds["A"]["DobPowerAssist"])
    assert (a["T_in"].get("causality"), a["T_in"].get("variability")) == ("parameter", "fixed")
    assert root.find("CoSimulation").get("fixedInternalStepSize") is None
    root, b = _variables(builds["B"]["DobPowerAssist"])
    assert (b["T_in"].get("causality"), b["T_in"].get("variability")) == ("local", "constant")

    def calls(f, vr, log):
        with pytest.raises(Exception):
            f.setFloat64([vr["T_in"]], [2e-3])

    log = _errors(builds["B"]["DobPowerAssist"], calls)
    assert any("fracimp build --standalone --fmi-version 3 --clocks --set DobPowerAssist.T_in=0.002" in m
               for _, m in log), log
