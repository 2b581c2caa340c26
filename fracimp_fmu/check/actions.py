"""Scripted FMI call sequences on one instance: the operations, their statuses and log messages.

A sequence is a list of actions ``[op, *arguments]``:

    ["init", {params}]                  setupExperiment(0), enterInitializationMode, set, exitInitializationMode
    ["setup", t0] ["enter"] ["exit"] ["terminate"] ["reset"]
    ["set", {name: value}]              by name (type from the model description)
    ["get", name, ...]                  values by name
    ["step", t, h]                      doStep
    ["steps", t0, h, n, {name: [values per step]}]   n steps, setting inputs before each, outputs recorded
    ["set_vr", type, vr, value] ["get_vr", type, vr]  raw value references (unknown ones included)
    ["set_state_bytes", hex]            deSerializeFMUstate + setFMUstate with these bytes
    ["event", [clock vrs]]              FMI 3.0 with Event Mode: enter it, activate these clocks only

Each action yields ``{"op", "status", "value", "log": [messages]}``; after ``fmi2Fatal`` the remaining
actions are ``"skipped after fatal"`` (an instance is never called again after fmi2Fatal, DESIGN.md §7).
Used by the bad-input and out-of-order checks of ``fracimp check`` (:mod:`.dynamic`) and by our tests
(``tests/fmu_cases/case_actions.py``).
"""

from .host import STATUS

__all__ = ["run_actions"]

_MODES = {"enter": "enterInitializationMode", "exit": "exitInitializationMode", "terminate": "terminate",
          "reset": "reset"}


def run_actions(inst, actions, log):
    """Run ``actions`` on ``inst`` (a :class:`~.host.Instance`); returns one result dict per action.

    ``log`` is the :class:`~.host.Log` of the instance: each action's messages are taken from it.
    """
    md = inst.md
    out = []
    for action in actions:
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
        elif op in _MODES:
            status = inst.call(_MODES[op])[0]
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
        elif op == "event":
            status = inst.event(rest[0])
        elif op == "set_state_bytes":
            status, state = inst.call("deSerializeFMUstate", bytes.fromhex(rest[0]))
            if status == 0:
                status = inst.call("setFMUstate", state)[0]
        else:
            raise ValueError(f"unknown op {op}")
        out.append({"op": op, "status": STATUS[status] if isinstance(status, int) else status,
                    "value": value, "log": log.take()})
    return out
