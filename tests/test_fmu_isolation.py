"""Isolation: FMUs and instances in one process share no state or code; an FMU needs only numpy.

Every case that loads an FMU runs in a subprocess and is judged by its JSON result line, not its exit
code: pythonfmu 0.7.0 can abort at process exit (``free(): corrupted unsorted chunks``) after correct
output (DESIGN.md §7; see tests/fmu_cases/harness.py).
"""

import os
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from fmu_cases import reference as ref

ALL = ("FractionalImpedance", "DobPowerAssist", "MotorPlant", "TickProbe")


def _package(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml")).find("VendorAnnotations/Tool/Build").get("package")


def test_fmus_and_instances_in_one_process_do_not_interfere(fmus, case):
    """Four different FMUs, two instances of FractionalImpedance and of TickProbe with different
    parameters, stepped interleaved in one process: each instance gives what the library core gives
    alone; each FMU runs its own modules (its own bundle, its own pythonfmu runtime, no process-wide
    ``pythonfmu``); no two instances share a core object or a state array."""
    h, n = 5e-4, 60
    instances = [["fi_a", "FractionalImpedance", ref.PARAMS["FractionalImpedance"]],
                 ["fi_b", "FractionalImpedance", {"B_d": 45.0, "K_d": 900.0}],
                 ["dob", "DobPowerAssist", ref.PARAMS["DobPowerAssist"]],
                 ["plant", "MotorPlant", ref.PARAMS["MotorPlant"]],
                 ["tp_a", "TickProbe", ref.PARAMS["TickProbe"]],
                 ["tp_b", "TickProbe", {"gain": 0.5, "rate_ratio": 3}]]
    t = np.arange(n) * h
    inputs = {fmu: {p.name: ref.signal(p.name, t + 0.001 * k).tolist()
                    for p in ref.core_class(fmu).INPUTS} for k, fmu in enumerate(ALL)}
    r = case("case_isolation.py", {"fmus": {name: str(fmus[name]) for name in ALL}, "instances": instances,
                                   "h": h, "n": n, "inputs": inputs})
    assert r["worst"] == 0 and r["log"] == []
    for name, fmu, params in instances:
        core = ref.new_core(fmu, params)
        expected = []
        for k in range(n):
            u = [inputs[fmu][p.name][k] for p in ref.core_class(fmu).INPUTS]
            ref.step(core, k * h, h, u)
            expected.append(ref.outputs_of(core))
        assert r["rows"][name] == expected, name  # bit for bit
    packages = {fmu: _package(fmus[fmu]) for fmu in ALL}
    for name, fmu, _ in instances:
        s = r["slaves"][name]
        assert s["class_module"].startswith(f"{fmu}_"), s
        if fmu != "TickProbe":  # TickProbe's core lives in its entry script
            assert s["core_module"].startswith(packages[fmu] + "."), s
    assert r["slaves"]["fi_a"]["core_id"] != r["slaves"]["fi_b"]["core_id"]
    assert r["shared_arrays"] == []
    modules = r["modules"]
    assert "pythonfmu" not in modules and not any(m.startswith("fracimp_fmu.") or m == "fracimp_fmu" for m in modules)
    for fmu, package in packages.items():
        assert f"{package}._pythonfmu.fmi2slave" in modules


@pytest.mark.parametrize("name", ("FractionalImpedance", "DobPowerAssist", "MotorPlant"))
def test_fmu_runs_with_only_numpy_and_pythonfmu_runtime(fmus, case, name, tmp_path):
    """The FMU in a child interpreter where fracimp_fmu, scipy, matplotlib and pythonfmu cannot be
    imported (python -I -s, plus an import blocker installed before anything else): it instantiates,
    initialises and steps with its defaults, and gives the library core's results."""
    h, n = 5e-4, 30
    core = ref.core_class(name)
    inputs = {p.name: ref.signal(p.name, np.arange(n) * h).tolist() for p in core.INPUTS}
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["PYTHONNOUSERSITE"] = "1"
    r = case("case_numpy_only.py", {"fmu": str(fmus[name]), "h": h, "n": n, "inputs": inputs,
                                    "blocked": ["fracimp_fmu", "scipy", "matplotlib", "pythonfmu"]},
             env=env, cwd=tmp_path, python_flags=["-I", "-s"])
    assert r["error"] is None and r["blocked_attempts"] == [], (r["error"], r["blocked_attempts"], r["log"])
    assert r["statuses"] == {"setup": 0, "enter": 0, "set": 0, "exit": 0}, r["log"]
    assert r["step_status"] == 0, r["log"]
    expected = []
    c = ref.new_core(name, {})
    for k in range(n):
        u = [inputs[p.name][k] for p in core.INPUTS]
        ref.step(c, k * h, h, u)
        expected.append(ref.outputs_of(c))
    assert r["rows"] == expected
    assert not [m for m in r["modules"] if m.split(".")[0] in ("fracimp_fmu", "scipy", "matplotlib", "pythonfmu")]
