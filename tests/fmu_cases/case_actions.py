"""Run scripted FMI call sequences on fresh instances and report every status and log message.

Args: {"fmus": {name: path}, "cases": [{"name", "fmu", "actions": [[op, ...], ...]}]}. Operations:

    ["init", {params}]                  setupExperiment(0), enterInitializationMode, set, exitInitializationMode
    ["setup", t0] ["enter"] ["exit"] ["terminate"] ["reset"]
    ["set", {name: value}]              by name (type from the model description)
    ["get", name, ...]                  values by name
    ["step", t, h]                      doStep
    ["steps", t0, h, n, {name: [values per step]}]   n steps, setting inputs before each, outputs recorded
    ["set_vr", type, vr, value] ["get_vr", type, vr]  raw value references (unknown ones included)
    ["set_state_bytes", hex]            deSerializeFMUstate + setFMUstate with these bytes

Each action yields {"op", "status", "value", "log": [messages]}. With "report_modules": true the result
also lists sys.modules (the FMUs run in this interpreter); "logging_on": false (for all cases, or in one
case) instantiates with logging off. The child prints progress to stderr, so a host crash (which must
never happen) names its case.
"""

import sys

import harness

a = harness.args()
log = harness.Log()
loaded = {name: harness.load(path) for name, path in a["fmus"].items()}
report = []
for n, spec in enumerate(a["cases"]):
    print(f"case {n}: {spec['name']}", file=sys.stderr, flush=True)
    md, unzipdir = loaded[spec["fmu"]]
    inst = harness.Instance(md, unzipdir, f"{spec['fmu']}_{n}", log,
                            logging_on=spec.get("logging_on", a.get("logging_on", True)))
    out = []
    for action in spec["actions"]:
        op, rest = action[0], action[1:]
        status, value = 0, None
        if inst.fatal:
            out.append({"op": op, "status": "skipped after fatal", "value": None, "log": log.take()})
            continue
        if op == "init":
            statuses = inst.initialize(**rest[0])
            status, value = max(statuses.values()), statuses
        elif op == "setup":
            status = inst.call("setupExperiment", startTime=rest[0])[0]
        elif op in ("enter", "exit", "terminate", "reset"):
            method = {"enter": "enterInitializationMode", "exit": "exitInitializationMode",
                      "terminate": "terminate", "reset": "reset"}[op]
            status = inst.call(method)[0]
        elif op == "set":
            status = inst.set(**rest[0])
        elif op == "get":
            try:
                value = inst.get(*rest)
            except RuntimeError as e:
                status, value = 3, str(e)
        elif op == "step":
            status = inst.step(rest[0], rest[1])
        elif op == "steps":
            t0, h, count, inputs = rest
            outputs = [v.name for v in md.modelVariables if v.causality == "output"]
            value = []
            for k in range(count):
                inst.set(**{name: seq[k] for name, seq in inputs.items()})
                status = max(status, inst.step(t0 + k * h, h))
                value.append(inst.get(*outputs))
        elif op == "set_vr":
            kind, vr, v = rest
            status = inst.call(f"set{kind}", [vr], [v])[0]
        elif op == "get_vr":
            kind, vr = rest
            status, got = inst.call(f"get{kind}", [vr])
            value = None if got is None else (got[0].decode() if kind == "String" else got[0])
        elif op == "set_state_bytes":
            status, state = inst.call("deSerializeFMUstate", bytes.fromhex(rest[0]))
            if status == 0:
                status = inst.call("setFMUstate", state)[0]
        else:
            raise ValueError(f"unknown op {op}")
        out.append({"op": op, "status": harness.STATUS[status] if isinstance(status, int) else status,
                    "value": value, "log": log.take()})
    report.append({"name": spec["name"], "actions": out, "fatal": inst.fatal})
    inst.free()
result = {"cases": report}
if a.get("report_modules"):
    result["modules"] = sorted(sys.modules)  # the FMUs run in this interpreter: what did they import?
harness.emit(result)
