"""``fracimp check`` rules for FMI 3.0 Co-Simulation FMUs.

Static (nothing loaded), after the archive rules of :mod:`.static`:

* ``static.fmpy-validate``: :func:`fmpy.validation.validate_fmu`, which reads FMI 3.0 (schema, names,
  ModelStructure, initial unknowns);
* ``static.model-structure``: ``ModelStructure/Output`` lists exactly the outputs, by value reference
  (FMI 3.0 §2.4.8);
* ``static.clocks``: every ``clocks`` attribute references Clock variables that exist; time-based clocks
  (intervalVariability other than ``triggered``) are inputs; a periodic clock (constant) declares its
  interval; an FMU with clocks has ``hasEventMode`` (FMI 3.0 §2.4.7, §4.4);
* ``static.binary``: the binary for this platform (``binaries/<platform tuple>/``, FMI 3.0 §2.5).

Dynamic (``dynamic.call-sequence``, in a child process as the FMI 2.0 groups): instantiate (Co-Simulation,
eventModeUsed = false), enter and exit Initialization Mode, 10 steps of the default experiment's step
size, terminate, free (FMI 3.0 §4.2); for an FMU with ``hasEventMode`` the same again with
eventModeUsed = true, through the Event Mode after initialization and one after each step that asks for
it (``fmi3UpdateDiscreteStates`` until settled, at most 100 calls); each failing call named with its
status. Every call runs under the hung-call watchdog (:class:`.dynamic._Watch`): one that does not
return within the call timeout is reported by its name and arguments, and the child ends.

The other dynamic groups (:func:`groups3`) are the FMI 2.0 groups' probes of :mod:`.dynamic` run on
:mod:`.host3` instances, each group in a child process with the hung-call watchdog, judged by the same
code; every finding cites its FMI 3.0 section (:data:`SECTIONS3`). ``dynamic.exports`` (the functions of
:data:`.host3.FUNCTIONS`), ``feedthrough``, ``reset``, ``two-instances``, ``state`` (where
canGetAndSetFMUState / canSerializeFMUState), ``variable-step`` (where
canHandleVariableCommunicationStepSize), ``out-of-order`` and ``bad-input`` (a warning unless strict, as
for FMI 2.0), ``tick-contract`` (for an FMU that declares its ticks: ``T_in`` and ``rate_ratio``, or
periodic input clocks; our plant: exact integration) and the cross-check simulation (with a reference)
run with eventModeUsed = false. For an FMU with ``hasEventMode`` and periodic input clocks,
``dynamic.event-mode`` runs the reset, two-instances, state and variable-step probes, the out-of-order
cases and the inputs' bad-input cases again with eventModeUsed = true, the clocks ticked by the probe
(:class:`.host3.Instance`), and a clocked input set where its clock is not active, in Step Mode and in an
Event Mode at ``t0 + h`` where only the other clocks ticking then are activated: each must be refused (FMI
3.0 §2.2.8; a warning unless strict). Array variables (``<Dimension>``, FMI 3.0 §2.4.7.8) are set and
compared element by element by the probes; the refusal cases set scalars and leave array inputs (and
array parameters with a range) out, each with a skip finding.
"""

import json
import os
import re
import subprocess
import sys
import time

from .cases import BEYOND, FmuFacts, bad_input_cases, out_of_order_cases
from .static import allowed_range
from .findings import Finding

__all__ = ["FMI3_API", "SECTIONS3", "check_static3", "check_dynamic3", "groups3"]

_FMI3 = "FMI 3.0 "
SECTIONS3 = {
    "static.model-description": _FMI3 + "§2.4.1",
    "static.fmpy-validate": _FMI3 + "§2.4",
    "static.model-structure": _FMI3 + "§2.4.8",
    "static.clocks": _FMI3 + "§2.4.7, §4.4",
    "static.binary": _FMI3 + "§2.5",
    "dynamic.call-sequence": _FMI3 + "§4.2",
    "dynamic.reset": _FMI3 + "§2.3.1",
    "dynamic.two-instances": _FMI3 + "§2.4.2",
    "dynamic.state": _FMI3 + "§2.2.7.4",
    "dynamic.variable-step": _FMI3 + "§4.4, §4.2.1",
    "dynamic.out-of-order": _FMI3 + "§2.3, §4.2",
    "dynamic.bad-input": _FMI3 + "§2.2.7.3, §2.4.7",
    "dynamic.event-mode": _FMI3 + "§2.2.8, §2.3.5, §4.2",
    "dynamic.exports": _FMI3 + "§2.2.1, §4.2",
    "dynamic.feedthrough": _FMI3 + "§2.4.8",
    "dynamic.tick-contract": "DESIGN.md §5 (FMI 3.0 §4.2.1)",
}
"""The section of FMI 3.0 each rule enforces for an FMI 3.0 FMU (FMI 3.0.2: §2.2.7.3 min/max range
violations, §2.2.7.4 the complete FMU state, §2.2.8 clocks, §2.3 the state machine, §2.3.1 its super state
FMU State Settable (fmi3Reset), §2.3.5 Event Mode, §2.4 the model description, §2.4.2 the capability
flags, §2.4.7 its variables, §2.4.8 its ModelStructure, §2.5 the archive, §4.2 the Co-Simulation state
machine, §4.2.1 Step Mode (fmi3DoStep), §4.4 its description schema)."""

STEPS = 10
FMI3_API = {"prefix": "fmi3", "real": "Float64", "integer": "Int32", "setup": False,
            "deserialize": "fmi3DeserializeFMUState", "state_flags": ("canGetAndSetFMUState", "canSerializeFMUState")}
"""The FMI 3.0 names of :func:`.cases.call_order_cases`."""
_BEYOND3 = {
    BEYOND["fixed-after-init"]: "FMI 3.0 §2.3 lets the importer set only inputs and tunable parameters after "
                                "initialization; it does not require the FMU to detect a fixed parameter set then",
    BEYOND["output-set"]: "FMI 3.0 §2.4.7 forbids the importer to set an output; the FMU need not detect it",
    BEYOND["bad-input"]: "FMI 3.0 §2.2.7.3 has min/max inform the importer and lets the FMU handle a violation "
                         "gracefully, and says nothing of non-finite values; the FMU need not refuse them",
    BEYOND["nan-step"]: "FMI 3.0 §4.2.1 requires communicationStepSize > 0 of the importer; it does not require the "
                        "FMU to detect a step size that is not",
}
_KIND = {"Float64": "Real", "Float32": "Real", "Boolean": "Boolean", "String": "String"}
_PERIODIC = ("constant", "fixed", "tunable")


class FmuFacts3(FmuFacts):
    """:class:`.cases.FmuFacts` of an FMI 3.0 description: the scalar variables with FMI 2.0 kinds as
    ``type`` (Float64 -> Real, the integer types -> Integer) and the FMI 3.0 type as ``fmi_type``;
    ``arrays``, the array inputs and parameters with a range (the refusal cases, which set scalars, leave
    them out: each gets a skip finding); ``clock_names`` by value reference."""

    def read_variables(self, root):
        variables = []
        self.arrays = []  # the array inputs and parameters (left out: the cases set scalars)
        self.clock_names = {}
        for i, e in enumerate(_variables(root)):
            if e.tag == "Clock":
                self.clock_names[int(e.get("valueReference"))] = e.get("name")
            if e.find("Dimension") is not None and (e.get("causality") == "input" or (
                    e.get("causality") == "parameter" and allowed_range(e.attrib, e.get("description", "")))):
                self.arrays.append(e.get("name"))
            if e.tag in ("Clock", "Binary") or e.find("Dimension") is not None:
                continue
            kind = _KIND.get(e.tag, "Integer" if "Int" in e.tag or e.tag == "Enumeration" else e.tag)
            variables.append({"index": i + 1, "name": e.get("name"), "vr": int(e.get("valueReference")),
                              "causality": e.get("causality", "local"),
                              "variability": e.get("variability", "continuous"), "type": kind,
                              "fmi_type": e.tag, "start": e.get("start"), "typed": dict(e.attrib),
                              "description": e.get("description", "")})
        return variables


def _clock_schedule(root, h):
    """The periodic input clocks ``[(vr, interval or None, shift)]`` [s], and why the probe cannot tick them
    (``None`` when it can: each interval and shift a multiple of the probe step ``h``)."""
    clocks = []
    for e in _variables(root):
        if e.tag != "Clock":
            continue
        a = e.attrib
        if a.get("causality") != "input" or a.get("intervalVariability") not in _PERIODIC:
            return [], f"clock {a.get('name')!r} is not a periodic input clock"
        res = a.get("resolution")
        interval = (int(a["intervalCounter"]) / int(res) if "intervalCounter" in a and res
                    else float(a["intervalDecimal"]) if "intervalDecimal" in a else None)
        shift = (int(a["shiftCounter"]) / int(res) if "shiftCounter" in a and res
                 else float(a.get("shiftDecimal", 0.0)))
        for what, value in (("interval", interval), ("shift", shift)):
            if value is not None and abs(value / h - round(value / h)) > 1e-9 * max(1.0, value / h):
                return [], f"clock {a.get('name')!r}: {what} {value!r} s is not a multiple of the step {h!r} s"
        clocks.append((int(a["valueReference"]), interval, shift))
    return clocks, None if clocks else "no clocks"


def _clock_ticks(clocks):
    """The tick grid of periodic input clocks ``[(vr, interval, shift)]`` (the ``ticks`` of a
    ``tick-contract`` case), or None when they declare none the probe can use (an interval not declared, a
    shift, the slowest interval not a whole multiple of the fastest)."""
    intervals = [iv for _, iv, _ in clocks]
    if not intervals or None in intervals or any(shift for _, _, shift in clocks):
        return None
    unit, finest = max(intervals), min(intervals)
    if abs(unit / finest - round(unit / finest)) > 1e-9 * unit / finest:
        return None
    return {"unit": unit, "finest": finest,
            "what": f"clock ticks (periodic input clocks of {', '.join(f'{iv:g}' for iv in sorted(set(intervals)))} s)"}


def _is_ours3(root):
    """An FMI 3.0 FMU of ``fracimp build --fmi-version 3``: standalone (its generationTool) or pythonfmu (its
    ``Annotation`` of type fracimp-fmu)."""
    return (re.fullmatch(r"fracimp-fmu \S+ \(standalone\)", root.get("generationTool", "")) is not None
            or root.find("Annotations/Annotation[@type='fracimp-fmu']") is not None)


_EVENT = " (eventModeUsed = true)"
_CLOCKED_SET = ("FMI 3.0 §2.2.8 lets the importer set a clocked variable only in Event Mode while its clock is "
                "active; it does not require the FMU to detect a set at another time")


def _in_event_mode(cases):
    """The refusal ``cases`` again with eventModeUsed = true: rule ``dynamic.event-mode``, labels and
    subjects marked."""
    for c in cases:
        c.update(rule="dynamic.event-mode", subject=c["subject"] + _EVENT, label=c["label"] + _EVENT,
                 section=SECTIONS3["dynamic.event-mode"])
    return cases


def _clocked_set_cases(facts, clocks):
    """A clocked input set with eventModeUsed = true where its clock is not active, each must be refused
    (FMI 3.0 §2.2.8): in Step Mode after a step, and in an Event Mode at ``t0 + h`` in which only the other
    periodic input clocks ``clocks`` (``[(vr, interval, shift)]``) ticking then are activated."""
    from .host3 import on_grid

    t0, h = facts.t0, facts.h
    cases = []
    for v in facts.variables:
        if v["causality"] != "input" or not v["typed"].get("clocks") or v["type"] not in ("Real", "Integer"):
            continue
        start = facts.start(v["name"]) or 0
        value = start + 1.0 if v["type"] == "Real" else start + 1
        own = {int(vr) for vr in v["typed"]["clocks"].split()}
        others = [vr for vr, interval, shift in clocks if vr not in own and interval
                  and on_grid(h - shift, interval)]
        names = ", ".join(facts.clock_names[vr] for vr in others) or "no clock"
        mine = ", ".join(facts.clock_names.get(vr, str(vr)) for vr in sorted(own))
        setting = ["set_vr", v["fmi_type"], v["vr"], value]
        for where, actions in (("in Step Mode", [["init", {}], ["step", t0, h], setting, ["step", t0 + h, h]]),
                               (f"in an Event Mode where {mine} is not active (at t0 + h, {names} activated)",
                                [["init", {}], ["step", t0, h], ["event", others], setting, ["step", t0 + h, h]])):
            cases.append({"rule": "dynamic.event-mode", "subject": v["name"] + _EVENT, "kind": "refuse",
                          "label": f"clocked input {v['name']} set {where}{_EVENT}", "actions": actions,
                          "offending": len(actions) - 2, "beyond": _CLOCKED_SET, "section": _FMI3 + "§2.2.8"})
    return cases


def groups3(root, reference=None):
    """The dynamic cases for an FMI 3.0 Co-Simulation FMU beyond the call sequence, by group:
    ``{group: (probe options, [case, ...])}``; and the findings of groups that do not apply (dicts).

    ``reference``: a :class:`~.crosscheck.Reference` (or None) adds the cross-check simulation."""
    from .cases import tick_contract_case, tick_grid

    facts = FmuFacts3(root)
    flags = facts.flags
    plain = {"fmi": 3}

    def case(rule, subject, kind, suffix=""):
        return {"rule": rule, "subject": subject + suffix, "kind": kind, "section": SECTIONS3[rule],
                **({"label": f"{kind} ({suffix.strip(' ()')})"} if suffix else {})}

    def core(rule=None, suffix=""):
        out = [case(rule or "dynamic.reset", "fmi3Reset", "reset", suffix),
               case(rule or "dynamic.two-instances", "canBeInstantiatedOnlyOncePerProcess", "two-instances", suffix)]
        if flags.get("canGetAndSetFMUState"):
            out.append(case(rule or "dynamic.state", "canGetAndSetFMUState", "state", suffix))
        if flags.get("canSerializeFMUState"):
            out.append(case(rule or "dynamic.state", "canSerializeFMUState", "serialize", suffix))
        return out

    def refusals():
        found = {}
        for name, cases in (("out-of-order", out_of_order_cases(facts, FMI3_API)),
                            ("bad-input", bad_input_cases(facts))):
            for c in cases:
                c["section"] = SECTIONS3[c["rule"]]
                if "beyond" in c:
                    c["beyond"] = _BEYOND3[c["beyond"]]
            found[name] = cases
        return found

    def skip(rule, subject, message):
        skips.append({"rule": rule, "subject": subject, "outcome": "skip", "section": SECTIONS3[rule],
                      "message": message})

    out, skips = {}, []
    out["exports"] = (plain, [case("dynamic.exports", "binary", "exports")])
    out["feedthrough"] = (plain, [case("dynamic.feedthrough", "ModelStructure/Output", "feedthrough")])
    basic = core()
    out["reset"] = (plain, basic[:1])
    out["two-instances"] = (plain, basic[1:2])
    if basic[2:]:
        out["state"] = (plain, basic[2:])
    variable = case("dynamic.variable-step", "canHandleVariableCommunicationStepSize", "variable-step")
    if flags.get("canHandleVariableCommunicationStepSize"):
        out["variable-step"] = (plain, [variable])
    for flag, rule in (("canGetAndSetFMUState", "dynamic.state"), ("canSerializeFMUState", "dynamic.state"),
                       ("canHandleVariableCommunicationStepSize", "dynamic.variable-step")):
        if not flags.get(flag):
            skip(rule, flag, f"{flag} is not advertised: not tested")
    for name, cases in refusals().items():
        if cases:
            out[name] = (plain, cases)
    for name in facts.arrays:
        skip("dynamic.bad-input", name, f"{name} is an array variable (<Dimension>, FMI 3.0 §2.4.7.8): the bad-input "
             f"and out-of-order cases set scalars only; not tested there")
    clocks, why = _clock_schedule(root, facts.h)
    ticks = tick_grid(facts) or _clock_ticks(clocks)
    if ticks or _is_ours3(root):
        out["tick-contract"] = (plain, [{**tick_contract_case(facts, ticks),
                                         "section": SECTIONS3["dynamic.tick-contract"]}])
    else:
        skip("dynamic.tick-contract", "step-size invariance", "the FMU declares no ticks (no T_in and rate_ratio, "
             "no periodic input clocks with declared intervals): not tested")
    if reference is not None:
        out["crosscheck"] = (plain, [{"rule": "crosscheck", "subject": reference.name, "kind": "simulate",
                                      **reference.simulation()}])
    if flags.get("hasEventMode"):
        if why is None:
            events = {"fmi": 3, "event_mode": True, "clocks": clocks}
            cases = core("dynamic.event-mode", _EVENT)
            if flags.get("canHandleVariableCommunicationStepSize"):
                cases.append({**variable, "rule": "dynamic.event-mode", "subject": variable["subject"] + _EVENT,
                              "label": "variable-step" + _EVENT, "section": SECTIONS3["dynamic.event-mode"]})
            out["event-mode"] = (events, cases)
            # the parameters are set in Initialization Mode, the same with Event Mode: the inputs' cases only
            found = refusals()
            found["bad-input"] = [c for c in found["bad-input"] if c["actions"][0] == ["init", {}]]
            refused = [c for cases in found.values() for c in _in_event_mode(cases)] + _clocked_set_cases(facts,
                                                                                                         clocks)
            if refused:
                out["event-mode-refusals"] = (events, refused)
        else:
            skip("dynamic.event-mode", "CoSimulation/@hasEventMode",
                 f"the probes with eventModeUsed = true and clocks ticked not run: {why}")
    return out, skips


def _variables(root):
    mv = root.find("ModelVariables")
    return [] if mv is None else [e for e in mv if "name" in e.attrib]


def check_static3(path, root, names, add):
    """The FMI 3.0 static rules on the parsed ``root`` of ``path`` (``names``: the archive's members);
    ``add(rule, subject, outcome, message)`` records a finding."""
    from fmpy import platform_tuple, sharedLibraryExtension

    from .static import _fmpy_validate

    cs = root.find("CoSimulation")
    add("model-description", "modelDescription.xml", "pass",
        f"FMI {root.get('fmiVersion')} Co-Simulation FMU {root.get('modelName')!r}, modelIdentifier "
        f"{cs.get('modelIdentifier')!r}")
    _fmpy_validate(path, add)
    variables = _variables(root)
    outputs = {e.get("valueReference") for e in variables if e.get("causality") == "output"}
    ms = root.find("ModelStructure")
    listed = [e.get("valueReference") for e in (ms.findall("Output") if ms is not None else [])]
    if set(listed) != outputs or len(listed) != len(set(listed)):
        add("model-structure", "ModelStructure/Output", "fail",
            f"lists value references {sorted(listed, key=int)}; the outputs are {sorted(outputs, key=int)} "
            f"(each exactly once)")
    else:
        add("model-structure", "ModelStructure/Output", "pass", f"lists the {len(outputs)} outputs")
    _clocks(variables, cs, add)
    lib = f"binaries/{platform_tuple}/{cs.get('modelIdentifier')}{sharedLibraryExtension}"
    if lib in names:
        add("binary", lib, "pass", "present")
    else:
        add("binary", lib, "fail", f"the archive has no {lib} (binaries: "
            f"{', '.join(sorted(n for n in names if n.startswith('binaries/'))) or 'none'})")
    return lib in names


def _clocks(variables, cs, add):
    clocks = {e.get("valueReference"): e for e in variables if e.tag == "Clock"}
    bad = False
    for e in variables:
        for vr in (e.get("clocks") or "").split():
            if vr not in clocks:
                bad = True
                add("clocks", e.get("name"), "fail", f"clocks = {e.get('clocks')!r}: value reference {vr} is not "
                    f"a Clock variable")
    for c in clocks.values():
        name, iv, causality = c.get("name"), c.get("intervalVariability"), c.get("causality", "local")
        if iv != "triggered" and causality != "input":
            bad = True
            add("clocks", name, "fail", f"a time-based clock (intervalVariability {iv!r}) with causality "
                f"{causality!r}: time-based clocks are inputs")
        if iv == "constant" and c.get("intervalDecimal") is None and c.get("intervalCounter") is None:
            bad = True
            add("clocks", name, "fail", "intervalVariability 'constant' without intervalDecimal or intervalCounter")
    if clocks and cs.get("hasEventMode") != "true":
        bad = True
        add("clocks", "CoSimulation/@hasEventMode", "fail", f"{len(clocks)} clock(s) but hasEventMode is not "
            f"true: an importer cannot tick them")
    if not bad:
        add("clocks", "ModelVariables", "pass" if clocks else "skip",
            f"{len(clocks)} clock(s), declared consistently" if clocks else "no clocks")


ROW_TAG = "FRACIMP-CHECK-ROW "


def check_dynamic3(unzipdir, root, timeout, call_timeout=5.0):
    """``dynamic.call-sequence`` in a child process; returns its findings (a crash or hang is one: a call
    that does not return within ``call_timeout`` seconds fails, named, and ends the child)."""
    from .dynamic import _HUNG_EXIT, CASE_TAG, _died

    de = root.find("DefaultExperiment")
    step = float(de.get("stepSize", "0.01")) if de is not None else 0.01
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "fracimp_fmu.check.fmi3", str(unzipdir), repr(step), repr(call_timeout)]
    timed_out = False
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        timed_out = True
    rows = []
    for line in out.splitlines():
        if line.startswith(ROW_TAG):
            rows.append(json.loads(line[len(ROW_TAG):]))
        elif line.startswith(CASE_TAG):  # the watchdog's finding on a hung call
            rows += [(f["subject"], f["outcome"], f["message"]) for f in json.loads(line[len(CASE_TAG):])["findings"]]
    if timed_out or proc.returncode not in (0, _HUNG_EXIT):
        rows.append((rows[-1][0] if rows and rows[-1][1] == "running" else "process", "fail",
                     f"the call sequence: {_died(proc.returncode, err, timed_out, timeout)}"))
    rows = [r for r in rows if r[1] != "running"]
    share = (time.perf_counter() - t0) / max(1, len(rows))
    return [Finding("dynamic.call-sequence", subject, outcome, message, share, SECTIONS3["dynamic.call-sequence"])
            for subject, outcome, message in rows]


def _emit(row):
    sys.stdout.write(ROW_TAG + json.dumps(row) + "\n")
    sys.stdout.flush()


def _sequence(unzipdir, step, watch):
    """Child: the call sequence without Event Mode and, for an FMU with ``hasEventMode``, with it; prints
    each ``(subject, outcome, message)`` as it is judged, each sequence up to its first failure."""
    from pathlib import Path
    from xml.etree import ElementTree

    # Only the token and the identifier: a model description fmpy cannot read is still run.
    root = ElementTree.parse(Path(unzipdir) / "modelDescription.xml").getroot()
    cs = root.find("CoSimulation")
    ok = _run(unzipdir, root.get("instantiationToken"), cs.get("modelIdentifier"), step, False, watch)
    if cs.get("hasEventMode") == "true" and ok:
        _run(unzipdir, root.get("instantiationToken"), cs.get("modelIdentifier"), step, True, watch)


def _run(unzipdir, token, identifier, step, event_mode, watch):
    """One call sequence (:func:`_sequence`); True when it passed. Every FMI call runs under ``watch``
    (:class:`.dynamic._Watch`): one that hangs is reported by its name, and the child ends."""
    from ctypes import byref, c_bool, c_double

    from fmpy.fmi3 import FMU3Slave

    messages = []
    mode = f"eventModeUsed = {'true' if event_mode else 'false'}"

    def logger(env, status, category, message):
        messages.append((message or b"").decode("utf-8", "replace"))

    def log():
        return f"; FMU log: {' | '.join(messages[-3:])}" if messages else ""

    def watched(name, call, *args):
        watch.case = (0, {"rule": "dynamic.call-sequence", "subject": name, "kind": "sequence", "label": mode,
                          "section": SECTIONS3["dynamic.call-sequence"]})
        with watch(name, [a for a in args if isinstance(a, (int, float))]):
            return call(*args)

    try:
        fmu = FMU3Slave(guid=token, unzipDirectory=unzipdir, modelIdentifier=identifier, instanceName="check")
    except Exception as e:  # the library does not load, or lacks a function fmpy binds
        _emit(("binary", "fail", f"{mode}: fmpy cannot load the binary: {type(e).__name__}: {e}"))
        return False
    try:
        watched("fmi3InstantiateCoSimulation", lambda: fmu.instantiate(logMessage=logger, eventModeUsed=event_mode))
    except Exception as e:
        _emit(("fmi3InstantiateCoSimulation", "fail", f"{mode}: {e}{log()}"))
        return False
    dll, c = fmu.dll, fmu.component
    flags = [c_bool(), c_bool(), c_bool(), c_double()]
    update = [c_bool() for _ in range(5)] + [c_double()]

    def fmi3(name, *args):
        return watched(name, lambda *a: getattr(dll, name)(c, *a), *args)

    def settle():
        for _ in range(100):
            status = fmi3("fmi3UpdateDiscreteStates", *map(byref, update))
            if status > 1 or not update[0].value or update[1].value:
                return status
        messages.append("discreteStatesNeedUpdate still true after 100 calls")
        return 3

    def step_k(k):
        status = fmi3("fmi3DoStep", k * step, step, True, *map(byref, flags))
        if status <= 1 and event_mode and flags[0].value:  # eventHandlingNeeded: one Event Mode
            for call in (lambda: fmi3("fmi3EnterEventMode"), settle, lambda: fmi3("fmi3EnterStepMode")):
                status = max(status, call())
                if status > 1:
                    break
        return status

    calls = [("fmi3EnterInitializationMode", lambda: fmi3("fmi3EnterInitializationMode", False, 0.0, 0.0, False,
                                                          0.0)),
             ("fmi3ExitInitializationMode", lambda: fmi3("fmi3ExitInitializationMode"))]
    if event_mode:
        calls += [("fmi3UpdateDiscreteStates", settle), ("fmi3EnterStepMode", lambda: fmi3("fmi3EnterStepMode"))]
    calls += [(f"fmi3DoStep #{k + 1}", lambda k=k: step_k(k)) for k in range(STEPS)]
    ended = None
    for name, call in calls:
        _emit((name, "running", mode))  # the call a crash of the process is reported on
        status = call()
        if status > 1:
            _emit((name, "fail", f"{mode}: returned status {status}{log()}"))
            return False
        if flags[1].value or update[1].value:
            ended = name
            break
    if ended:
        _emit((ended, "warn", f"{mode}: terminateSimulation = true, the FMU ended the simulation"))
    _emit(("fmi3Terminate", "running", mode))
    status = fmi3("fmi3Terminate")
    if status > 1:
        _emit(("fmi3Terminate", "fail", f"{mode}: returned status {status}{log()}"))
        return False
    _emit((f"call sequence ({mode})", "pass", f"instantiate, initialization, "
           f"{'Event Mode, ' if event_mode else ''}{STEPS} steps of {step!r} s, terminate: each returned "
           f"OK or Warning"))
    _emit(("fmi3FreeInstance", "running", mode))
    fmi3("fmi3FreeInstance")
    _emit((f"fmi3FreeInstance ({mode})", "pass", "returned"))
    return True


if __name__ == "__main__":
    import faulthandler

    from .dynamic import _Watch

    faulthandler.enable()
    _sequence(sys.argv[1], float(sys.argv[2]), _Watch(float(sys.argv[3])))
    sys.stdout.flush()
    os._exit(0)
