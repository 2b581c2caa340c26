"""``fracimp check --reference`` on our FMI 3.0 standalone builds (A: no clocks, B: ``--clocks``) against the
FMI 3.0 Cross-Check files the build writes, and B's refusal of a clocked input set while its clock is not
active (in Step Mode, or in an Event Mode where only outClock ticks)."""

import shutil

import numpy as np
import pytest

from fracimp_fmu.check import check_fmus

NAME = "FractionalImpedance"


@pytest.fixture(scope="module")
def builds(tmp_path_factory):
    """A and B of FractionalImpedance with their Cross-Check files, and one check of both against them."""
    from fracimp_fmu.fmi.standalone import build_standalone

    out = tmp_path_factory.mktemp("check_fmi3")
    paths = {kind: build_standalone(out / kind, [NAME], fmi_version=3, clocks=kind == "B")[0] for kind in "AB"}
    reports = {kind: check_fmus([paths[kind]], out / kind / "cross-check", strict=True)[0] for kind in "AB"}
    return {"out": out, "paths": paths, "reports": reports}


def _folder(builds, kind):
    folders = list((builds["out"] / kind / "cross-check").glob(f"fmus/3.0/cs/x86_64-linux/fracimp-fmu/*/{NAME}"))
    assert len(folders) == 1, folders
    return folders[0]


@pytest.mark.parametrize("kind", "AB")
def test_a_and_b_pass_the_check_with_their_cross_check_files(builds, kind):
    report = builds["reports"][kind]
    assert report.passed, [str(f) for f in report.failed]
    cross = {f.subject: f for f in report.find("crosscheck")}
    assert set(cross) == {"F_m", "v_est"} and all(f.outcome == "pass" for f in cross.values())
    # the FMU with eventModeUsed = false ticks as the core does: no deviation at all
    assert all(f.message.endswith("largest deviation 0 of max |ref|") for f in cross.values())
    for rule in ("dynamic.exports", "dynamic.feedthrough", "dynamic.tick-contract"):
        assert report.find(rule, outcome="pass"), rule
    assert bool(report.find("dynamic.event-mode", outcome="pass")) == (kind == "B")
    if kind == "B":  # x set where inClock is not active, both cases refused by B
        labels = [f.message.split(":")[0] for f in report.find("dynamic.event-mode", "x (eventModeUsed = true)")
                  if f.message.startswith("clocked")]
        assert labels == ["clocked input x set in Step Mode (eventModeUsed = true)",
                          "clocked input x set in an Event Mode where inClock is not active (at t0 + h, outClock "
                          "activated) (eventModeUsed = true)"]


def test_the_fmi3_cross_check_folders_follow_the_cross_check_rules(builds):
    """fmpy's checker of one Cross-Check folder accepts them (its repository walker skips FMI 3.0)."""
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu

    for kind in "AB":
        folder = _folder(builds, kind)
        assert validate_test_fmu(str(folder)) == [], folder
        assert (folder / f"{NAME}.fmu").read_bytes() == builds["paths"][kind].read_bytes()


def test_a_reference_the_fmu_does_not_meet_fails_the_cross_check(builds, tmp_path):
    from fmpy.util import read_csv

    folder = tmp_path / "fmus" / "3.0" / "cs" / "x86_64-linux" / "other" / "1" / NAME
    shutil.copytree(_folder(builds, "A"), folder)
    ref = read_csv(str(folder / f"{NAME}_ref.csv"))
    ref["F_m"] = 2.0 * ref["F_m"] + 0.5 * np.max(np.abs(ref["F_m"]))
    with open(folder / f"{NAME}_ref.csv", "w") as f:
        f.write(",".join(f'"{n}"' for n in ref.dtype.names) + "\n")
        f.writelines(",".join(repr(float(v)) for v in row) + "\n" for row in ref)
    report = check_fmus([builds["paths"]["A"]], tmp_path)[0]
    assert {(f.rule, f.subject) for f in report.failed} == {("crosscheck", "F_m")}
    assert "samples outside the tolerance band" in report.failed[0].message
    assert report.find("crosscheck", "v_est", "pass")


def test_b_refuses_a_clocked_input_while_its_clock_is_not_active_and_sets_nothing(builds):
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi3 import FMU3Slave

    path = builds["paths"]["B"]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    said = []
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=NAME, instanceName="b")
    fmu.instantiate(eventModeUsed=True, logMessage=lambda env, status, category, message: said.append(message.decode()))
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()  # the Event Mode at t0
    fmu.setClock([vr["inClock"], vr["outClock"]], [True, True])
    fmu.setFloat64([vr["x"]], [1e-3])  # in Event Mode while inClock is active: legal
    fmu.updateDiscreteStates()
    fmu.enterStepMode()
    with pytest.raises(FMICallException):
        fmu.setFloat64([vr["x"], vr["v_ref"]], [2e-3, 0.1])
    assert said[-1] == ("fmi3SetFloat64: input x is clocked by inClock: with eventModeUsed = true it is set only in "
                        "Event Mode while inClock is active (FMI 3.0 §2.2.8), not in Step Mode; nothing was set")
    assert fmu.getFloat64([vr["x"], vr["v_ref"]]) == [1e-3, 0.0]  # nothing applied
    fmu.doStep(0.0, 5e-4)  # the instance is usable
    fmu.enterEventMode()  # at 0.5 ms only outClock ticks: x may not be set
    fmu.setClock([vr["outClock"]], [True])
    with pytest.raises(FMICallException):
        fmu.setFloat64([vr["x"], vr["v_ref"]], [2e-3, 0.1])
    assert said[-1] == ("fmi3SetFloat64: input x is clocked by inClock: with eventModeUsed = true it is set only in "
                        "Event Mode while inClock is active (FMI 3.0 §2.2.8), not in an Event Mode where inClock is "
                        "not active; nothing was set")
    assert fmu.getFloat64([vr["x"], vr["v_ref"]]) == [1e-3, 0.0]
    fmu.updateDiscreteStates()  # the output tick at 0.5 ms on the input of 0 ms
    fmu.enterStepMode()
    fmu.doStep(5e-4, 5e-4)
    fmu.enterEventMode()  # at 1 ms both tick: legal again
    fmu.setClock([vr["inClock"], vr["outClock"]], [True, True])
    fmu.setFloat64([vr["x"]], [2e-3])
    fmu.updateDiscreteStates()
    assert fmu.getFloat64([vr["x"]]) == [2e-3]
    fmu.enterStepMode()
    fmu.terminate()
    fmu.freeInstance()
