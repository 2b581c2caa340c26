"""Child process: one experiment of ``orchestration/`` through the FMUs, its numbers as the result line.

Argument: {"module": "step_responses" | "power_assist" | "felt_impedance", "call": "run" | "measure",
"kwargs": {...}}. ``run(out_dir, fmus_dir, ...)`` writes the PNG and JSON and returns the numbers;
``measure(...)`` returns ``(numbers, traces)``, of which the numbers are sent.
"""

import importlib
import sys
from pathlib import Path

from harness import args, emit

a = args()
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "orchestration"))
out = getattr(importlib.import_module(a["module"]), a["call"])(**a.get("kwargs", {}))
emit({"result": out[0] if isinstance(out, tuple) else out})
