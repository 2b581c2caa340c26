"""Standalone FMUs (generated C, no Python): the same numbers as the Python cores, built from their own
sources with plain gcc, nothing but libc and libm, no allocation per step.

The standalone FMUs hold no Python, so these tests load them in this process (fmpy's FMU2Slave); the
comparisons with the pythonfmu FMUs run those in child processes (tests/test_standalone_vs_pythonfmu.py).
"""

import ctypes
import json
import random
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from fracimp_fmu import control
from fracimp_fmu.fmi.standalone import build_model, build_standalone
from fracimp_fmu.fmi.standalone.cgen import c_double

PRODUCT = ("FractionalImpedance", "DobPowerAssist", "MotorPlant")
GCC = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(GCC is None, reason="needs gcc")


@pytest.fixture(scope="session")
def standalone(tmp_path_factory):
    out = tmp_path_factory.mktemp("standalone")
    return {p.stem: p for p in build_standalone(out)}


def _slave(path, unzipdir=None, name="a"):
    md = read_model_description(str(path))
    unzipdir = unzipdir or extract(str(path))
    f = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    return md, f


def _run_random(path, core, n=400, unzipdir=None, params=None):
    """Step the FMU and the core side by side on random inputs and step sizes; outputs of both."""
    md, f = _slave(path, unzipdir)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    for name, value in (params or {}).items():
        (f.setString if isinstance(value, str) else f.setInteger if isinstance(value, int) else f.setReal)(
            [vr[name]], [value])
    f.exitInitializationMode()
    ins, outs = [vr[p.name] for p in core.INPUTS], [vr[p.name] for p in core.OUTPUTS]
    multirate = hasattr(core, "fast_period")
    h0 = core.fast_period if multirate else 1e-4
    rng = random.Random(5)
    t, got, want = 0.0, [], []
    for _ in range(n):
        u = [rng.gauss(0, 1e-3) for _ in ins]
        h = h0 * rng.choice([1, 2, 3])
        f.setReal(ins, u)
        f.doStep(t, h)  # fmpy raises on a status other than OK
        got.append(list(f.getReal(outs)))
        want.append(core.step(t, h, u) if multirate else core.step(h, *u))
        t += h
    f.terminate()
    f.freeInstance()
    return np.array(got), np.array(want)


@pytest.mark.parametrize("name", PRODUCT)
def test_standalone_fmus_step_as_the_python_cores_bit_for_bit(standalone, name):
    got, want = _run_random(standalone[name], getattr(control, name)())
    assert np.abs(want).max() > 0
    assert np.array_equal(got, want)


def test_runtime_parameters_are_read_by_the_c(standalone):
    """A tunable parameter (and the derivative filter computed from f_d in C) give the core's numbers."""
    params = {"K_d": 800.0, "B_d": 12.0, "M_d": 0.05, "f_d": 180.0}
    got, want = _run_random(standalone["FractionalImpedance"], control.FractionalImpedance(**params), n=600,
                            params=params)
    assert np.array_equal(got, want)
    got, want = _run_random(standalone["MotorPlant"], control.MotorPlant(M=0.8, B=0.0, x0=0.01), n=300,
                            params={"M": 0.8, "B": 0.0, "x0": 0.01})
    assert np.array_equal(got, want)


def test_set_values_are_built_in(tmp_path):
    """``--set`` values that change the filters are built in (constants), the rest are start values."""
    params = {"r": 0.75, "K_d": 5000.0}  # a fitted 1/s^0.75 (from the shipped table)
    path = build_model("FractionalImpedance", tmp_path, params)
    md = read_model_description(str(path))
    by_name = {v.name: v for v in md.modelVariables}
    assert (by_name["r"].causality, by_name["r"].variability, by_name["r"].start) == ("local", "constant", "0.75")
    assert (by_name["K_d"].causality, by_name["K_d"].variability, by_name["K_d"].start) == \
        ("parameter", "fixed", "5000.0")
    got, want = _run_random(path, control.FractionalImpedance(**params), n=400)
    assert np.array_equal(got, want)


@pytest.mark.parametrize("built", [{}, {"q": 3.0, "K_m": 50.0, "r_m": 1.0}])
def test_dob_parameters_that_need_no_fit_are_settable(standalone, built, tmp_path):
    """The DOB's Q and P_M discretisations computed in C (blocks.c, _zoh/_expm step by step) when its
    parameters change: the closed loop of the core to 1e-12 (bit for bit where the C library adds in
    numpy's order)."""
    path = standalone["DobPowerAssist"] if not built else build_model("DobPowerAssist", tmp_path, built)
    for params in ({"M_n": 0.7, "B_n": 1.3, "tau_q": 0.02, "M_m": 0.2, "B_m": 0.5, "A": 80.0}, {"tau_q": 0.003},
                   {"q": 2.0, "tau_q": 0.004}, {"q": 10.0, "tau_q": 0.001}):  # another Q chain: its own tick
        got, want = _run_random(path, control.DobPowerAssist(**{**built, **params}), n=500, params=params)
        assert np.all(np.abs(got - want).max(axis=0) <= 1e-12 * np.abs(want).max(axis=0)), params
    assert "--set DobPowerAssist.q=VALUE" in _refused(path, {"q": 1.5}, at_init=True)  # a fit


@pytest.mark.parametrize("name", PRODUCT)
def test_fmpy_validator_passes(standalone, name):
    assert validate_fmu(str(standalone[name])) == []


def _rebuild(path, dest):
    """Compile the FMU's own sources with plain gcc, as a user on another machine would."""
    src = dest / "sources"
    with zipfile.ZipFile(path) as z:
        for member in z.namelist():
            if member.startswith("sources/"):
                z.extract(member, dest)
    binary = dest / "binaries" / "linux64" / f"{path.stem}.so"
    binary.parent.mkdir(parents=True)
    cmd = [GCC, "-std=c99", "-pedantic", "-Wall", "-Werror", "-shared", "-fPIC", *map(str, src.glob("*.c")),
           "-o", str(binary), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    with zipfile.ZipFile(path) as z:
        z.extract("modelDescription.xml", dest)
    return binary


@needs_gcc
@pytest.mark.parametrize("name", PRODUCT)
def test_rebuilt_from_its_own_sources_with_plain_gcc_it_runs_the_same(standalone, name, tmp_path):
    binary = _rebuild(standalone[name], tmp_path)
    got, want = _run_random(standalone[name], getattr(control, name)(), n=500, unzipdir=str(tmp_path))
    assert np.array_equal(got, want)
    needed = subprocess.run(["readelf", "-d", str(binary)], capture_output=True, text=True, check=True).stdout
    libs = sorted(line.split("[")[1].split("]")[0] for line in needed.splitlines() if "(NEEDED)" in line)
    assert set(libs) <= {"libc.so.6", "libm.so.6"}, libs


@needs_gcc
def test_shipped_binary_needs_no_python(standalone, tmp_path):
    for name, path in standalone.items():
        with zipfile.ZipFile(path) as z:
            z.extract(f"binaries/linux64/{name}.so", tmp_path)
            md = z.read("modelDescription.xml").decode()
            listed = sorted(n[len("sources/"):] for n in z.namelist() if n.startswith("sources/") and n.endswith(".c"))
        for f in listed:
            assert f'<File name="{f}"' in md
        out = subprocess.run(["ldd", str(tmp_path / "binaries" / "linux64" / f"{name}.so")], capture_output=True,
                             text=True).stdout
        assert "python" not in out.lower(), out


@needs_gcc
def test_derivative_filter_in_c_is_the_python_one_to_the_bit(standalone, tmp_path):
    from fracimp_fmu.control.impedance import _Biquad, derivative_filter

    binary = _rebuild(standalone["FractionalImpedance"], tmp_path)  # plain gcc: every symbol visible
    lib = ctypes.CDLL(str(binary))
    lib.fracimp_derivative_filter.argtypes = [ctypes.c_double, ctypes.c_double, ctypes.POINTER(ctypes.c_double)]
    for f_d, T in [(250.0, 1e-3), (1.0, 1e-3), (499.0, 1e-3), (33.3, 2.5e-4), (1e3, 1e-4)]:
        out = (ctypes.c_double * 9)()
        lib.fracimp_derivative_filter(f_d, T, out)
        num, den = derivative_filter(f_d, T)
        want = list(_Biquad("b", num, den).consts().values())
        assert [c_double(v) for v in out] == [c_double(v) for v in want], (f_d, T)


@needs_gcc
@pytest.mark.parametrize("controller", ["FractionalImpedance", "DobPowerAssist"])
def test_ten_million_steps_in_the_c_master_allocate_nothing(standalone, controller, tmp_path):
    """bench/cmaster.c under an LD_PRELOAD allocation counter (tests/cmalloc/count.c): 10^7 plant steps
    (and 2 10^6 controller steps) make exactly the allocations of 10^3 steps, those of set-up."""
    import fmpy

    here = Path(__file__).parent
    counter, master = tmp_path / "count.so", tmp_path / "cmaster"
    subprocess.run([GCC, "-O2", "-shared", "-fPIC", str(here / "cmalloc" / "count.c"), "-o", str(counter), "-ldl"],
                   check=True)
    subprocess.run([GCC, "-O2", f"-I{Path(fmpy.__file__).parent / 'c-code'}", str(here.parent / "bench" / "cmaster.c"),
                    "-o", str(master), "-ldl", "-lm"], check=True)
    dirs, guids = {}, {}
    for name in ("MotorPlant", controller):
        dirs[name] = extract(str(standalone[name]), str(tmp_path / name))
        guids[name] = read_model_description(str(standalone[name])).guid
    vr = {name: {v.name: v.valueReference for v in read_model_description(str(standalone[name])).modelVariables}
          for name in dirs}
    counts = []
    for steps in (10**3, 10**7):
        cmd = [str(master), dirs["MotorPlant"], "MotorPlant", guids["MotorPlant"], dirs[controller], controller,
               guids[controller], *map(str, (vr["MotorPlant"]["x"], vr["MotorPlant"]["F_m"], vr["MotorPlant"]["F_h"],
                                             vr[controller]["x"], vr[controller]["F_m"], 100000, 5, steps * 100000))]
        done = subprocess.run(cmd, capture_output=True, text=True, env={"LD_PRELOAD": str(counter)}, check=True)
        assert json.loads(done.stdout)["plant_steps"] == steps
        [line] = [x for x in done.stderr.splitlines() if x.startswith("FRACIMP-ALLOCS")]
        counts.append(line)
    assert counts[0] == counts[1], counts


def test_fracimp_check_with_the_cross_check_passes(tmp_path):
    """``fracimp build --standalone`` then ``fracimp check --reference`` (the Cross-Check files the build
    wrote): every rule family passes, the cross-check included."""
    fracimp = str(Path(sys.executable).with_name("fracimp"))
    subprocess.run([fracimp, "build", "--standalone", "--out", str(tmp_path)], check=True, capture_output=True)
    paths = [str(tmp_path / f"{n}.fmu") for n in PRODUCT]
    proc = subprocess.run([fracimp, "check", "--no-progress", "--json", str(tmp_path / "check.json"), "--reference",
                           str(tmp_path / "cross-check"), *paths], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((tmp_path / "check.json").read_text())
    for r in report["fmus"]:
        rules = {f["rule"] for f in r["findings"] if f["outcome"] == "pass"}
        assert r["passed"] and {"crosscheck", "static.fmpy-validate", "dynamic.bad-input",
                                "dynamic.tick-contract"} <= rules, r["model"]


def test_a_grunwald_letnikov_build_computes_its_filter_for_any_fractional_r_in_c(tmp_path):
    """``--set FractionalImpedance.method=gl``: r stays settable, the weights are made in C (bit for bit),
    and ``filter_coefficients`` is the text the core gives of the filter in use (the build's before
    initialisation); r = 0 or 1 (no fractional filter) is refused at initialisation with the rebuild
    command."""
    from fracimp_fmu.fmi.slave import filters_json

    path = build_model("FractionalImpedance", tmp_path, {"method": "gl"})
    md = read_model_description(str(path))
    r = next(v for v in md.modelVariables if v.name == "r")
    text = next(v for v in md.modelVariables if v.name == "filter_coefficients").valueReference
    assert (r.causality, r.variability) == ("parameter", "fixed")
    for value in (0.3, 1.4, 0.5, 0.123456789):
        params = {"r": value, "K_d": 300.0, **({"f_high": 300.0, "order": 7} if value == 0.3 else {})}
        core = control.FractionalImpedance(method="gl", **params)
        got, want = _run_random(path, core, n=200, params=params)
        assert np.array_equal(got, want), value
        _, f = _slave(path)
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.setReal([r.valueReference], [value])
        before = f.getString([text])[0].decode()
        f.exitInitializationMode()
        assert f.getString([text])[0].decode() == filters_json(core), value
        assert before == filters_json(control.FractionalImpedance(method="gl"))  # not prepared yet
        f.freeInstance()
    from fmpy.fmi1 import FMICallException

    _, f = _slave(path)
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.setReal([r.valueReference], [1.0])
    with pytest.raises(FMICallException) as refused:
        f.exitInitializationMode()
    assert refused.value.status == 3  # fmi2Error
    f.freeInstance()
    assert "rate_ratio/(2 T_in)" in _refused(path, {"f_high": 1500.0}, at_init=True)  # f_high: checked, unused


def test_a_grunwald_letnikov_memory_is_sized_at_initialisation(tmp_path):
    """f_low, T_in and rate_ratio of a Grünwald-Letnikov build size its memory (L = 1/(f_low T_in)
    samples, at most 20000, in rate_ratio fast delays), allocated at initialisation through the host's
    allocateMemory: the core's numbers and text bit for bit, a state carries its history whatever the
    memory of the instance it is set in, and memory the host refuses is an fmi2Error that names it."""
    import ctypes

    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                           fmi2CallbackLoggerTYPE)

    from fracimp_fmu.fmi.slave import filters_json

    path = build_model("FractionalImpedance", tmp_path, {"method": "gl"})
    assert {_declared(path)[n] for n in ("f_low", "T_in", "rate_ratio")} == {("parameter", "fixed")}
    small = {"f_low": 20.0, "T_in": 2e-3, "rate_ratio": 4, "r": 0.7, "f_d": 150.0}  # L = 25: 100 fast delays
    for params in (small, {"f_low": 200.0, "f_high": 400.0, "rate_ratio": 1},  # L = 5: the core writes its sums out
                   {"f_low": 0.3, "T_in": 1e-4, "rate_ratio": 3, "f_high": 1000.0}):  # L = 20000, the most
        got, want = _run_random(path, control.FractionalImpedance(method="gl", **params), n=300, params=params)
        assert np.array_equal(got, want), params
    short = {"method": "gl", "f_low": 200.0, "f_high": 400.0}  # L = 5 in 2 delays: the core writes its sums out
    short_path = build_model("FractionalImpedance", tmp_path / "short", short)
    assert _declared(short_path)["f_low"] == ("parameter", "fixed")
    for params in ({}, {"f_low": 20.0, "r": 0.3}):  # the C's loops add as the written-out sums
        core = control.FractionalImpedance(**{**short, **params})
        got, want = _run_random(short_path, core, n=300, params=params)
        assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want)), params

    md, f = _slave(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [vr["F_m"], vr["v_est"]]

    def start(params):
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        for k, v in params.items():
            (f.setInteger if isinstance(v, int) else f.setReal)([vr[k]], [v])
        f.exitInitializationMode()

    def run(t, n):
        rows = []
        for i in range(n):
            f.setReal([vr["x"]], [1e-3 * np.sin(0.1 * i + t)])
            f.doStep(t, 5e-4)
            t += 5e-4
            rows.append(f.getReal(outs))
        return t, rows

    f.instantiate()
    start(small)
    t, _ = run(0.0, 400)
    state = f.getFMUstate()
    data = f.serializeFMUstate(state)
    _, after = run(t, 200)
    assert f.getString([vr["filter_coefficients"]])[0].decode() == filters_json(
        control.FractionalImpedance(method="gl", **small))
    f.reset()
    start({})  # the build's memory: L = 1000 in 2 fast delays
    run(0.0, 10)
    default_state = f.getFMUstate()
    # the weights and the input history, L + 1 each (the FIR keeps no output history)
    assert len(f.serializeFMUstate(default_state)) - len(data) == 8 * (2 * 1001 - 2 * 26)
    for restored in (state, f.deSerializeFMUstate(data)):
        f.setFMUstate(restored)
        assert run(t, 200)[1] == after
    f.freeInstance()

    messages = []
    libc = ctypes.CDLL(None)
    libc.calloc.restype, libc.calloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t, ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, text: messages.append(text.decode()))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(lambda n, size: libc.calloc(n, size) if n * size < 10**6
                                                              else None)  # a host short of memory
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(libc.free)
    md, f = _slave(path)
    f.instantiate(callbacks=callbacks, loggingOn=True)
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    # L = 20000 in 64 fast delays: 2 L + 3 doubles, and the text with the denominator's 64 L zeros (7 MB)
    f.setReal([vr["f_low"]], [0.01])
    f.setInteger([vr["rate_ratio"]], [64])
    with pytest.raises(FMICallException) as refused:
        f.exitInitializationMode()
    assert refused.value.status == 3
    assert "fmi2ExitInitializationMode: cannot allocate" in messages[-1], messages
    assert "the Grunwald-Letnikov memory that f_low, T_in and rate_ratio size" in messages[-1]
    assert "(40003 doubles)" in messages[-1]
    with pytest.raises(FMICallException):
        f.doStep(0.0, 5e-4)
    f.reset()  # usable again
    start(small)
    f.doStep(0.0, 5e-4)
    f.freeInstance()


def _declared(path):
    return {v.name: (v.causality, v.variability) for v in read_model_description(str(path)).modelVariables}


def _refused(path, params, at_init=False):
    """The fmi2Error and its logged message of setting ``params`` (or of initialising with them)."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    md, f = _slave(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    messages = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, text: messages.append(text.decode()))
    f.instantiate(callbacks=callbacks, loggingOn=True)
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    with pytest.raises(FMICallException) as refused:
        for name, value in params.items():
            (f.setString if isinstance(value, str) else f.setInteger if isinstance(value, int) else f.setReal)(
            [vr[name]], [value])
        f.exitInitializationMode()
    f.freeInstance()
    assert refused.value.status == 3 and at_init == (refused.value.function == "fmi2ExitInitializationMode")
    return " ".join(messages)


def test_the_tick_grid_is_settable_where_no_filter_depends_on_it(standalone, tmp_path):
    """T_in and rate_ratio without a fractional filter: the grid, the derivative filter, the DOB's
    discretisations, velocity weights and force history from them in C; the core's numbers (impedance bit
    for bit, DOB to 1e-12; its rate_ratio alone bit for bit). Values that need a fit are still refused with
    the rebuild command."""
    spring = build_model("FractionalImpedance", tmp_path / "spring", {"r": 1.0})
    assert _declared(spring)["T_in"] == _declared(spring)["rate_ratio"] == ("parameter", "fixed")
    params = {"T_in": 2e-3, "rate_ratio": 4, "f_d": 150.0}
    got, want = _run_random(spring, control.FractionalImpedance(r=1.0, **params), n=300, params=params)
    assert np.array_equal(got, want)
    params = {"T_in": 5e-4, "rate_ratio": 1}
    got, want = _run_random(spring, control.FractionalImpedance(r=1.0, **params), n=300, params=params)
    assert np.array_equal(got, want)
    assert "f_d is outside the allowed range (0, 1/(2 T_in))" in _refused(spring, {"T_in": 0.1}, at_init=True)
    params = {"f_low": 2.0, "f_high": 150.0, "order": 5, "rate_ratio": 1}  # no fit: checked, unused
    got, want = _run_random(spring, control.FractionalImpedance(r=1.0, **params), n=100, params=params)
    assert np.array_equal(got, want)
    assert "0 < f_low < f_high" in _refused(spring, {"f_low": 200.0}, at_init=True)
    assert "rate_ratio/(2 T_in)" in _refused(spring, {"f_high": 600.0, "rate_ratio": 1}, at_init=True)
    params = {"r": 0.0, "K_d": 40.0, "T_in": 2e-3, "f_d": 150.0}  # the spring build as a damper: no filter
    got, want = _run_random(spring, control.FractionalImpedance(**params), n=200, params=params)
    assert np.array_equal(got, want)
    assert "--set FractionalImpedance.r=VALUE" in _refused(spring, {"r": 0.5}, at_init=True)  # needs a fit
    params = {"method": "cfe", "r": 0.0}  # checked, unused
    got, want = _run_random(spring, control.FractionalImpedance(**params), n=100, params=params)
    assert np.array_equal(got, want)
    assert "method = 'fit' must be one of multirate, cfe, crone, gl" in _refused(spring, {"method": "fit"})
    md, f = _slave(spring)
    method = next(v.valueReference for v in md.modelVariables if v.name == "method")
    f.instantiate()
    f.setString([method], ["crone"])
    assert f.getString([method]) == [b"crone"]
    f.freeInstance()

    dob = standalone["DobPowerAssist"]
    assert _declared(dob)["T_in"] == _declared(dob)["rate_ratio"] == ("parameter", "fixed")
    assert "f_high is outside the allowed range (f_low, inf)" in _refused(dob, {"f_high": 0.5}, at_init=True)
    for params in ({"T_in": 2e-3}, {"T_in": 2.5e-4, "tau_q": 0.02, "M_m": 0.2, "f_low": 0.5, "order": 7}):
        got, want = _run_random(dob, control.DobPowerAssist(**params), n=400, params=params)
        assert np.all(np.abs(got - want).max(axis=0) <= 1e-12 * np.abs(want).max(axis=0)), params
    for params in ({"rate_ratio": 1}, {"rate_ratio": 5}, {"rate_ratio": 64},  # weights, history length
                   {"r_m": 1.5}):  # K_m = 0: r_m checked, unused
        got, want = _run_random(dob, control.DobPowerAssist(**params), n=200, params=params)
        assert np.array_equal(got, want), params
    params = {"rate_ratio": 64, "T_in": 2e-3}
    got, want = _run_random(dob, control.DobPowerAssist(**params), n=200, params=params)
    assert np.all(np.abs(got - want).max(axis=0) <= 1e-12 * np.abs(want).max(axis=0)), params
    # P_M with one state or two, chosen at initialisation: K_m and r_m settable where nothing is fitted
    assert _declared(dob)["K_m"] == _declared(dob)["r_m"] == ("parameter", "fixed")
    for params in ({"K_m": 3.0, "r_m": 0.0, "T_in": 2e-3}, {"K_m": 50.0, "r_m": 1.0}, {"K_m": 20.0, "r_m": 1.0, "q": 3.0}):
        got, want = _run_random(dob, control.DobPowerAssist(**params), n=400, params=params)
        assert np.all(np.abs(got - want).max(axis=0) <= 1e-12 * np.abs(want).max(axis=0)), params
    assert "--set DobPowerAssist.K_m=VALUE --set DobPowerAssist.r_m=VALUE" in _refused(dob, {"K_m": 5.0}, at_init=True)
    spring = build_model("DobPowerAssist", tmp_path / "dob_spring", {"r_m": 1.0, "K_m": 50.0})
    for params in ({"K_m": 20.0}, {"K_m": 0.0}, {"r_m": 0.0}, {"K_m": 0.0, "r_m": 1.5}):  # the spring dropped
        got, want = _run_random(spring, control.DobPowerAssist(**{"r_m": 1.0, "K_m": 50.0, **params}), n=400,
                                params=params)
        assert np.all(np.abs(got - want).max(axis=0) <= 1e-12 * np.abs(want).max(axis=0)), params
    fitted_pm = build_model("DobPowerAssist", tmp_path / "dob_fitted_pm", {"K_m": 50.0})  # r_m = 0.5: a fit
    assert _declared(fitted_pm)["K_m"] == _declared(fitted_pm)["r_m"] == ("local", "constant")
    assert "--set DobPowerAssist.K_m=0" in _refused(fitted_pm, {"K_m": 0.0})

    fitted = build_model("DobPowerAssist", tmp_path / "fitted", {"q": 1.5})
    assert _declared(fitted)["T_in"] == ("local", "constant")
    assert "--set DobPowerAssist.T_in=0.002" in _refused(fitted, {"T_in": 2e-3})
    assert _declared(fitted)["rate_ratio"] == ("local", "constant")  # the fits run at the build's rate
    assert "--set DobPowerAssist.rate_ratio=4" in _refused(fitted, {"rate_ratio": 4})
    assert _declared(standalone["FractionalImpedance"])["T_in"] == ("local", "constant")  # a fitted 1/s^r
