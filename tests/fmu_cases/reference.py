"""Parent-side truth for the FMU tests: the cores of the library (not the bundled copies) run directly.

Also the scenarios the tests share: parameters that exercise each FMU, smooth input tables, and the
input samples fmpy applies (its own interpolation, ``fmpy.simulation.Input.interpolate``).
"""

import math

import numpy as np
from fmpy.simulation import Input

from fracimp_fmu.control import MotorPlant, MultirateCore
from fracimp_fmu.control.dob import DobPowerAssist
from fracimp_fmu.control.impedance import FractionalImpedance
from fracimp_fmu.fractional import cache

CORES = {"FractionalImpedance": FractionalImpedance, "DobPowerAssist": DobPowerAssist, "MotorPlant": MotorPlant}

# Parameters that exercise every block (fractional filters from the shipped fit table, no new fit).
PARAMS = {
    "FractionalImpedance": {"M_d": 0.1, "B_d": 20.0},
    "DobPowerAssist": {"K_m": 5.0, "r_m": 0.5, "q": 2.0, "f_low": cache.DEFAULT_BAND[0],
                       "f_high": cache.DEFAULT_BAND[1], "order": cache.DEFAULT_ORDER},
    "MotorPlant": {"M": 0.8, "B": 2.0, "x0": 0.01, "v0": -0.02},
    "TickProbe": {"gain": 1.5, "d1": -0.6},
}
SIGNALS = {  # input name -> (amplitude, frequencies [Hz]) of a sum of sines
    "x": (2e-3, (7.0, 31.0, 113.0)), "v_ref": (0.05, (3.0, 17.0)), "F_m": (1.0, (11.0, 47.0)),
    "F_h": (2.0, (5.0, 23.0)), "u": (1.0, (13.0, 71.0)),
}


def core_class(name):
    if name == "TickProbe":
        import importlib.util
        from pathlib import Path

        spec = importlib.util.spec_from_file_location("_tickprobe_reference", Path(__file__).with_name("TickProbe.py"))
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module.TickProbeCore
    return CORES[name]


def signal(name, t):
    amp, freqs = SIGNALS[name]
    t = np.asarray(t, dtype=float)
    return amp * sum(np.sin(2 * math.pi * f * t + k) for k, f in enumerate(freqs)) / len(freqs)


def input_table(names, stop_time, dt=2.5e-4):
    """Rows of the input table handed to fmpy (smooth, no duplicate times: no input events)."""
    t = np.arange(0.0, stop_time + dt / 2, dt)
    return {"t": t.tolist(), **{n: signal(n, t).tolist() for n in names}}


def fmpy_sampler(table, names):
    """The input values fmpy applies at time ``t`` (its own interpolation of the table)."""
    t_arr = np.asarray(table["t"])
    values = np.stack([np.asarray(table[n]) for n in names])
    return lambda t: [float(v) for v in Input.interpolate(time=t, t=t_arr, table=values, discrete=False,
                                                          after_event=True)[0]]


def new_core(name, params, t0=0.0):
    cls = core_class(name)
    return cls(**params, t0=t0) if issubclass(cls, MultirateCore) else cls(**params)


def outputs_of(core):
    if isinstance(core, MultirateCore):
        return [float(y) for y in core.state["y"]]
    return [float(getattr(core, n)) for n in core.outputs]


def step(core, t, h, u):
    """One communication step of a core: ``step(t, h, u)`` (multirate) or ``step(h, *u)`` (plant)."""
    return core.step(t, h, u) if isinstance(core, MultirateCore) else core.step(h, *u)


def run_core(name, params, times, sample):
    """Outputs at each communication point: initial, then after each step ``[t_i, t_(i+1))``."""
    core = new_core(name, params, times[0])
    rows = [outputs_of(core)]
    for t, t1 in zip(times[:-1], times[1:]):
        step(core, t, t1 - t, sample(t))
        rows.append(outputs_of(core))
    return np.array(rows)


def close(a, b, rel):
    """Max deviation relative to the signal's scale (``max |b|``, at least 1)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b))))) <= rel
