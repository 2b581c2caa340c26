"""The dynamic cases of ``fracimp check``, generated from an FMU's modelDescription (parent side).

A case is a JSON-able dict ``{"rule", "subject", "kind", ...}`` that the probe child
(:mod:`.dynamic`) runs on fresh instances. Cases come in groups; each group runs in its own child process
(:func:`groups`). The bad-input and out-of-order cases are FMI call sequences (:mod:`.actions`) whose
offending call (``"offending"``: the index of the first bad action) must be refused: an error status
(fmi2Error or fmi2Discard, at that call or a later one of the sequence) with a log message.

A case may carry ``"section"`` (the section of FMI 2.0.4 it enforces, narrower than its rule's) and
``"beyond"``: why the standard forbids the call to the importer without requiring the FMU to detect it.
Such a case's failure is a warning, unless the check runs with ``strict`` (:data:`BEYOND`).
"""

import math
import xml.etree.ElementTree as ET

from .static import allowed_range

__all__ = ["BEYOND", "FmuFacts", "bad_input_cases", "input_cases", "call_order_cases", "groups", "is_ours",
           "out_of_order_cases", "tick_contract_case", "tick_grid"]


_STEP_SIZE = ("FMI 2.0.4 §4.2.2 requires communicationStepSize > 0 of the importer; it does not require the FMU to "
              "detect a step size that is not")
BEYOND = {
    "fixed-after-init": "FMI 2.0.4 §4.2.4 lets the importer set only inputs and tunable parameters after "
                        "initialization; it does not require the FMU to detect a fixed parameter set then",
    "output-set": "FMI 2.0.4 §2.2.7, §4.2.4 forbid the importer to set an output; the FMU need not detect it",
    "bad-input": "FMI 2.0.4 §2.2.7 asks the importer to keep values within min/max and says nothing of "
                 "non-finite values; the FMU need not refuse them",
    "negative-step": _STEP_SIZE,
    "nan-step": _STEP_SIZE,
}
"""Why each case beyond the standard is one (by its key; ``bad-input`` for every case of that rule)."""

_SECTIONS = {"negative-step": "FMI 2.0.4 §4.2.2", "nan-step": "FMI 2.0.4 §4.2.2", "gap": "FMI 2.0.4 §4.2.2",
             "overlap": "FMI 2.0.4 §4.2.2", "unknown-vr": "FMI 2.0.4 §2.1.7", "wrong-type": "FMI 2.0.4 §2.1.7",
             "garbage-state": "FMI 2.0.4 §2.1.8", "fixed-after-init": "FMI 2.0.4 §2.2.7, §4.2.4",
             "output-set": "FMI 2.0.4 §2.2.7, §4.2.4"}


class FmuFacts:
    """What the cases need from a parsed ``modelDescription.xml`` (``root``)."""

    def __init__(self, root):
        self.root = root
        cs = root.find("CoSimulation")
        self.flags = {k: v == "true" for k, v in cs.attrib.items() if v in ("true", "false")}
        de = root.find("DefaultExperiment")
        de = de.attrib if de is not None else {}
        self.t0 = float(de.get("startTime", 0.0))
        stop = float(de.get("stopTime", self.t0 + 1.0))
        self.h = float(de["stepSize"]) if "stepSize" in de else max((stop - self.t0) / 500, 1e-6)
        self.variables = self.read_variables(root)

    def read_variables(self, root):
        """The scalar variables as dicts (``name``, ``vr``, ``causality``, ``type``, ``typed``, ...)."""
        variables = []
        for i, sv in enumerate(root.findall("ModelVariables/ScalarVariable")):
            typed = sv[0] if len(sv) else ET.Element("Real")
            variables.append({"index": i + 1, "name": sv.get("name"), "vr": int(sv.get("valueReference")),
                              "causality": sv.get("causality", "local"),
                              "variability": sv.get("variability", "continuous"), "type": typed.tag,
                              "start": typed.get("start"), "typed": dict(typed.attrib),
                              "description": sv.get("description", "")})
        return variables

    def by(self, causality, types=("Real",)):
        return [v for v in self.variables if v["causality"] == causality and v["type"] in types]

    def start(self, name):
        v = next(v for v in self.variables if v["name"] == name)
        if v["start"] is None:
            return None
        return int(v["start"]) if v["type"] in ("Integer", "Enumeration") else float(v["start"])


def is_ours(root):
    """True for an FMU this package built (``VendorAnnotations/Tool[@name='fracimp-fmu']``)."""
    return root.find("VendorAnnotations/Tool[@name='fracimp-fmu']") is not None


def _outside(var):
    """Out-of-range values of a parameter (with their description), from :func:`allowed_range`."""
    bounds = allowed_range(var["typed"], var["description"])
    if bounds is None:
        return []
    lo, lo_closed, hi, hi_closed = bounds
    integer = var["type"] == "Integer"
    values = []
    if lo is not None:
        v, why = (lo - max(1.0, abs(lo)), "below the lower bound") if lo_closed else (lo, "the excluded lower bound")
        values.append((int(math.floor(v)) if integer else v, f"{why} {lo:g}"))
    if hi is not None:
        v, why = (hi + max(1.0, abs(hi)), "above the upper bound") if hi_closed else (hi, "the excluded upper bound")
        values.append((int(math.ceil(v)) if integer else v, f"{why} {hi:g}"))
    if not integer:
        values.append((math.nan, "NaN"))
    return values


def _refusal(rule, subject, label, actions, offending, key=None):
    case = {"rule": rule, "subject": subject, "kind": "refuse", "label": label, "actions": actions,
            "offending": offending}
    if key in _SECTIONS:
        case["section"] = _SECTIONS[key]
    if key in BEYOND:
        case["beyond"] = BEYOND[key]
    return case


def input_cases(inputs, t0, h):
    """Non-finite values of Real inputs: ``[(name, bad value, actions, offending)]`` for ``inputs``
    (``{name: a good value}``): initialise, set the bad value, step (must be refused), set the good value
    and step again (where the FMU may recover)."""
    return [(name, bad, [["init", {}], ["set", {name: bad}], ["step", t0, h], ["set", {name: good}],
                         ["step", t0, h]], 1)
            for name, good in inputs.items() for bad in (math.nan, math.inf, -math.inf)]


def bad_input_cases(facts):
    """Non-finite values on every Real input (:func:`input_cases`); out-of-range values (and NaN) of
    every parameter with a known range (FMI ``min``/``max``, or our ``allowed:`` note)."""
    t0, h = facts.t0, facts.h
    good = {v["name"]: float(v["start"]) if v["start"] is not None else 0.0 for v in facts.by("input")}
    cases = [_refusal("dynamic.bad-input", name, f"input {name} = {bad!r}", actions, off, "bad-input")
             for name, bad, actions, off in input_cases(good, t0, h)]
    for v in facts.by("parameter", ("Real", "Integer")):
        for value, why in _outside(v):
            cases.append(_refusal("dynamic.bad-input", v["name"], f"parameter {v['name']} = {value!r} ({why})",
                                  [["init", {v["name"]: value}], ["step", t0, h], ["step", t0, h]], 0, "bad-input"))
    return cases


GARBAGE_STATE = b"%s%n garbage"

FMI2_API = {"prefix": "fmi2", "real": "Real", "integer": "Integer", "setup": True,
            "deserialize": "fmi2DeSerializeFMUstate", "state_flags": ("canGetAndSetFMUstate", "canSerializeFMUstate")}
"""The names :func:`call_order_cases` uses for FMI 2.0 (:data:`.fmi3.FMI3_API` for FMI 3.0, which has no
fmi2SetupExperiment: the start time goes with the enter call)."""


def call_order_cases(t0, h, *, output=None, fixed=None, unknown_vr=999, not_integer_vr=None, serializable=False,
                     api=FMI2_API):
    """FMI calls out of order, or with arguments the FMI 2.0 state machine forbids (§4.2.4), as action
    sequences: ``[(key, subject, label, actions, offending)]``.

    Parameters
    ----------
    t0, h : float
        Start time and a communication step [s].
    output : str, optional
        A Real output (it is set: illegal).
    fixed : (str, value), optional
        A fixed parameter and a value to set after initialisation (illegal).
    unknown_vr : int
        A value reference no Real variable has.
    not_integer_vr : int, optional
        A value reference no Integer variable has (``fmi2SetInteger`` on it is illegal).
    serializable : bool
        Add ``fmi2DeSerializeFMUstate`` of garbage bytes (for an FMU that advertises it).
    api : dict
        The FMI version's names (:data:`FMI2_API`).

    A refused step is followed by a good one where the FMU may recover (a master may correct the input
    and step again); ``offending`` is the index of the first illegal action.
    """
    x, real, integer = api["prefix"], api["real"], api["integer"]
    setup = [["setup", t0]] if api["setup"] else []
    cases = [
        ("step-before-init", f"{x}DoStep", f"{x}DoStep before initialization", [["step", t0, h]], 0),
        ("step-in-init", f"{x}DoStep", f"{x}DoStep in initialization mode",
         [*setup, ["enter"], ["step", t0, h]], len(setup) + 1),
        ("exit-without-enter", f"{x}ExitInitializationMode",
         f"{x}ExitInitializationMode without {x}EnterInitializationMode",
         [*setup, ["exit"], ["step", t0, h]], len(setup)),
        ("enter-twice", f"{x}EnterInitializationMode", f"{x}EnterInitializationMode twice",
         [*setup, ["enter"], ["enter"], ["exit"], ["step", t0, h]], len(setup) + 1),
        ("step-after-terminate", f"{x}DoStep", f"{x}DoStep after {x}Terminate",
         [["init", {}], ["step", t0, h], ["terminate"], ["step", t0 + h, h]], 3),
        ("gap", f"{x}DoStep", f"{x}DoStep with a gap in time (t = t_last + 3 h)",
         [["init", {}], ["step", t0, h], ["step", t0 + 3 * h, h], ["step", t0 + h, h]], 2),
        ("overlap", f"{x}DoStep", f"{x}DoStep overlapping the last step (t = t_last + h / 2)",
         [["init", {}], ["step", t0, h], ["step", t0 + 0.5 * h, h], ["step", t0 + h, h]], 2),
        ("negative-step", f"{x}DoStep", f"{x}DoStep with a negative step size",
         [["init", {}], ["step", t0, -h], ["step", t0, h]], 1),
        ("nan-step", f"{x}DoStep", f"{x}DoStep with a NaN step size",
         [["init", {}], ["step", t0, math.nan], ["step", t0, h]], 1),
        ("unknown-vr", f"{x}Set{real}", f"{x}Get{real}/{x}Set{real} of the unknown value reference {unknown_vr}",
         [["init", {}], ["get_vr", real, unknown_vr], ["set_vr", real, unknown_vr, 1.0], ["step", t0, h]], 1),
    ]
    if not_integer_vr is not None:
        cases.append(("wrong-type", f"{x}Set{integer}", f"{x}Set{integer} of value reference {not_integer_vr}, "
                      f"which no {integer} variable has", [["init", {}], ["set_vr", integer, not_integer_vr, 3],
                                                           ["step", t0, h]], 1))
    if fixed is not None:
        name, value = fixed
        cases.append(("fixed-after-init", f"{x}Set", f"fixed parameter {name} set after initialization",
                      [["init", {}], ["set", {name: value}], ["step", t0, h]], 1))
    if output is not None:
        cases.append(("output-set", f"{x}Set{real}", f"output {output} set",
                      [["init", {}], ["set", {output: 1.0}], ["step", t0, h]], 1))
    if serializable:
        cases.append(("garbage-state", api["deserialize"], f"{api['deserialize']} of garbage bytes",
                      [["init", {}], ["step", t0, h], ["set_state_bytes", GARBAGE_STATE.hex()], ["step", t0 + h, h],
                       ["reset"], ["init", {}], ["step", t0, h]], 2))
    return cases


def out_of_order_cases(facts, api=FMI2_API):
    """:func:`call_order_cases` for the FMU ``facts`` describe, as cases of the ``refuse`` kind."""
    fixed = [v for v in facts.by("parameter", ("Real", "Integer")) if v["variability"] == "fixed"
             and v["start"] is not None]
    outputs = facts.by("output")
    used = {v["vr"] for v in facts.variables if v["type"] == "Real"}
    integer = {v["vr"] for v in facts.variables if v["type"] in ("Integer", "Enumeration")}
    unknown = 999 if 999 not in used else max(used) + 1000
    not_integer = min(set(range(len(facts.variables) + 1)) - integer)
    cases = call_order_cases(facts.t0, facts.h, output=outputs[0]["name"] if outputs else None,
                             fixed=(fixed[0]["name"], facts.start(fixed[0]["name"])) if fixed else None,
                             unknown_vr=unknown, not_integer_vr=not_integer,
                             serializable=all(facts.flags.get(f, False) for f in api["state_flags"]), api=api)
    out = []
    for key, subject, label, actions, offending in cases:
        if subject == f"{api['prefix']}Set":
            subject = f"{subject}{fixed[0].get('fmi_type', fixed[0]['type'])}"
        out.append(_refusal("dynamic.out-of-order", subject, label, actions, offending, key))
    return out


def groups(root, reference=None):
    """The dynamic cases for an FMU, by group: ``{group name: [case, ...]}``.

    ``reference`` is a :class:`~.crosscheck.Reference` (or None): adds the cross-check simulation.
    """
    facts = FmuFacts(root)
    flags = facts.flags
    out = {"basic": [{"rule": "dynamic.exports", "subject": "binary", "kind": "exports"},
                     {"rule": "dynamic.call-sequence", "subject": "instantiate..freeInstance", "kind": "sequence"},
                     {"rule": "dynamic.feedthrough", "subject": "ModelStructure/Outputs", "kind": "feedthrough"}],
           "reset": [{"rule": "dynamic.reset", "subject": "fmi2Reset", "kind": "reset"}],
           "two-instances": [{"rule": "dynamic.two-instances", "subject": "canBeInstantiatedOnlyOncePerProcess",
                              "kind": "two-instances"}]}
    state = []
    if flags.get("canGetAndSetFMUstate"):
        state.append({"rule": "dynamic.state", "subject": "canGetAndSetFMUstate", "kind": "state"})
    if flags.get("canSerializeFMUstate"):
        state.append({"rule": "dynamic.state", "subject": "canSerializeFMUstate", "kind": "serialize"})
    if state:
        out["state"] = state
    if flags.get("canHandleVariableCommunicationStepSize"):
        out["variable-step"] = [{"rule": "dynamic.variable-step", "subject": "canHandleVariableCommunicationStepSize",
                                 "kind": "variable-step"}]
    out["out-of-order"] = out_of_order_cases(facts)
    bad = bad_input_cases(facts)
    if bad:
        out["bad-input"] = bad
    if is_ours(root):
        out["tick-contract"] = [tick_contract_case(facts)]
    if reference is not None:
        out["crosscheck"] = [{"rule": "crosscheck", "subject": reference.name, "kind": "simulate",
                              **reference.simulation()}]
    return out


def tick_grid(facts):
    """The tick grid our FMUs declare by their ``T_in`` and ``rate_ratio`` (the ``ticks`` of a
    ``tick-contract`` case), or None."""
    names = {v["name"] for v in facts.variables}
    if not {"T_in", "rate_ratio"} <= names:
        return None
    T_in, m = facts.start("T_in"), int(facts.start("rate_ratio"))
    return {"unit": T_in, "finest": T_in / m, "what": f"controller ticks (T_in = {T_in:g} s, rate_ratio = {m})"}


def tick_contract_case(facts, ticks=None):
    """The ``tick-contract`` case (DESIGN.md §5) on ``ticks`` (default :func:`tick_grid`)."""
    return {"rule": "dynamic.tick-contract", "subject": "step-size invariance", "kind": "tick-contract",
            "ticks": ticks or tick_grid(facts)}


def static_skips(root):
    """Findings (as dicts) for the capability checks that do not apply (the flag is not advertised)."""
    flags = FmuFacts(root).flags
    skips = []
    for flag, rule in (("canGetAndSetFMUstate", "dynamic.state"), ("canSerializeFMUstate", "dynamic.state"),
                       ("canHandleVariableCommunicationStepSize", "dynamic.variable-step")):
        if not flags.get(flag):
            skips.append({"rule": rule, "subject": flag, "outcome": "skip",
                          "message": f"{flag} is not advertised: not tested"})
    return skips
