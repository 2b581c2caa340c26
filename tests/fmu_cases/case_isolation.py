"""Several FMUs and several instances of one FMU in one process, stepped interleaved.

Args: fmus {name: path}, instances [[instance name, FMU name, params]], h, n, inputs {FMU: {input: [n]}}.
Result: the outputs of every instance after each step; what the FMUs imported (module names); and, found
through the garbage collector (the FMUs run in this interpreter), for every instance its slave class's
module and whether any two instances share a core object or a state list.
"""

import gc
import sys

import harness

a = harness.args()
log = harness.Log()
loaded = {name: harness.load(path) for name, path in a["fmus"].items()}
instances = []
for inst_name, fmu, params in a["instances"]:
    md, unzipdir = loaded[fmu]
    inst = harness.Instance(md, unzipdir, inst_name, log)
    statuses = inst.initialize(**params)
    assert max(statuses.values()) == 0, (inst_name, statuses, log.take())
    instances.append((inst_name, fmu, inst, [v.name for v in md.modelVariables if v.causality == "output"]))
rows = {name: [] for name, *_ in instances}
worst = 0
for k in range(a["n"]):
    for name, fmu, inst, outputs in instances:  # interleaved: every instance steps once per round
        inst.set(**{i: seq[k] for i, seq in a["inputs"][fmu].items()})
        worst = max(worst, inst.step(k * a["h"], a["h"]))
        rows[name].append(inst.get(*outputs))

slaves = [o for o in gc.get_objects() if type(o).__name__ in a["fmus"] and "_specs" in getattr(o, "__dict__", {})]
by_instance = {s.instance_name: s for s in slaves}
found = {}
for name, fmu, *_ in instances:
    s = by_instance[name]
    found[name] = {"class_module": type(s).__module__, "core_module": type(s._core).__module__,
                   "core_id": id(s._core)}
shared_arrays = []
names = list(found)
for i, n1 in enumerate(names):
    for n2 in names[i + 1:]:
        s1, s2 = by_instance[n1]._core.state, by_instance[n2]._core.state
        for k1, v1 in s1.items():
            for k2, v2 in s2.items():
                if v1 is v2:  # a core's state is a dict of lists
                    shared_arrays.append([n1, k1, n2, k2])
harness.emit({"rows": rows, "worst": worst, "log": log.take(), "slaves": found, "shared_arrays": shared_arrays,
              "modules": sorted(m for m in sys.modules if m.startswith(("fracimp", "pythonfmu", "_pythonfmu"))
                                or "_pythonfmu" in m or any(m.startswith(f) for f in a["fmus"]))})
