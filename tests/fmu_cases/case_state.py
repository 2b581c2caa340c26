"""FMU state round trips: get/set on the same instance, serialise/deserialise into a fresh instance.

Args: fmu, params, h, n, k (state taken after k steps), inputs {name: [n values]}, outputs [names].
Result: the reference outputs of steps k..n-1, the outputs after restoring the state into the same
instance and into a fresh one (which is only instantiated: the state carries the whole model), the
serialised bytes of the state and of the state re-taken after each restore, and the statuses.
"""

import harness

a = harness.args()
log = harness.Log()
md, unzipdir = harness.load(a["fmu"])
h, n, k, inputs, outputs = a["h"], a["n"], a["k"], a["inputs"], a["outputs"]


def run(inst, start, stop):
    rows, worst = [], 0
    for i in range(start, stop):
        worst = max(worst, inst.set(**{name: seq[i] for name, seq in inputs.items()}))
        worst = max(worst, inst.step(i * h, h))
        rows.append(inst.get(*outputs))
    return rows, worst


statuses = {}
first = harness.Instance(md, unzipdir, "first", log)
statuses["init"] = max(first.initialize(**a["params"]).values())
_, statuses["run_to_k"] = run(first, 0, k)
statuses["get"], state = first.call("getFMUstate")
statuses["serialize"], blob = first.call("serializeFMUstate", state)
reference, statuses["run_reference"] = run(first, k, n)

statuses["set_same"] = first.call("setFMUstate", state)[0]
again, statuses["run_same"] = run(first, k, n)
statuses["set_same_2"] = first.call("setFMUstate", state)[0]
blob_same = first.call("serializeFMUstate", first.call("getFMUstate")[1])[1]

fresh = harness.Instance(md, unzipdir, "fresh", log)
statuses["deserialize"], state2 = fresh.call("deSerializeFMUstate", blob)
statuses["set_fresh"] = fresh.call("setFMUstate", state2)[0]
blob_fresh = fresh.call("serializeFMUstate", fresh.call("getFMUstate")[1])[1]
restored, statuses["run_fresh"] = run(fresh, k, n)
statuses["free"] = first.call("freeFMUstate", state)[0]
harness.emit({"statuses": statuses, "reference": reference, "same": again, "fresh": restored,
              "blob": bytes(blob).hex(), "blob_same": bytes(blob_same).hex(), "blob_fresh": bytes(blob_fresh).hex(),
              "log": log.take()})
