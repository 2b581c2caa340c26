"""``fracimp check`` on FMI 3.0 Co-Simulation FMUs (tests/cfmu3): static rules, clocks, the call sequence (and its
hung-call watchdog), the dynamic groups (exports, feedthrough, tick contract; with and without Event Mode) and
the broken variants that each fail their rule."""

import pytest
from cfmu3.build import build_fmu3, model_description

from fracimp_fmu.check import check_fmu
from fracimp_fmu.check.fmi3 import SECTIONS3


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    return tmp_path_factory.mktemp("check3")


_reports = {}


def checked(out, name, **options):
    """The report of ``fracimp check`` on the variant ``name`` (one check per variant and options)."""
    key = (name, tuple(sorted(options.items())))
    if key not in _reports:
        _reports[key] = check_fmu(build_fmu3(out, name), **options)
    return _reports[key]


def by_rule(report):
    return {(f.rule, f.subject): f for f in report.findings}


@pytest.mark.parametrize("name", ["CSample3", "CSample3Plain"])
def test_our_fmi3_fmus_pass_with_fmi3_sections(out, name):
    report = checked(out, name, reference=out, strict=True)
    assert not report.failed, [str(f) for f in report.failed]
    found = by_rule(report)
    assert found["dynamic.call-sequence", "call sequence (eventModeUsed = false)"].outcome == "pass"
    assert found["dynamic.call-sequence", "fmi3FreeInstance (eventModeUsed = false)"].section == "FMI 3.0 §4.2"
    with_events = ("dynamic.call-sequence", "call sequence (eventModeUsed = true)")
    assert (with_events in found) == (name == "CSample3")
    assert found["static.model-structure", "ModelStructure/Output"].section == "FMI 3.0 §2.4.8"
    clocks = found["static.clocks", "ModelVariables"]
    assert clocks.outcome == ("pass" if name == "CSample3" else "skip")
    assert found["crosscheck", name].outcome == "skip"


def test_clocks_declared_inconsistently_are_named(out):
    xml = model_description("CSample3", "{x}")
    xml = xml.replace('clocks="1"', 'clocks="7"')
    xml = xml.replace('name="outClock" valueReference="2" causality="input"',
                      'name="outClock" valueReference="2" causality="output"')
    xml = xml.replace(' hasEventMode="true"', "")
    report = check_fmu(build_fmu3(out, "CSample3", xml=xml))
    failed = {(f.rule, f.subject): f.message for f in report.failed}
    assert failed["static.clocks", "u"] == "clocks = '7': value reference 7 is not a Clock variable"
    assert "time-based clocks are inputs" in failed["static.clocks", "outClock"]
    assert "hasEventMode is not true" in failed["static.clocks", "CoSimulation/@hasEventMode"]
    # The wrong instantiationToken in the XML: the FMU refuses to instantiate, and the check says so.
    assert "instantiationToken does not match" in failed["dynamic.call-sequence", "fmi3InstantiateCoSimulation"]
    assert failed["dynamic.call-sequence", "fmi3InstantiateCoSimulation"].startswith("eventModeUsed = false: ")


def test_events_that_never_settle_fail_the_event_mode_sequence(out):
    report = check_fmu(build_fmu3(out, "CSample3Restless"))
    failed = {(f.rule, f.subject): f.message for f in report.failed}
    assert failed.pop(("dynamic.call-sequence", "fmi3UpdateDiscreteStates")) == (
        "eventModeUsed = true: returned status 3; FMU log: discreteStatesNeedUpdate still true after 100 calls")
    # the probes with eventModeUsed = true meet it too; those without Event Mode pass
    assert failed and {rule for rule, _ in failed} == {"dynamic.event-mode"}
    assert all("discreteStatesNeedUpdate still true after 100 calls" in m for m in failed.values())


GROUPS = ("dynamic.exports", "dynamic.feedthrough", "dynamic.reset", "dynamic.two-instances", "dynamic.state",
          "dynamic.variable-step", "dynamic.out-of-order", "dynamic.bad-input")


@pytest.mark.parametrize("name", ["CSample3", "CSample3Plain"])
def test_the_dynamic_groups_run_on_fmi3_with_fmi3_sections(out, name):
    report = checked(out, name, reference=out, strict=True)
    for rule in GROUPS + (("dynamic.event-mode", "dynamic.tick-contract") if name == "CSample3" else ()):
        found = report.find(rule, outcome="pass")
        assert found, rule
        assert all(f.section.startswith("FMI 3.0 §") or f.section == SECTIONS3[rule] for f in found), rule
    assert {f.subject for f in report.find("dynamic.state")} == {"canGetAndSetFMUState", "canSerializeFMUState"}
    assert report.find("dynamic.out-of-order", "fmi3DoStep")
    assert {f.subject for f in report.find("dynamic.bad-input")} == {"u", "w", "a"}
    assert report.find("dynamic.exports", "binary", "pass")[0].message.startswith(
        "all 62 FMI 3.0 co-simulation functions exported; version 3.0")
    # n is declared independent of every input: setting u and w moves it not; y depends on both
    assert [f.subject for f in report.find("dynamic.feedthrough", outcome="pass")] == ["n"]
    if name == "CSample3":
        events = {f.subject for f in report.find("dynamic.event-mode")}
        assert events == {f"{s} (eventModeUsed = true)" for s in (
            "fmi3Reset", "canBeInstantiatedOnlyOncePerProcess", "canGetAndSetFMUState", "canSerializeFMUState",
            "canHandleVariableCommunicationStepSize", "fmi3DoStep", "fmi3ExitInitializationMode",
            "fmi3EnterInitializationMode", "fmi3SetFloat64", "fmi3SetInt32", "fmi3DeserializeFMUState", "u", "w")}
        assert all(f.outcome == "pass" for f in report.find("dynamic.event-mode"))
        # the clocked input set in Step Mode is refused by the FMU
        clocked = [f for f in report.find("dynamic.event-mode", "u (eventModeUsed = true)")
                   if f.message.startswith("clocked input u set in Step Mode")]
        assert len(clocked) == 1 and "settable only in Event Mode while inClock is active" in clocked[0].message
        assert clocked[0].section == "FMI 3.0 §2.2.8"
        # and in an Event Mode where only outClock ticks (at 0.5 ms): inClock is not active
        inactive = [f for f in report.find("dynamic.event-mode", "u (eventModeUsed = true)")
                    if f.message.startswith("clocked input u set in an Event Mode where inClock is not active "
                                            "(at t0 + h, outClock activated)")]
        assert len(inactive) == 1 and "settable only in Event Mode while inClock is active" in inactive[0].message
        ticks = report.find("dynamic.tick-contract", "step-size invariance", "pass")[0]
        assert ticks.message == ("outputs at the common points are identical for steps 0.0005, 0.001, 0.005, 0.0007 s "
                                 "(clock ticks (periodic input clocks of 0.0005, 0.001 s))")
    else:
        assert not report.find("dynamic.event-mode")
        assert report.find("dynamic.tick-contract", outcome="skip")


# Each broken variant of csample.c fails exactly the rule of its defect, with the message that says what.
BROKEN = {
    "CSample3NoReset": ("dynamic.reset", "fmi3Reset", "after fmi3Reset the same run gives other outputs: y at step 0"),
    "CSample3Shared": ("dynamic.two-instances", "canBeInstantiatedOnlyOncePerProcess",
                       "two instances stepped side by side interfere"),
    "CSample3LostState": ("dynamic.state", "canGetAndSetFMUState", "the FMU state does not hold the whole model"),
    "CSample3FixedStep": ("dynamic.variable-step", "fmi3DoStep",
                          "fmi3DoStep(t = 0.0005, h = 0.00025) returned Error although "
                          "canHandleVariableCommunicationStepSize = true; log: [Error] fmi3DoStep: only h = 0.0005 s"),
    "CSample3Order": ("dynamic.out-of-order", "fmi3DoStep", "fmi3DoStep in initialization mode: silently accepted"),
    "CSample3Lax": ("dynamic.bad-input", "w", "input w = nan: silently accepted"),
    "CSample3EventReset": ("dynamic.event-mode", "fmi3Reset (eventModeUsed = true)",
                           "after fmi3Reset the same run gives other outputs"),
    "CSample3Feedthrough": ("dynamic.feedthrough", "y", "y changed from "),
    "CSample3Ticks": ("dynamic.tick-contract", "n", "n at a common point is 70 when stepped at h = 0.001 s but 140 at "
                                                    "h = 0.0005 s"),
    "CSample3ClockedSet": ("dynamic.event-mode", "u (eventModeUsed = true)",
                           "clocked input u set in Step Mode (eventModeUsed = true): silently accepted"),
    "CSample3InactiveSet": ("dynamic.event-mode", "u (eventModeUsed = true)",
                            "clocked input u set in an Event Mode where inClock is not active (at t0 + h, outClock "
                            "activated) (eventModeUsed = true): silently accepted"),
    "CSample3ArrayState": ("dynamic.state", "canGetAndSetFMUState",
                           "the FMU state does not hold the whole model: after the state of step 20 was restored "
                           "into the same instance, the same inputs give other outputs: gy[2] at step 20: "),
    "CSample3EventLax": ("dynamic.event-mode", "w (eventModeUsed = true)",
                         "input w = nan (eventModeUsed = true): silently accepted"),
    "CSample3EventGap": ("dynamic.event-mode", "fmi3DoStep (eventModeUsed = true)",
                         "fmi3DoStep with a gap in time (t = t_last + 3 h) (eventModeUsed = true): silently accepted"),
}


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_a_broken_fmi3_fmu_fails_the_rule_of_its_defect(out, name):
    rule, subject, message = BROKEN[name]
    report = checked(out, name, strict=True)
    failed = {(f.rule, f.subject) for f in report.failed}
    assert {r for r, _ in failed} == {rule}, [str(f) for f in report.failed]
    found = report.find(rule, subject, "fail")
    assert found and found[0].message.startswith(message), [f.message for f in found]
    clocked_set = name in ("CSample3ClockedSet", "CSample3InactiveSet")
    assert found[0].section == (SECTIONS3[rule] if not clocked_set else "FMI 3.0 §2.2.8")


def test_array_variables_are_probed_element_by_element(out):
    """g (k = 3 elements, k a structural parameter, start "1 2 3") and gy (2 elements) in every probe, with and
    without Event Mode; the refusal cases, which set scalars, leave the array input out and say so."""
    report = checked(out, "CSample3Array", strict=True)
    assert not report.failed, [str(f) for f in report.failed]
    assert [(f.subject, f.message) for f in report.findings if f.outcome == "skip"] == [
        ("g", "g is an array variable (<Dimension>, FMI 3.0 §2.4.7.8): the bad-input and out-of-order cases set "
              "scalars only; not tested there")]
    for rule in ("dynamic.reset", "dynamic.two-instances", "dynamic.state", "dynamic.variable-step",
                 "dynamic.tick-contract"):
        assert report.find(rule, outcome="pass"), rule
    assert report.find("dynamic.feedthrough", "gy", "pass")[0].message == (
        "gy does not move when u, w are set (no direct feedthrough, as declared)")
    events = {f.subject for f in report.find("dynamic.event-mode", outcome="pass")}
    assert {"fmi3Reset (eventModeUsed = true)", "canGetAndSetFMUState (eventModeUsed = true)"} <= events
    # the state that loses one element fails on that element (CSample3ArrayState in BROKEN), with Event Mode too
    lost = checked(out, "CSample3ArrayState", strict=True)
    assert "gy[2] at step 20" in lost.find("dynamic.state", "canSerializeFMUState", "fail")[0].message


def test_a_step_size_refused_with_clocks_fails_the_variable_step_with_and_without_event_mode(out):
    report = checked(out, "CSample3EventFixedStep", strict=True)
    failed = {f.rule: f.message for f in report.failed}
    assert failed.keys() == {"dynamic.variable-step", "dynamic.event-mode", "dynamic.tick-contract"}
    # with Event Mode the steps end at the next clock tick: the half step from 0.5 ms is one of them
    assert failed["dynamic.event-mode"] == failed["dynamic.variable-step"] == (
        "fmi3DoStep(t = 0.0005, h = 0.00025) returned Error although canHandleVariableCommunicationStepSize = true; "
        "log: [Error] fmi3DoStep: only h = 0.0005 s")
    assert failed["dynamic.tick-contract"].startswith("fmi3DoStep(t = 0.0, h = 0.001) returned Error")


def test_a_binary_that_lacks_a_function_fails_exports_and_the_rest_is_not_run(out):
    report = checked(out, "CSample3NoExport", strict=True)
    failed = {(f.rule, f.subject): f for f in report.failed}
    assert failed.keys() == {("dynamic.exports", "binary"), ("dynamic.call-sequence", "binary")}
    assert failed["dynamic.exports", "binary"].message == (
        "the binary does not export fmi3GetOutputDerivatives (FMI 3.0 requires all 62 co-simulation functions)")
    assert failed["dynamic.exports", "binary"].section == SECTIONS3["dynamic.exports"]
    assert "fmpy cannot load the binary" in failed["dynamic.call-sequence", "binary"].message
    skipped = report.find("dynamic.reset", "fmi3InstantiateCoSimulation", "skip")
    assert skipped and skipped[0].section == SECTIONS3["dynamic.reset"]


def test_a_call_that_hangs_in_the_call_sequence_costs_the_call_timeout_and_names_the_call(out):
    report = checked(out, "CSample3Stuck", call_timeout=1.0)
    hung = report.find("dynamic.call-sequence", "fmi3DoStep", "fail")
    assert [f.message for f in hung] == ["eventModeUsed = false: fmi3DoStep(0.001, 0.0005, True) did not return "
                                         "within 1 s (the FMU hangs); the probe process was ended and the check "
                                         "went on"]
    assert {f.rule for f in report.failed} == {"dynamic.call-sequence"}


def test_a_crashing_fmi3_call_fails_its_cases_and_the_check_goes_on(out):
    report = checked(out, "CSample3Crash", strict=True)
    crashed = "the host process crashed in fmi3Reset (killed by SIGSEGV)"
    failed = {(f.rule, f.subject): f.message for f in report.failed}
    assert failed.keys() == {("dynamic.reset", "fmi3Reset"), ("dynamic.out-of-order", "fmi3DeserializeFMUState")}
    assert failed["dynamic.reset", "fmi3Reset"].startswith("reset: " + crashed)
    # the garbage-state case resets the instance after the garbage: it meets the crash too; every other case,
    # in its own group's process or in a new one, ran
    assert crashed in failed["dynamic.out-of-order", "fmi3DeserializeFMUState"]
    for rule in ("dynamic.two-instances", "dynamic.state", "dynamic.out-of-order", "dynamic.bad-input"):
        assert report.find(rule, outcome="pass"), rule


def test_bad_input_is_a_warning_unless_strict(out):
    report = check_fmu(build_fmu3(out, "CSample3Lax"))
    assert report.passed
    warned = report.find("dynamic.bad-input", "w", "warn")
    assert len(warned) == 3 and all("fails under --strict" in f.message for f in warned)
    assert "FMI 3.0 §2.2.7.3 has min/max inform the importer" in warned[0].message
    assert warned[0].section == "FMI 3.0 §2.2.7.3, §2.4.7"


def test_a_hung_fmi3_call_is_reported_by_the_watchdog(out):
    report = check_fmu(build_fmu3(out, "CSample3Hang"), call_timeout=1.0, strict=True)
    hung = report.find("dynamic.out-of-order", "fmi3DoStep", "fail")
    assert [f.message for f in hung] == ["fmi3DoStep with a NaN step size: fmi3DoStep(0.0, nan) did not return within "
                                         "1 s (the FMU hangs); the probe process was ended and the check went on"]
    # the cases after the hung one ran in a new child process
    assert report.find("dynamic.out-of-order", "fmi3SetFloat64", "pass")
