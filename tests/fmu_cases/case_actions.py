"""Run scripted FMI call sequences on fresh instances and report every status and log message.

Args: {"fmus": {name: path}, "cases": [{"name", "fmu", "actions": [[op, ...], ...]}]}. The operations are
those of :mod:`fracimp_fmu.check.actions` (the library runs them for ``fracimp check`` too). With
"report_modules": true the result also lists sys.modules (the FMUs run in this interpreter); "logging_on":
false (for all cases, or in one case) instantiates with logging off. The child prints progress to stderr,
so a host crash (which must never happen) names its case.
"""

import sys

import harness

from fracimp_fmu.check.actions import run_actions

a = harness.args()
log = harness.Log()
loaded = {name: harness.load(path) for name, path in a["fmus"].items()}
report = []
for n, spec in enumerate(a["cases"]):
    print(f"case {n}: {spec['name']}", file=sys.stderr, flush=True)
    md, unzipdir = loaded[spec["fmu"]]
    inst = harness.Instance(md, unzipdir, f"{spec['fmu']}_{n}", log,
                            logging_on=spec.get("logging_on", a.get("logging_on", True)))
    out = run_actions(inst, spec["actions"], log)
    report.append({"name": spec["name"], "actions": out, "fatal": inst.fatal})
    inst.free()
result = {"cases": report}
if a.get("report_modules"):
    result["modules"] = sorted(sys.modules)  # the FMUs run in this interpreter: what did they import?
harness.emit(result)
