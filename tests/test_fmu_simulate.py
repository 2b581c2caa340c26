"""Each FMU alone: fmpy.simulate_fmu against the library core, step-size invariance, visible coefficients.

Every case that loads an FMU runs in a subprocess and is judged by its JSON result line, not its exit
code: pythonfmu 0.7.0 can abort at process exit (``free(): corrupted unsorted chunks``) after correct
output (DESIGN.md §7; see tests/fmu_cases/harness.py).
"""

import json

import numpy as np
import pytest

from fmu_cases import reference as ref
from fracimp_fmu.fmi.slave import filters_json

ALL = ("FractionalImpedance", "DobPowerAssist", "MotorPlant", "TickProbe")
STEPS = (1e-4, 5e-4, 1e-3, 5e-3, 7e-4)  # 0.7 ms: not a multiple of the 0.5 ms tick
STOP = 0.05


def _inputs_outputs(name):
    core = ref.core_class(name)
    return [p.name for p in core.INPUTS], [p.name for p in core.OUTPUTS]


@pytest.mark.parametrize("name", ALL)
def test_simulate_fmu_matches_core(fmus, case, name):
    """fmpy.simulate_fmu at 0.1, 0.5, 1, 5 ms and 0.7 ms: every output at every communication point equals
    the core stepped over the same points with the same input samples, to 1e-12 (relative to the scale)."""
    inputs, outputs = _inputs_outputs(name)
    table = ref.input_table(inputs, STOP)
    result = case("case_simulate.py", {"fmu": str(fmus[name]), "steps": list(STEPS), "stop_time": STOP,
                                       "start_values": ref.PARAMS[name], "inputs": table, "outputs": outputs})
    sample = ref.fmpy_sampler(table, inputs)
    for h in STEPS:
        run = result["runs"][repr(h)]
        times = run["time"]
        assert abs(times[-1] - STOP) < 1e-12 and len(times) == round(STOP / h) + 1 + (h == 7e-4)
        expected = ref.run_core(name, ref.PARAMS[name], times, sample)
        got = np.array([run[o] for o in outputs]).T
        assert np.all(np.isfinite(got))
        assert np.any(got != 0.0), f"{name}: a trivial run tests nothing"
        for j, o in enumerate(outputs):
            assert ref.close(got[:, j], expected[:, j], 1e-12), (name, h, o, np.max(np.abs(got[:, j] - expected[:, j])))


@pytest.mark.parametrize("name", ALL)
def test_outputs_do_not_depend_on_the_communication_step(fmus, case, name):
    """DESIGN.md §5: for the same input samples the outputs are identical at common points whether the
    master steps at 0.1, 0.5, 0.7, 1 or 5 ms (inputs piecewise constant on 35 ms blocks). Bit for bit for
    the controllers (same ticks, same arithmetic); the plant integrates exactly for any step, so its
    results agree to rounding."""
    inputs, outputs = _inputs_outputs(name)
    block, stop = 0.035, 0.07
    levels = {n: [float(ref.signal(n, 0.0123)), float(ref.signal(n, 0.0456))] for n in inputs}
    cases = []
    for h in STEPS:
        n = round(stop / h)
        seq = {i: [levels[i][int((k * h) / block + 1e-9)] for k in range(n)] for i in inputs}
        cases.append({"name": f"h={h}", "fmu": name,
                      "actions": [["init", ref.PARAMS[name]], ["steps", 0.0, h, n, seq]]})
    result = case("case_actions.py", {"fmus": {name: str(fmus[name])}, "cases": cases})
    at_blocks = {}
    for h, c in zip(STEPS, result["cases"]):
        init, steps = c["actions"]
        assert init["status"] == "OK" and steps["status"] == "OK", c
        rows = steps["value"]
        at_blocks[h] = np.array([rows[round(j * block / h) - 1] for j in (1, 2)])
    # the core with the same piecewise-constant input, stepped at the tick
    core = ref.new_core(name, ref.PARAMS[name])
    h0 = 1e-4
    expected = []
    for k in range(round(stop / h0)):
        u = [levels[i][int((k * h0) / block + 1e-9)] for i in inputs]
        ref.step(core, k * h0, h0, u)
        if round((k + 1) * h0 / block, 9) in (1.0, 2.0):
            expected.append(ref.outputs_of(core))
    expected = np.array(expected)
    for h, got in at_blocks.items():
        if name == "MotorPlant":
            assert ref.close(got, expected, 1e-12), (h, got - expected)
        else:
            assert np.array_equal(got, expected), (h, got - expected)


@pytest.mark.parametrize("name", ("FractionalImpedance", "DobPowerAssist", "TickProbe"))
def test_filter_coefficients_in_use_are_visible(fmus, case, name):
    """The calculated parameter ``filter_coefficients`` is the JSON of the filters the core uses (exact
    floats), in initialization mode and after; instantiating with the defaults does not fit."""
    params = ref.PARAMS[name]
    cases = [{"name": "defaults", "fmu": name, "actions": [["setup", 0.0], ["enter"], ["get", "filter_coefficients"],
                                                            ["exit"], ["get", "filter_coefficients"]]},
             {"name": "params", "fmu": name, "actions": [["init", params], ["get", "filter_coefficients"]]}]
    result = case("case_actions.py", {"fmus": {name: str(fmus[name])}, "cases": cases, "report_modules": True})
    defaults, custom = result["cases"]
    assert defaults["actions"][2]["value"] == defaults["actions"][4]["value"] == [filters_json(ref.new_core(name, {}))]
    assert custom["actions"][1]["value"] == [filters_json(ref.new_core(name, params))]
    shown = json.loads(custom["actions"][1]["value"][0])
    if name != "TickProbe":
        assert shown, f"{name} with {params} uses fractional filters: they must be shown"
    assert not [m for m in result["modules"] if m.endswith(".fractional.fit") or m.endswith(".fractional.gspo")], \
        "an instance with shipped coefficients must not import the fitting code"


@pytest.mark.parametrize("name", ALL)
def test_fmu_reports_its_start_values_and_initial_outputs(fmus, case, name):
    """Right after instantiation every parameter and input reads back its start value bit for bit; in
    initialization mode the outputs are the initial unknowns the modelDescription declares (0 for a
    controller's held output, x0 and v0 for the plant)."""
    from fracimp_fmu.fmi.variables import core_variables

    specs = [s for s in core_variables(ref.core_class(name)) if s.start is not None]
    outputs = [p.name for p in ref.core_class(name).OUTPUTS]
    changed = {"MotorPlant": {"x0": 0.125, "v0": -0.375}}.get(name, {})
    cases = [{"name": "starts", "fmu": name, "actions": [["get", *[s.name for s in specs]]]},
             {"name": "initial", "fmu": name, "actions": [["setup", 0.0], ["enter"], ["set", changed],
                                                          ["get", *outputs]]}]
    r = case("case_actions.py", {"fmus": {name: str(fmus[name])}, "cases": cases})
    starts, initial = r["cases"]
    assert starts["actions"][0]["value"] == [s.start for s in specs]
    assert all(a["status"] == "OK" and a["log"] == [] for a in initial["actions"])
    expected = [changed["x0"], changed["v0"]] if name == "MotorPlant" else [0.0] * len(outputs)
    assert initial["actions"][-1]["value"] == expected
