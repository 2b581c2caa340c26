"""Child process: the FMI 3.0 pythonfmu FMUs beside the FMI 2.0 ones (tests/test_pythonfmu3.py).

Argument: {"fmi2": DIR, "fmi3": DIR, "orchestration": DIR, "stop_time": s}, the folders holding the three
FMUs of each build. Result:

* ``loops``: the paper's loops (orchestration/impedance_loop.toml, power_assist.toml) in our master with the
  FMI 2.0 FMUs, the FMI 3.0 ones and the FMI 3.0 controller with the FMI 2.0 plant: per recorded
  variable, whether the FMI 3.0 runs give the FMI 2.0 values to the bit, and the FMI 2.0 range;
* ``bad``: the statuses (and whether a message came) of the same bad calls on both builds' controllers;
* ``state``: the FMI 3.0 state round trip (get, step on, set, step again; and through serialised bytes);
* ``validate``, ``simulate``: fmpy's validate_fmu of each FMI 3.0 FMU; fmpy's simulate_fmu of the plant pushed
  by a constant force, FMI 3.0 against FMI 2.0.
"""

import ctypes
import math
import tomllib
import warnings
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Real, fmi2ValueReference, free)
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64, fmi3ValueReference
from fmpy.validation import validate_fmu
from harness import args, emit

from fracimp_fmu.cosim import run_system
from fracimp_fmu.cosim.system import system_from_dict

a = args()
builds = {"2": Path(a["fmi2"]), "3": Path(a["fmi3"])}


def loop(name, controller, plant):
    doc = tomllib.loads((Path(a["orchestration"]) / f"{name}.toml").read_text())
    for spec in doc["instances"].values():
        model = Path(spec["fmu"]).stem
        spec["fmu"] = str(builds[plant if model == "MotorPlant" else controller] / f"{model}.fmu")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run_system(system_from_dict(doc), stop_time=a["stop_time"])


loops = {}
for name in ("impedance_loop", "power_assist"):
    want = loop(name, "2", "2")
    for controller, plant in (("3", "3"), ("3", "2")):
        got = loop(name, controller, plant)
        loops[f"{name} {controller}{plant}"] = {
            v: {"bitwise": bool(np.array_equal(got[v][0], want[v][0]) and np.array_equal(got[v][1], want[v][1])),
                "range": float(np.ptp(want[v][1]))} for v in want.names}


class Host:
    """One controller instance of either build, called through ctypes as a C host would."""

    def __init__(self, version):
        fmu = builds[version] / "FractionalImpedance.fmu"
        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.version, self.logged = version, []
        cls = FMU3Slave if version == "3" else FMU2Slave
        self.f = cls(guid=md.guid, unzipDirectory=extract(str(fmu)), modelIdentifier="FractionalImpedance",
                     instanceName="bad")
        if version == "3":
            self.f.instantiate(logMessage=lambda env, status, category, message: self.logged.append(message))
        else:
            callbacks = fmi2CallbackFunctions()
            callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, category, message:
                                                      self.logged.append(message))
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self.callbacks = callbacks  # kept alive with the instance
            self.f.instantiate(callbacks=callbacks)
        self.lib, self.c = self.f.dll, self.f.component
        self.VR, self.REAL = (fmi3ValueReference, fmi3Float64) if version == "3" else (fmi2ValueReference, fmi2Real)

    def fn(self, name):
        return getattr(self.lib, name.replace("fmiX", "fmi" + self.version))

    def start(self):
        self.fn("fmiXReset")(self.c)
        if self.version == "3":
            self.fn("fmiXEnterInitializationMode")(self.c, fmi3Boolean(False), fmi3Float64(0), fmi3Float64(0),
                                                   fmi3Boolean(False), fmi3Float64(0))
        else:
            self.fn("fmi2SetupExperiment")(self.c, 0, fmi2Real(0), fmi2Real(0), 0, fmi2Real(0))
            self.fn("fmi2EnterInitializationMode")(self.c)

    def values(self, name, n, vrs, values):
        array = (self.VR * len(vrs))(*[self.vr.get(v, v) for v in vrs]) if vrs is not None else None
        data = (self.REAL * len(values))(*values) if values is not None else None
        call = "fmiX" + name + ("Float64" if self.version == "3" else "Real")
        extra = (ctypes.c_size_t(len(values) if values is not None else n),) if self.version == "3" else ()
        return self.fn(call)(self.c, array, ctypes.c_size_t(n), data, *extra)

    def step(self, t=0.0, h=5e-4):
        if self.version == "3":
            flags = [fmi3Boolean() for _ in range(3)] + [fmi3Float64()]
            return self.fn("fmi3DoStep")(self.c, fmi3Float64(t), fmi3Float64(h), fmi3Boolean(False),
                                         *map(ctypes.byref, flags))
        return self.fn("fmi2DoStep")(self.c, fmi2Real(t), fmi2Real(h), 0)

    def run(self, case):
        """(status, a message came) of one bad call on a fresh instance (in step mode, or before init)."""
        self.start()
        if case != "out_of_range_parameter":
            self.fn("fmiXExitInitializationMode")(self.c)
        if case == "step_after_nan":
            self.values("Set", 1, ["x"], [math.nan])
        del self.logged[:]
        status = {"null_values": lambda: self.values("Get", 1, ["x"], None),
                  "null_vrs": lambda: self.values("Set", 1, None, [0.0]),
                  "unknown_vr": lambda: self.values("Get", 1, [999], [0.0]),
                  "nan_input": lambda: self.values("Set", 1, ["x"], [math.nan]),
                  "step_after_nan": self.step,
                  "out_of_range_parameter": lambda: self.values("Set", 1, ["B_d"], [-1.0]),
                  "good_step": self.step}[case]()
        return [int(status), bool(self.logged)]


CASES = ("null_values", "null_vrs", "unknown_vr", "nan_input", "step_after_nan", "out_of_range_parameter", "good_step")
bad = {}
hosts = {}
for version in ("2", "3"):
    hosts[version] = Host(version)
    bad[version] = {case: hosts[version].run(case) for case in CASES}

# FMU state round trip (FMI 3.0): the outputs after a restored state are those after the saved one.
h = hosts["3"]
h.start()
h.fn("fmi3ExitInitializationMode")(h.c)
out = (fmi3Float64 * 1)()
F_m = (fmi3ValueReference * 1)(h.vr["F_m"])


def run_steps(k0, k1):
    ys = []
    for k in range(k0, k1):
        h.values("Set", 1, ["x"], [1e-3 * math.sin(0.05 * k)])
        h.step(k * 5e-4, 5e-4)
        h.fn("fmi3GetFloat64")(h.c, F_m, ctypes.c_size_t(1), out, ctypes.c_size_t(1))
        ys.append(out[0])
    return ys


run_steps(0, 20)
saved = ctypes.c_void_p()
h.fn("fmi3GetFMUState")(h.c, ctypes.byref(saved))
first = run_steps(20, 60)
restored = h.fn("fmi3SetFMUState")(h.c, saved)
again = run_steps(20, 60)
size = ctypes.c_size_t()
h.fn("fmi3SerializedFMUStateSize")(h.c, saved, ctypes.byref(size))
buffer = (ctypes.c_uint8 * size.value)()
h.fn("fmi3SerializeFMUState")(h.c, saved, buffer, size)
copy = ctypes.c_void_p()
h.fn("fmi3DeserializeFMUState")(h.c, buffer, size, ctypes.byref(copy))
h.fn("fmi3SetFMUState")(h.c, copy)
from_bytes = run_steps(20, 60)
state = {"restored": int(restored), "same": first == again, "same_from_bytes": first == from_bytes,
         "moves": max(first) > min(first)}

fmpy = {name: validate_fmu(str(builds["3"] / f"{name}.fmu"))
        for name in ("FractionalImpedance", "DobPowerAssist", "MotorPlant")}
sims = {version: simulate_fmu(str(builds[version] / "MotorPlant.fmu"), stop_time=0.05, output_interval=1e-4,
                              start_values={"F_h": 0.7}) for version in ("2", "3")}
fmpy_sim = {"rows": int(sims["3"].size), "moves": float(np.ptp(sims["3"]["x"])),
            "same_as_fmi2": all(np.array_equal(sims["2"][n], sims["3"][n]) for n in sims["2"].dtype.names)}
emit({"loops": loops, "bad": bad, "state": state, "validate": fmpy, "simulate": fmpy_sim})
