"""fmpy.simulate_fmu runs of one FMU at several communication steps (fmpy steps at output_interval).

Args: fmu, steps [s], stop_time, start_values, inputs {"t": [...], name: [...]}, outputs [names].
Result: per step, the recorded time column and the outputs (exact floats).
"""

import numpy as np
from fmpy import simulate_fmu

import harness

a = harness.args()
md, unzipdir = harness.load(a["fmu"])
signal = None
if a.get("inputs"):
    names = [n for n in a["inputs"] if n != "t"]
    signal = np.array(list(zip(a["inputs"]["t"], *(a["inputs"][n] for n in names))),
                      dtype=[("time", float)] + [(n, float) for n in names])
runs = {}
for h in a["steps"]:
    r = simulate_fmu(unzipdir, start_time=0.0, stop_time=a["stop_time"], output_interval=h, input=signal,
                     start_values=a.get("start_values", {}), output=a["outputs"])
    runs[repr(h)] = {name: r[name].tolist() for name in r.dtype.names}
harness.emit({"runs": runs})
