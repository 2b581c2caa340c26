"""Child process: the same FMU run twice by the master in one process, the second run needing code the
first did not import (DobPowerAssist with integer q, then fractional q: the fit is imported on first use)."""

import numpy as np
from harness import args, emit

from fracimp_fmu.cosim import System, run_system

a = args()
finals = []
for q in (1.0, 1.5):
    system = System(stop_time=0.05).add("plant", a["plant"], 1e-4).add("assist", a["assist"], 5e-4, q=q, order=1)
    system.connect("plant.x", "assist.x").connect("assist.F_m", "plant.F_m").drive("plant.F_h", 1.0)
    finals.append(float(run_system(system)["plant.v"][1][-1]))
emit({"finals": finals, "finite": bool(np.all(np.isfinite(finals)))})
