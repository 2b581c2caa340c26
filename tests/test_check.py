"""``fracimp check`` (issue: automated FMU compliance testing that users put in their own CI).

Our three FMUs pass every check, even under ``--strict``, run as CI runs it (the command on the built
FMUs, with their FMI Cross-Check artefacts as reference); deliberately broken FMUs each fail with the right finding and the
checker survives them all: a raw pythonfmu FMU (no modelDescription completion), one that lies about its
FMU state, one whose step kills the process, and the C FMU of tests/cfmu with a wrong GUID. The truth is
external where there is one: fmpy's validator, fmpy's cross-check rules and ``validate_result``.
"""

import json
import shutil
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from cfmu.build import GUID, build_c_fmu
from fmu_cases import reference as ref
from fracimp_fmu.check.crosscheck import compare, find_reference
from fracimp_fmu.check.findings import Finding, FmuReport
from fracimp_fmu.check.report import table, to_json, to_junit
from fracimp_fmu.check.static import allowed_range
from fracimp_fmu.fmi.build import load_slave_class
from fracimp_fmu.fmi.crosscheck import write_crosscheck

PRODUCT = ("FractionalImpedance", "DobPowerAssist", "MotorPlant")
CASES = Path(__file__).parent / "fmu_cases"
WRONG_GUID = "{00000000-0000-4000-8000-000000000000}"
FRACIMP = shutil.which("fracimp", path=str(Path(sys.executable).parent)) or "fracimp"


def _fracimp_check(*args, timeout=600):
    t = time.perf_counter()
    proc = subprocess.run([FRACIMP, "check", *map(str, args)], capture_output=True, text=True, timeout=timeout)
    return proc, time.perf_counter() - t


def _by_model(report_json):
    return {r["model"]: r for r in report_json["fmus"]}


def _find(report, rule, subject=None, outcome=None):
    return [f for f in report["findings"] if f["rule"] == rule and (subject is None or f["subject"] == subject)
            and (outcome is None or f["outcome"] == outcome)]


# ------------------------------------------------------------------ our FMUs, as CI runs the command

@pytest.fixture(scope="module")
def our_check(fmus, tmp_path_factory):
    out = tmp_path_factory.mktemp("check_ours")
    paths = [fmus[n] for n in PRODUCT]
    write_crosscheck(paths, out)
    proc, seconds = _fracimp_check(*paths, "--strict", "--json", out / "check.json", "--junit", out / "check.xml",
                                   "--reference", out / "cross-check")
    print(f"\nfracimp check --strict of the three FMUs (with cross-check): {seconds:.1f} s")
    return {"proc": proc, "seconds": seconds, "out": out,
            "json": json.loads((out / "check.json").read_text()) if (out / "check.json").exists() else None}


def test_our_three_fmus_pass_every_check(our_check):
    proc, report = our_check["proc"], our_check["json"]
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert report["passed"] is True
    models = _by_model(report)
    assert sorted(models) == sorted(PRODUCT)
    for name, r in models.items():
        failed = [f for f in r["findings"] if f["outcome"] == "fail"]
        assert not failed and r["passed"], (name, failed)
        # every family of rules ran and passed (not skipped)
        for rule in ("static.archive", "static.model-description", "static.fmpy-validate", "static.fmi2-schema", "static.fmi2-semantics",
                     "static.units", "static.model-structure", "static.binary", "dynamic.exports",
                     "dynamic.call-sequence", "dynamic.feedthrough", "dynamic.reset", "dynamic.two-instances",
                     "dynamic.variable-step", "dynamic.out-of-order", "dynamic.bad-input", "dynamic.tick-contract"):
            assert _find(r, rule, outcome="pass"), (name, rule)
        assert {f["subject"] for f in _find(r, "dynamic.state", outcome="pass")} == {"canGetAndSetFMUstate",
                                                                                  "canSerializeFMUstate"}
        # every Real input gets a NaN, +inf and -inf case, each refused with a message
        inputs = [p.name for p in ref.core_class(name).INPUTS]
        for bad in ("nan", "inf", "-inf"):
            assert {f["subject"] for f in _find(r, "dynamic.bad-input")
                    if f["message"].startswith(f"input {f['subject']} = {bad}:")} == set(inputs), bad
        # the cross-check compares every output of the core with the FMU
        outputs = {p.name for p in ref.core_class(name).OUTPUTS}
        assert {f["subject"] for f in _find(r, "crosscheck", outcome="pass")} == outputs
    assert "3 of 3 FMUs passed" in proc.stdout


def test_junit_report_is_what_ci_systems_read(our_check):
    root = ET.parse(our_check["out"] / "check.xml").getroot()
    report = our_check["json"]
    assert root.tag == "testsuites" and root.get("failures") == "0"
    suites = root.findall("testsuite")
    assert sorted(s.get("name") for s in suites) == sorted(PRODUCT)
    for suite in suites:
        r = _by_model(report)[suite.get("name")]
        cases = suite.findall("testcase")
        assert len(cases) == len(r["findings"]) == int(suite.get("tests"))
        assert suite.get("failures") == "0" and not suite.findall("testcase/failure")
        assert int(suite.get("skipped")) == len(suite.findall("testcase/skipped")) == r["counts"]["skip"]


def test_fmpy_validator_findings_are_fmpys(fmus, our_check):
    """The static findings of fmpy's validator are exactly what fmpy says (here: no problem)."""
    for name, r in _by_model(our_check["json"]).items():
        assert validate_fmu(str(fmus[name])) == []
        assert [f["outcome"] for f in _find(r, "static.fmpy-validate")] == ["pass"]


def test_crosscheck_artefacts_follow_the_cross_check_rules(our_check):
    """fmpy's own checker of a Cross-Check vendor repository accepts the folders the build writes."""
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu

    folders = sorted((our_check["out"] / "cross-check").glob("fmus/2.0/cs/*/fracimp-fmu/*/*"))
    assert sorted(f.name for f in folders) == sorted(PRODUCT)
    for folder in folders:
        assert validate_test_fmu(str(folder)) == [], folder


# ------------------------------------------------------------------ broken FMUs

@pytest.fixture(scope="module")
def broken(tmp_path_factory):
    """The broken FMUs, built here, and one ``fracimp check`` run on all of them."""
    from fracimp_fmu.fmi.build import build_fmu

    out = tmp_path_factory.mktemp("check_broken")
    paths = {name: build_fmu(CASES / f"{name}.py", out) for name in ("LyingState", "CrashingStep", "StepTied")}
    subprocess.run([str(Path(sys.executable).parent / "pythonfmu"), "build", "-f", str(CASES / "RawGain.py"),
                    "-d", str(out)], check=True, capture_output=True, cwd=out, timeout=300)
    paths["RawGain"] = out / "RawGain.fmu"
    paths["CLinear"] = build_c_fmu(out, guid=WRONG_GUID)
    proc, seconds = _fracimp_check(*paths.values(), "--json", out / "check.json", "--junit", out / "check.xml")
    return {"paths": paths, "proc": proc, "seconds": seconds, "out": out,
            "json": json.loads((out / "check.json").read_text())}


def test_checker_survives_the_broken_fmus_and_fails_them(broken):
    proc = broken["proc"]
    assert proc.returncode == 1, proc.stdout + proc.stderr
    models = _by_model(broken["json"])
    assert sorted(models) == ["CLinear", "CrashingStep", "LyingState", "RawGain", "StepTied"]
    assert all(not r["passed"] for r in models.values())
    for r in models.values():  # every failure names the section of the standard (or our contract) it enforces
        for f in r["findings"]:
            assert f["outcome"] != "fail" or f["section"].startswith(("FMI 2.0.4 §", "fracimp DESIGN.md")), f
    junit = ET.parse(broken["out"] / "check.xml").getroot()
    assert len(junit.findall("testsuite")) == 5 and int(junit.get("failures")) == sum(
        r["counts"]["fail"] for r in models.values())
    assert "0 of 5 FMUs passed" in proc.stdout


def test_raw_pythonfmu_fmu_fails_fmpys_validator_and_model_structure(broken):
    r = _by_model(broken["json"])["RawGain"]
    problems = validate_fmu(str(broken["paths"]["RawGain"]))
    assert problems  # fmpy refuses every raw pythonfmu FMU (DESIGN.md §7)
    assert [f["message"] for f in _find(r, "static.fmpy-validate", outcome="fail")] == problems
    [structure] = _find(r, "static.model-structure", "InitialUnknowns", "fail")
    assert "no InitialUnknowns element" in structure["message"] and ": y" in structure["message"]
    assert {f["subject"] for f in _find(r, "static.units", outcome="warn")} == {"u", "y", "k"}
    # it steps without initialisation (a failure) and takes a NaN input without a word (which FMI 2.0 does
    # not require it to refuse: a warning)
    [nan] = [f for f in _find(r, "dynamic.bad-input", "u") if f["message"].startswith("input u = nan:")]
    assert nan["outcome"] == "warn" and "silently accepted" in nan["message"] and "--strict" in nan["message"]
    [early] = [f for f in _find(r, "dynamic.out-of-order") if "before initialization" in f["message"]]
    assert early["outcome"] == "fail" and "silently accepted" in early["message"]


def test_fmu_that_lies_about_state_support_fails_the_state_check(broken):
    r = _by_model(broken["json"])["LyingState"]
    for flag in ("canGetAndSetFMUstate", "canSerializeFMUstate"):
        [f] = _find(r, "dynamic.state", flag)
        assert f["outcome"] == "fail" and "does not hold the whole model" in f["message"], f
    failed = {f["rule"] for f in r["findings"] if f["outcome"] == "fail"}
    assert failed == {"dynamic.state"}, failed  # everything else about it is right


def test_fmu_whose_ticks_follow_the_step_fails_the_tick_contract(broken):
    """One tick per doStep instead of the ticks on the T_in / rate_ratio grid (DESIGN.md §5)."""
    r = _by_model(broken["json"])["StepTied"]
    [f] = _find(r, "dynamic.tick-contract")
    assert f["outcome"] == "fail" and f["subject"] == "y" and "when stepped at h =" in f["message"], f
    assert {g["rule"] for g in r["findings"] if g["outcome"] == "fail"} == {"dynamic.tick-contract"}


def test_fmu_whose_step_crashes_is_reported_not_fatal(broken):
    r = _by_model(broken["json"])["CrashingStep"]
    [seq] = _find(r, "dynamic.call-sequence")
    assert seq["outcome"] == "fail"
    assert "crashed in fmi2DoStep" in seq["message"] and "SIGSEGV" in seq["message"], seq
    # the cases after a crash ran in new processes: a call refused before any tick passes
    [early] = [f for f in _find(r, "dynamic.out-of-order") if "before initialization" in f["message"]]
    assert early["outcome"] == "pass", early
    assert _find(r, "dynamic.tick-contract", outcome="fail")


def test_c_fmu_with_a_wrong_guid_fails_the_guid_checks(broken):
    r = _by_model(broken["json"])["CLinear"]
    [guid] = _find(r, "static.guid")
    assert guid["outcome"] == "fail" and WRONG_GUID in guid["message"] and GUID.strip("{}") in guid["message"]
    [seq] = _find(r, "dynamic.call-sequence", "fmi2Instantiate")
    assert seq["outcome"] == "fail" and "returned NULL" in seq["message"] and "wrong GUID" in seq["message"]
    # the other dynamic groups are not run on an FMU that cannot be instantiated
    for rule in ("dynamic.reset", "dynamic.bad-input", "dynamic.out-of-order"):
        assert _find(r, rule, "fmi2Instantiate", "skip"), rule
    assert not _find(r, "static.fmpy-validate", outcome="fail")  # its XML alone is fine


# ------------------------------------------------------------------ helper, plugin, command line

def test_assert_fmu_passes_and_the_pytest_fixture(tmp_path):
    """``fracimp_fmu.check.assert_fmu_passes`` and the ``fmu_check`` fixture fail with the findings."""
    from fracimp_fmu.check import assert_fmu_passes

    good = build_c_fmu(tmp_path, name="CLinear.fmu")
    with pytest.raises(AssertionError) as e:
        assert_fmu_passes(good)
    assert "dynamic.out-of-order" in str(e.value) and "silently accepted" in str(e.value)  # CLinear steps early
    report = assert_fmu_passes(good, allow=("dynamic.out-of-order", "dynamic.reset", "dynamic.tick-contract"))
    assert report.model == "CLinear" and report.find("dynamic.call-sequence", outcome="pass")
    # a user's suite: the plugin's fixture, in a pytest run of its own
    broken = build_c_fmu(tmp_path, guid=WRONG_GUID, name="Wrong.fmu")
    suite = tmp_path / "suite"
    suite.mkdir()
    (suite / "conftest.py").write_text('pytest_plugins = ["fracimp_fmu.check.pytest_plugin"]\n')
    (suite / "test_user.py").write_text(f"def test_it(fmu_check):\n    fmu_check({str(broken)!r})\n")
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(suite)],
                          capture_output=True, text=True, timeout=300, cwd=suite)
    assert proc.returncode == 1 and "1 failed" in proc.stdout, proc.stdout + proc.stderr
    assert "static.guid" in proc.stdout and "wrong GUID" in proc.stdout


def test_bad_command_line_input_is_one_line_and_exit_2(tmp_path):
    fmu = build_c_fmu(tmp_path)
    for args, argument in ([[tmp_path / "missing.fmu"], "argument FMU"],
                           [[fmu, "--reference", tmp_path / "nodir"], "argument --reference"],
                           [[fmu, "--workers", "0"], "argument --workers"],
                           [[fmu, "--timeout", "-1"], "argument --timeout"],
                     [[fmu, "--call-timeout", "0"], "argument --call-timeout"],
                     [[fmu, "--max-model-description", "-2"], "argument --max-model-description"],
                           [[fmu, "--json", "/proc/none/x.json"], "argument --json"],
                           [[], "FMU"]):
        proc, _ = _fracimp_check(*args)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and argument in lines[0], (args, proc.stderr)


# ------------------------------------------------------------------ pieces, in process

def test_crosscheck_compare_agrees_with_fmpy_validate_result():
    """Our per-signal verdict is fmpy's: an exact result passes, a 30 % gain error fails."""
    from fmpy.util import validate_result

    from fracimp_fmu.fmi.crosscheck import reference_run

    slave = load_slave_class(Path(__file__).parents[1] / "fmus" / "MotorPlant.py")
    _, reference, _ = reference_run(slave)
    exact = {n: reference[n].tolist() for n in reference.dtype.names}
    wrong = dict(exact, x=(1.3 * reference["x"]).tolist())
    assert [f.outcome for f in compare(exact, reference, 0.2)] == ["pass", "pass"]
    verdict = {f.subject: f.outcome for f in compare(wrong, reference, 0.2)}
    assert verdict == {"x": "fail", "v": "pass"}
    as_array = np.array([tuple(r) for r in zip(*wrong.values())], dtype=reference.dtype)
    assert validate_result(as_array, reference) > 0 and validate_result(reference.copy(), reference) == 0
    short = {n: v[:100] for n, v in exact.items()}
    assert [f.outcome for f in compare(short, reference, 0.2)] == ["fail"]  # the run must reach StopTime


def test_find_reference_in_the_cross_check_layout(tmp_path):
    folder = tmp_path / "fmus" / "2.0" / "cs" / "linux64" / "tool" / "1.0" / "M"
    folder.mkdir(parents=True)
    (folder / "M_ref.csv").write_text('"time","y"\n0,0\n1,1\n')
    assert find_reference(tmp_path, "M") is None  # no _ref.opt
    (folder / "M_ref.opt").write_text("StartTime, 0\nStopTime, 1\nStepSize, 0.1\nRelTol, 1e-4\n")
    r = find_reference(tmp_path, "M")
    assert r.ref_csv == folder / "M_ref.csv" and r.in_csv is None
    assert r.simulation() == {"start_time": 0.0, "stop_time": 1.0, "step_size": 0.1, "outputs": ["y"],
                              "input": None}


def test_find_reference_prefers_the_fmus_fmi_version(tmp_path):
    for version in ("2.0", "3.0"):
        folder = tmp_path / "fmus" / version / "cs" / "any" / "tool" / "1.0" / "M"
        folder.mkdir(parents=True)
        (folder / "M_ref.csv").write_text('"time","y"\n0,0\n1,1\n')
        (folder / "M_ref.opt").write_text("StartTime, 0\nStopTime, 1\nStepSize, 0.1\nRelTol, 1e-4\n")
    for version in ("2.0", "3.0"):
        assert find_reference(tmp_path, "M", version).ref_csv.parts[-7] == version
    assert find_reference(tmp_path, "M").ref_csv.parts[-7] == "2.0"  # no version: the first by path


def test_allowed_ranges_from_min_max_and_our_descriptions():
    assert allowed_range({"min": "0", "max": "5"}) == (0.0, True, 5.0, True)
    assert allowed_range({}, "mass; allowed: (0, inf)") == (0.0, False, None, False)
    assert allowed_range({}, "order; allowed: [0, 2)") == (0.0, True, 2.0, False)
    assert allowed_range({}, "ticks; allowed: >= 1") == (1.0, True, None, False)
    assert allowed_range({}, "edge; allowed: (0, f_high)") == (0.0, False, None, False)
    assert allowed_range({}, "q; allowed: [1, 10]") == (1.0, True, 10.0, True)
    assert allowed_range({}, "initial position; allowed: finite") == (None, False, None, False)
    assert allowed_range({}, "a gain") is None


def test_reports_of_a_synthetic_run():
    r = FmuReport("m.fmu", "M", [Finding("static.a", "x", "pass", "fine"), Finding("dynamic.b", "fmi2DoStep", "fail",
                                                                                  "bad <&> thing"),
                                 Finding("dynamic.c", "flag", "skip", "n/a"), Finding("static.d", "y", "warn", "hm")],
                  1.5)
    assert not r.passed and r.counts() == {"pass": 1, "fail": 1, "warn": 1, "skip": 1}
    data = json.loads(to_json([r]))
    assert data["passed"] is False and data["fmus"][0]["findings"][1]["message"] == "bad <&> thing"
    root = ET.fromstring(to_junit([r]))
    suite = root.find("testsuite")
    assert (suite.get("tests"), suite.get("failures"), suite.get("skipped")) == ("4", "1", "1")
    [failure] = suite.findall("testcase/failure")
    assert failure.text == "bad <&> thing" and failure.get("type") == "dynamic.b"
    text = table([r])
    assert "FAIL" in text and "fmi2DoStep" in text and "0 of 1 FMUs passed" in text and "fine" not in text
    assert "fine" in table([r], verbose=True)


def test_the_check_command_does_not_import_the_cli():
    """``UsageError`` lives in ``fracimp_fmu.errors``: ``check.command`` -> ``cli`` was a cycle."""
    code = ("import sys, fracimp_fmu.check.command as c, fracimp_fmu.errors as e; "
            "assert 'fracimp_fmu.cli' not in sys.modules, 'cli imported'; "
            "import fracimp_fmu.cli as cli; assert cli.UsageError is e.UsageError is c.UsageError")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
