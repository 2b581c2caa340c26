"""``fracimp check`` on legal FMUs we did not build with pythonfmu: each of tests/cfmu/legal.c's variants
does something FMI 2.0 allows that a checker can get wrong, and passes (warnings at most); under
``--strict`` what the standard does not require of the FMU fails. A hung FMI call is reported as such,
once, after ``--call-timeout`` (not after the process timeout), and the check goes on.
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cfmu.build import LEGAL, build_legal_fmu

FRACIMP = shutil.which("fracimp", path=str(Path(sys.executable).parent)) or "fracimp"
# the warnings each legal FMU may get (rule, subject), nothing else
WARNINGS = {
    "CTypes": set(),
    "CStop": set(),
    "CNoUnits": {("static.units", n) for n in ("u", "y", "g", "tau")},
    "CParams": {("dynamic.out-of-order", "fmi2SetReal")},
    "CLax": {("dynamic.out-of-order", "fmi2SetReal"), ("dynamic.bad-input", "u"), ("dynamic.bad-input", "g"),
             ("dynamic.bad-input", "tau")},
}


def _check(*args):
    proc = subprocess.run([FRACIMP, "check", "--no-progress", *map(str, args)], capture_output=True, text=True,
                          timeout=600)
    return proc


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The C test FMUs built once; one check of the legal ones and the hanging one, one --strict check."""
    out = tmp_path_factory.mktemp("legal")
    paths = {name: build_legal_fmu(out, name) for name in [*LEGAL, "CHang"]}
    proc = _check(*paths.values(), "--call-timeout", "1", "--timeout", "120", "--json", out / "all.json")
    strict = _check(paths["CLax"], "--strict", "--json", out / "strict.json")
    models = {r["model"]: r for r in json.loads((out / "all.json").read_text())["fmus"]}
    return {"proc": proc, "models": models, "strict": strict,
            "strict_report": json.loads((out / "strict.json").read_text())["fmus"][0]}


def _by(report, outcome):
    return [f for f in report["findings"] if f["outcome"] == outcome]


@pytest.mark.parametrize("name", LEGAL)
def test_legal_fmu_passes_with_the_expected_warnings_only(runs, name):
    r = runs["models"][name]
    assert r["passed"] and not _by(r, "fail"), _by(r, "fail")
    assert {(f["rule"], f["subject"]) for f in _by(r, "warn")} == WARNINGS[name]
    for f in _by(r, "warn"):
        assert f["section"].startswith("FMI 2.0.4 §"), f
    for rule in ("static.archive", "dynamic.call-sequence", "dynamic.reset", "dynamic.two-instances",
                 "dynamic.state", "dynamic.variable-step", "dynamic.out-of-order"):
        assert any(f["rule"] == rule and f["outcome"] == "pass" for f in r["findings"]), (name, rule)


def test_enumeration_boolean_string_variables_are_read_and_written_by_their_fmi_type(runs):
    r = runs["models"]["CTypes"]
    text = json.dumps(r)
    assert "KeyError" not in text and "Enumeration" not in text.replace("declaredType", "")
    [seq] = [f for f in r["findings"] if f["rule"] == "dynamic.call-sequence"]
    assert seq["outcome"] == "pass"


def test_legal_self_termination_is_recognised(runs):
    r = runs["models"]["CStop"]
    [seq] = [f for f in r["findings"] if f["rule"] == "dynamic.call-sequence"]
    assert "ended itself in the step from t = 0.5" in seq["message"] and "50 steps" in seq["message"], seq
    state = [f for f in r["findings"] if f["rule"] == "dynamic.state"]
    assert [f["outcome"] for f in state] == ["pass", "pass"] and all("ended itself" in f["message"] for f in state)


def test_a_hung_call_is_reported_once_after_the_call_timeout_and_the_check_goes_on(runs):
    r = runs["models"]["CHang"]
    hung = [f for f in r["findings"] if "hangs" in f["message"]]
    assert len(hung) == 1, hung
    [f] = hung
    # a NaN step size is the importer's error (FMI 2.0.4 §4.2.2): a warning unless --strict, hang or not
    assert (f["rule"], f["subject"], f["outcome"]) == ("dynamic.out-of-order", "fmi2DoStep", "warn")
    assert "fmi2DoStep(0.0, nan) did not return within 1 s" in f["message"] and f["section"] == "FMI 2.0.4 §4.2.2"
    assert f["message"].endswith("requires communicationStepSize > 0 of the importer; it does not require the FMU "
                                 "to detect a step size that is not; fails under --strict)")
    assert "no result within" not in json.dumps(r)  # not the process timeout of 120 s
    # the cases after the hung one ran in a new child process and passed
    after = [g for g in r["findings"] if g["rule"] == "dynamic.out-of-order" and "value reference" in g["message"]]
    assert after and all(g["outcome"] == "pass" for g in after)
    assert not _by(r, "fail")


def test_strict_fails_what_the_standard_does_not_require(runs):
    assert runs["strict"].returncode == 1
    r = runs["strict_report"]
    failed = {(f["rule"], f["subject"]) for f in _by(r, "fail")}
    assert failed == WARNINGS["CLax"]
    assert not _by(r, "warn")
    assert runs["proc"].returncode == 0  # the legal ones pass (above), CHang with a warning
