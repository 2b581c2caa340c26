"""Child process: seeded random FMI 3.0 call sequences on an FMI 3.0 pythonfmu FMU (tests/test_pythonfmu3.py).

Argument: {"fmu": FMU, "seed": int, "cases": int, "calls": int}. Each case is a fresh instance and ``calls``
random calls in random order, with arguments a host may pass: every value reference of the FMU and unknown
ones, nValues unlike nValueReferences, NULL arrays and result pointers, NaN and out-of-range values, steps
at other times and of other sizes, FMU states (also freed ones and bytes that are no state), the functions
the FMU does not have. Result: how many calls ran, and every non-OK status that came without a message
(``silent``); the process surviving is the point.
"""

import ctypes
import math
import random

from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64, fmi3Int32, fmi3ValueReference
from harness import args, emit

a = args()
md = read_model_description(a["fmu"])
unzipped = extract(a["fmu"])
variables = md.modelVariables
messages = []


def logger(env, status, category, message):
    messages.append(status)


def c_array(kind, values):
    return (kind * len(values))(*values) if values is not None else None


calls = 0
silent = []
for case in range(a["cases"]):
    rng = random.Random(a["seed"] + case)
    f = FMU3Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=f"fuzz{case}")
    f.instantiate(logMessage=logger)
    lib, c = f.dll, f.component
    states = []

    def vrs():
        n = rng.choice([0, 1, 1, 2, 3])
        return [rng.choice(variables).valueReference if rng.random() < 0.8 else rng.choice([999, 2**31, 2**32 - 1])
                for _ in range(n)]

    def value(kind):
        if kind is fmi3Float64:
            return rng.choice([0.0, 1e-3, -1.0, 5.0, 1e9, math.nan, math.inf, 30.0])
        return rng.choice([0, 1, 3, -1, 100, 2**31 - 1])

    def get_set(kind, name):
        v = vrs()
        n_values = len(v) if rng.random() < 0.8 else len(v) + rng.choice([-1, 1])
        n_values = max(n_values, 0)
        values = [value(kind) for _ in range(max(n_values, len(v)))]
        return (getattr(lib, name), c, c_array(fmi3ValueReference, v) if rng.random() < 0.9 else None,
                ctypes.c_size_t(len(v)), c_array(kind, values) if rng.random() < 0.9 else None,
                ctypes.c_size_t(n_values))

    def step():
        t = rng.choice([0.0, 5e-4, 1e-3, 0.25, -1.0])
        h = rng.choice([5e-4, 1e-4, 0.0, -1e-3, 1e9, math.nan])
        results = [fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()]
        pointers = [ctypes.byref(r) if rng.random() < 0.95 else None for r in results]
        return (lib.fmi3DoStep, c, fmi3Float64(t), fmi3Float64(h), fmi3Boolean(False), *pointers)

    def get_state():
        s = ctypes.c_void_p()
        states.append(s)
        return (lib.fmi3GetFMUState, c, ctypes.byref(s))

    def some_state():
        return rng.choice(states) if states and rng.random() < 0.9 else ctypes.c_void_p(rng.choice([0, 4096]))

    def serialize():
        s = some_state()
        size = rng.choice([0, 8, 100000])
        return (lib.fmi3SerializeFMUState, c, s, (ctypes.c_uint8 * max(size, 1))(), ctypes.c_size_t(size))

    def deserialize():
        junk = bytes(rng.randrange(256) for _ in range(rng.choice([0, 5, 40])))
        s = ctypes.c_void_p()
        states.append(s)
        return (lib.fmi3DeserializeFMUState, c, (ctypes.c_uint8 * len(junk))(*junk), ctypes.c_size_t(len(junk)),
                ctypes.byref(s))

    def size_of():
        n = ctypes.c_size_t()
        return (lib.fmi3SerializedFMUStateSize, c, some_state(), ctypes.byref(n) if rng.random() < 0.9 else None)

    def start():
        return (lib.fmi3EnterInitializationMode, c, fmi3Boolean(False), fmi3Float64(0.0),
                fmi3Float64(rng.choice([0.0, 0.25, math.nan])), fmi3Boolean(False), fmi3Float64(0.0))

    def unsupported():
        name = rng.choice(["fmi3EnterEventMode", "fmi3EnterStepMode", "fmi3EvaluateDiscreteStates",
                           "fmi3EnterConfigurationMode", "fmi3ExitConfigurationMode", "fmi3EnterContinuousTimeMode"])
        return (getattr(lib, name), c)

    makers = [
        lambda: get_set(fmi3Float64, "fmi3GetFloat64"), lambda: get_set(fmi3Float64, "fmi3SetFloat64"),
        lambda: get_set(fmi3Int32, "fmi3GetInt32"), lambda: get_set(fmi3Int32, "fmi3SetInt32"),
        lambda: get_set(fmi3Float64, "fmi3SetFloat64"), step, step, step, get_state,
        lambda: (lib.fmi3SetFMUState, c, some_state()), lambda: (lib.fmi3FreeFMUState, c, ctypes.byref(some_state())),
        serialize, deserialize, size_of, start, lambda: (lib.fmi3ExitInitializationMode, c),
        lambda: (lib.fmi3Terminate, c), lambda: (lib.fmi3Reset, c), unsupported,
        lambda: (lib.fmi3SetDebugLogging, c, fmi3Boolean(rng.random() < 0.5), ctypes.c_size_t(0), None),
    ]
    for k in range(a["calls"]):
        fn, *arguments = rng.choice(makers)()
        del messages[:]
        status = fn(*arguments)
        calls += 1
        if status != 0 and not messages:
            silent.append([a["seed"] + case, k, fn.__name__, status])
    lib.fmi3FreeInstance(c)
emit({"calls": calls, "silent": silent})
