"""Our FMUs in other importers, built here from their sources (shared/THIRD-PARTY.md), against the cores.

* fmusim (Reference-FMUs, the commit before 7b3fc08 "Remove fmusim"; one binary loads FMI 2.0 and 3.0 FMUs)
  at ``FRACIMP_FMUSIM``: the FMI 3.0 standalone builds A and B (B instantiated with eventModeUsed = false,
  so it ticks by itself), the pythonfmu FMI 3.0 build (A), the FMI 2.0 standalone and pythonfmu builds, each alone with the Cross-Check
  input (fmi/crosscheck.py: sampled on the communication grid, where fmusim's linear interpolation hands
  the FMU the rows, to an ulp: ``x0 + (t - t0) (x1 - x0) / (t1 - t0)`` at ``t = t1``) against the
  Cross-Check reference of the core, to 1e-14 of each signal's largest magnitude (fmusim writes
  ``%.16g``); and B with ``--event-mode-used``, where fmusim sets the clocked inputs in Step Mode and never
  activates a clock: B refuses the inputs (FMI 3.0 §2.2.8) and fmusim stops.
* OMSimulator (acb56d9) at ``FRACIMP_OMSIMULATOR``: A (standalone and pythonfmu) alone, its inputs fed by the SSP table components
  :func:`fracimp_fmu.cosim.export.to_ssp` writes, and the paper's loops through an SSP against our master.
  OMSimulator's time is a float it accumulates (``time + stepSize``, SystemWC.cpp), so its communication
  points drift from ``k h`` (by 1.4e-16 s after 400 steps) and its step sizes vary in the last bits: the
  table interpolates there, so the inputs it hands are not exactly the rows (a controller's outputs are
  then the core's on those inputs, bit for bit), and the plant's exact discretisation sees those step
  sizes (so the loops agree to a few 1e-11 of each signal's range, not to the bit).

* the FMU Compliance Checker (fmuCheck, FMI 1.0 and 2.0 only: its FMI Library 2.0.3 does not read an FMI 3.0
  description) at ``FRACIMP_FMUCHECK``: the FMI 2.0 standalone and pythonfmu builds alone on the Cross-Check
  input, no warning and no error, judged as OMSimulator's runs (its time is accumulated too).

B does not run in OMSimulator acb56d9 (not tested): its fmi4c types a ``Clock`` as Real and fetches it with
``fmi3GetFloat64`` for the result file, which our FMUs refuse, and it frees each variable's ``clocks``
attribute twice when the model is deleted (``double free``, SIGABRT; with the clocks kept out of the results,
B runs to the end as A, then OMSimulator aborts).

Each test is skipped, saying which variable to set, when its tool is not given. The standalone FMUs have
no Python inside; the pythonfmu FMUs run only in fmusim's and fmuCheck's processes, never in this one.
"""

import csv as csv_module
import os
import subprocess
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from fmpy.util import read_csv

from fracimp_fmu.cosim import Signal, System, run_system
from fracimp_fmu.cosim.export import to_ssp
from fracimp_fmu.cosim.system import system_from_dict
from fracimp_fmu.fmi.build import SCRIPTS_DIR, build_fmus, load_slave_class
from fracimp_fmu.fmi.crosscheck import STOP_TIME, reference_run
from fracimp_fmu.fmi.standalone import build_standalone

FMUSIM = os.environ.get("FRACIMP_FMUSIM")
OMSIMULATOR = os.environ.get("FRACIMP_OMSIMULATOR")
FMUCHECK = os.environ.get("FRACIMP_FMUCHECK")
needs_fmusim = pytest.mark.skipif(not FMUSIM, reason="needs fmusim: set FRACIMP_FMUSIM to its binary "
                                                     "(shared/THIRD-PARTY.md)")
needs_omsimulator = pytest.mark.skipif(not OMSIMULATOR, reason="needs OMSimulator: set FRACIMP_OMSIMULATOR to "
                                                               "its binary (shared/THIRD-PARTY.md)")
needs_fmucheck = pytest.mark.skipif(not FMUCHECK, reason="needs the FMU Compliance Checker: set FRACIMP_FMUCHECK "
                                                         "to fmuCheck.linux64 (shared/THIRD-PARTY.md)")
NAMES = ("FractionalImpedance", "DobPowerAssist", "MotorPlant")
CONTROLLERS = NAMES[:2]
ORCHESTRATION = Path(__file__).resolve().parents[1] / "orchestration"
EMPTY_ENV = {"PATH": "/usr/bin:/bin"}  # what a user's tool sees


@pytest.fixture(scope="module")
def builds(tmp_path_factory):
    out = tmp_path_factory.mktemp("hosts")
    built = {"A": build_standalone(out / "A", NAMES, fmi_version=3),
             "B": build_standalone(out / "B", CONTROLLERS, fmi_version=3, clocks=True),
             "2": build_standalone(out / "2", NAMES)}
    return {kind: {p.stem: p for p in paths} for kind, paths in built.items()}


@pytest.fixture(scope="module")
def crosscheck(tmp_path_factory):
    """model -> (input CSV, reference table, step): the Cross-Check run of each core at its defaults."""
    out = tmp_path_factory.mktemp("crosscheck")
    runs = {}
    for name in NAMES:
        inputs, reference, step = reference_run(load_slave_class(SCRIPTS_DIR / f"{name}.py"))
        csv = out / f"{name}_in.csv"
        with open(csv, "w") as f:
            f.write(",".join(inputs.dtype.names) + "\n")
            f.writelines(",".join(repr(float(v)) for v in row) + "\n" for row in inputs)
        runs[name] = (csv, reference, step)
    return runs


@pytest.fixture(scope="module")
def pythonfmu3(tmp_path_factory):
    """The pythonfmu FMUs as FMI 3.0 (``fracimp build --fmi-version 3``)."""
    return {p.stem: p for p in build_fmus(tmp_path_factory.mktemp("pythonfmu3"), NAMES, fmi_version=3)}


def _paths(kind, builds, request):
    """model -> FMU of the build ``kind``; the pythonfmu FMUs (conftest ``fmus``; FMI 3.0: ``pythonfmu3``) are
    built only when asked."""
    if kind == "pythonfmu":
        fmus = request.getfixturevalue("fmus")
        return {n: fmus[n] for n in NAMES}
    if kind == "pythonfmu3":
        return request.getfixturevalue("pythonfmu3")
    return builds[kind]


def _run(cmd, cwd):
    done = subprocess.run(cmd, cwd=cwd, env=EMPTY_ENV, capture_output=True, text=True, timeout=120)
    return done.returncode, done.stdout + done.stderr


def _fmusim(fmu, csv, step, out, *flags):
    code, log = _run([FMUSIM, "--interface-type", "cs", "--output-interval", repr(step), "--stop-time",
                      repr(STOP_TIME), "--input-file", str(csv), "--output-file", str(out), *flags, str(fmu)],
                     out.parent)
    return code, log, read_csv(str(out)) if out.is_file() and code == 0 else None


def _relative(got, want):
    """The largest difference of each signal, relative to the signal's largest magnitude."""
    return {n: float(np.abs(got[n] - want[n]).max() / max(np.abs(want[n]).max(), 1e-300))
            for n in want.dtype.names[1:]}


@needs_fmusim
@pytest.mark.parametrize("kind", ["A", "B", "2", "pythonfmu", "pythonfmu3"])
def test_fmusim_runs_each_fmu_as_its_core(kind, builds, crosscheck, request, tmp_path):
    paths = _paths(kind, builds, request)
    for name, fmu in paths.items():
        csv, reference, step = crosscheck[name]
        code, log, got = _fmusim(fmu, csv, step, tmp_path / f"{name}.csv")
        assert code == 0, (name, log)
        assert len(got) == len(reference) and np.allclose(got["time"], reference["time"], rtol=0, atol=1e-15)
        assert all(np.ptp(reference[n]) > 0 for n in reference.dtype.names[1:])
        worst = _relative(got, reference)
        assert max(worst.values()) < 1e-14, (name, worst)  # printed %.16g; inputs interpolated at the rows


@needs_fmusim
def test_fmusim_event_mode_used_sets_clocked_inputs_b_refuses(builds, crosscheck, tmp_path):
    for name, fmu in builds["B"].items():
        csv, reference, step = crosscheck[name]
        code, log, _ = _fmusim(fmu, csv, step, tmp_path / f"{name}.csv", "--event-mode-used")
        # fmusim sets the CSV's inputs in Step Mode and never calls fmi3SetClock; B refuses a clocked input
        # set while its clock is not active (FMI 3.0 §2.2.8), and fmusim stops
        assert code != 0 and "is clocked by inClock" in log and "not in Step Mode; nothing was set" in log, (name, log)
    csv, reference, step = crosscheck["MotorPlant"]
    code, log, _ = _fmusim(builds["A"]["MotorPlant"], csv, step, tmp_path / "plant.csv", "--event-mode-used")
    assert code != 0 and "eventModeUsed = true, but MotorPlant has no Event Mode" in log


def _read_mat(path):
    """``{name: (t, values)}`` of an OMSimulator result file (the Dymola layout), the last row at each
    communication point (OMSimulator writes one before and one after the inputs are updated)."""
    m = scipy.io.loadmat(str(path))
    width = m["dataInfo"].shape[1]
    names = ["".join(chars).rstrip("\x00 ") for chars in zip(*(row.ljust(width) for row in m["name"]))]
    t = m["data_2"][0]
    last = np.append(np.diff(t) > 1e-9, True)
    return {n: (t[last], np.sign(col) * m["data_2"][abs(col) - 1][last])
            for n, (matrix, col) in zip(names, m["dataInfo"][:2].T) if matrix == 2}


def _omsimulator(system, tmp_path, name):
    ssp = to_ssp(system, tmp_path / f"{name}.ssp")
    step = min(i.step for i in system.instances)
    code, log = _run([OMSIMULATOR, f"--stopTime={system.stop_time!r}", f"--stepSize={step!r}",
                      f"--resultFile={name}.mat", f"--tempDir={tmp_path}", ssp.name], tmp_path)
    assert code == 0, log
    return _read_mat(tmp_path / f"{name}.mat")


def _core_outputs(name, t, u):
    """The outputs of ``name``'s core at its defaults, stepped over the points ``t`` with inputs ``u``."""
    core_cls = load_slave_class(SCRIPTS_DIR / f"{name}.py").core
    core = core_cls(**{p.name: p.default for p in core_cls.PARAMETERS}, t0=0.0)
    rows = [core.output_values()]
    for k in range(len(t) - 1):
        core.step(t[k], t[k + 1] - t[k], u[k])
        rows.append(core.output_values())
    return np.array(rows)


def _as_its_core(name, crosscheck, t, handed, outputs):
    """Judge a host's run of ``name`` alone on the Cross-Check input: ``t`` its communication points,
    ``handed`` the inputs it set for each step (a row per step), ``outputs`` its recorded outputs by name.
    The host hands the input rows interpolated at its points (drifting from ``k h``), within slope times
    drift; the outputs are the reference's to 1e-12 of their range; a controller's (its ticks counted, not
    timed) are the core's on the handed inputs, to the bit."""
    csv, reference, _ = crosscheck[name]
    inputs = read_csv(str(csv))
    assert len(t) == len(reference) and np.allclose(t, reference["time"], rtol=0, atol=1e-14)
    drift = np.abs(t - reference["time"]).max()
    for j, var in enumerate(inputs.dtype.names[1:]):
        u = inputs[var]
        slope = np.abs(np.diff(u) / np.diff(inputs["time"])).max()
        bound = slope * drift + 4 * np.finfo(float).eps * np.abs(u).max()
        assert np.abs(handed[:, j] - u[:-1]).max() <= bound, (name, var)
    for n in reference.dtype.names[1:]:
        assert np.abs(outputs[n] - reference[n]).max() < 1e-12 * np.ptp(reference[n]), (name, n)
    if name in CONTROLLERS:
        want = _core_outputs(name, t, handed)
        for j, n in enumerate(reference.dtype.names[1:]):
            assert np.array_equal(outputs[n], want[:, j]), (name, n)


def _ports(name):
    """The names of the inputs and of the outputs of ``name``."""
    core = load_slave_class(SCRIPTS_DIR / f"{name}.py").core
    return [p.name for p in core.INPUTS], [p.name for p in core.OUTPUTS]


@needs_omsimulator
@pytest.mark.parametrize("kind", ["A", "pythonfmu3"])
def test_omsimulator_runs_a_alone_as_its_core(kind, builds, crosscheck, request, tmp_path):
    for name, fmu in _paths(kind, builds, request).items():
        csv, reference, step = crosscheck[name]
        ins, outs = _ports(name)
        system = System(start_time=0.0, stop_time=STOP_TIME).add("fmu", fmu, step)
        for var in ins:
            system.drive(f"fmu.{var}", Signal("table", {"file": str(csv), "column": var}))
        got = {k.removeprefix(f"{name}.root.fmu."): v for k, v in _omsimulator(system, tmp_path, name).items()}
        handed = np.stack([got[var][1][:-1] for var in ins], axis=1)  # the last row at a point: after the inputs
        _as_its_core(name, crosscheck, got[outs[0]][0], handed, {n: got[n][1] for n in outs})


@needs_fmucheck
@pytest.mark.parametrize("kind", ["2", "pythonfmu"])
def test_fmucheck_passes_each_fmi2_fmu_and_runs_it_as_its_core(kind, builds, crosscheck, request, tmp_path):
    paths = _paths(kind, builds, request)
    for name, fmu in paths.items():
        csv, _, step = crosscheck[name]
        ins, outs = _ports(name)
        out, report = tmp_path / f"{name}.csv", tmp_path / f"{name}.log"
        code, log = _run([FMUCHECK, "-h", repr(step), "-s", repr(STOP_TIME), "-n", "0", "-f", "-i", str(csv),
                          "-o", str(out), "-e", str(report), str(fmu)], tmp_path)
        assert code == 0, (name, log)
        assert ("FMU reported:\n\t0 warning(s) and error(s)\nChecker reported:\n\t0 Warning(s)\n\t0 Error(s)"
                in report.read_text()), (name, report.read_text()[-2000:])
        with open(out, newline="") as f:
            rows = list(csv_module.reader(f))  # every variable (-f), a String among them
        columns = {n: np.array([row[j] for row in rows[1:]], dtype=float) for j, n in enumerate(rows[0])
                   if n in ("time", *ins, *outs)}
        handed = np.stack([columns[var][1:] for var in ins], axis=1)  # a row is written after its step
        _as_its_core(name, crosscheck, columns["time"], handed, {n: columns[n] for n in outs})


@needs_omsimulator
@pytest.mark.parametrize("loop", ["impedance_loop", "power_assist"])
def test_omsimulator_runs_the_papers_loops_with_a_as_our_master(loop, builds, tmp_path):
    doc = tomllib.loads((ORCHESTRATION / f"{loop}.toml").read_text())
    for spec in doc["instances"].values():
        spec["fmu"] = str(builds["A"][Path(spec["fmu"]).stem])
        spec.pop("parameters", None)  # r = 0.5: the built-in default
        spec["step"] = 1e-4  # OMSimulator steps every FMU alike
    doc["experiment"]["stop_time"] = 0.5
    doc["inputs"]["plant.F_h"] = 1.0  # a push from t = 0: a constant, the same in both hosts
    system = system_from_dict(doc)
    got = _omsimulator(system, tmp_path, loop)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        want = run_system(system)
    for name in want.names:
        t, v = want[name]
        tg, vg = got[f"{loop}.root.{name}"]
        assert len(tg) == len(t) and np.allclose(tg, t, rtol=0, atol=1e-13)
        assert np.ptp(v) > 0 and np.abs(vg - v).max() < 1e-10 * np.ptp(v), name
