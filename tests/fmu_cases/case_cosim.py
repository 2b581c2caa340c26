"""Child process: our master on our FMUs against libcosim and against the plain-Python loop of the cores.

Argument: {"plant": FMU, "controller": FMU, "core": "FractionalImpedance" | "DobPowerAssist",
"stop_time": s}. The human force is constant (an OSP file can hold only constants) and the plant starts
moving (v0) so that every part of the loop is exercised.
"""

import numpy as np
from harness import args, emit

from fracimp_fmu import control
from fracimp_fmu.cosim import System, run_system
from fracimp_fmu.cosim.libcosim import run_libcosim

a = args()
core = a["core"]
ctrl_step = 5e-4
system = System(stop_time=a["stop_time"])
system.add("plant", a["plant"], 1e-4, v0=0.05).add("ctrl", a["controller"], ctrl_step)
system.connect("plant.x", "ctrl.x").connect("ctrl.F_m", "plant.F_m").drive("plant.F_h", 0.7)
names = ["plant.x", "plant.v", "ctrl.F_m"]
system.record = names
ours = run_system(system)
theirs = run_libcosim(system, names)
python = run_system(system, use_native=False)
reference = control.simulate_loop(getattr(control, core)(), control.MotorPlant(v0=0.05), lambda t: 0.7,
                                  a["stop_time"], h_plant=1e-4, h_ctrl=ctrl_step)
result = {}
for name in names:
    t, y = ours[name]
    tl, yl = theirs[name]
    result[name] = {
        "rows": int(t.size),
        "libcosim_same_times": bool(np.array_equal(t, tl)),
        "libcosim_bitwise": bool(np.array_equal(y, yl)),
        "libcosim_max_rel": float(np.max(np.abs(y - yl)) / np.max(np.abs(y))),
        "python_loop_bitwise": bool(np.array_equal(y, python[name][1])),
    }
# The reference loop records the value at the start of each plant step: compare on the plant grid.
grid = ours.combined()
ref = {"plant.x": reference.x, "plant.v": reference.v, "ctrl.F_m": reference.F_m}
for name in names:
    y = grid[name][: reference.t.size]
    result[name]["cores_max_rel"] = float(np.max(np.abs(y - ref[name])) / np.max(np.abs(ref[name])))
emit(result)
