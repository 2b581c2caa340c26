"""FMU state and reset: get/set/serialise/deserialise round-trip the whole state bit-exactly; fmi2Reset
gives a fresh instance.

Every case that loads an FMU runs in a subprocess and is judged by its JSON result line, not its exit
code: pythonfmu 0.7.0 can abort at process exit (``free(): corrupted unsorted chunks``) after correct
output (DESIGN.md §7; see tests/fmu_cases/harness.py).
"""

import numpy as np
import pytest

from fmu_cases import reference as ref
from fracimp_fmu.fmi.state import from_bytes

ALL = ("FractionalImpedance", "DobPowerAssist", "MotorPlant", "TickProbe")


def _scenario(name, h, n):
    core = ref.core_class(name)
    inputs = {p.name: ref.signal(p.name, np.arange(n) * h).tolist() for p in core.INPUTS}
    return inputs, [p.name for p in core.OUTPUTS]


@pytest.mark.parametrize("name", ALL)
def test_state_round_trips_bit_exactly(fmus, case, name):
    """After k steps (at 0.7 ms, so the tick phase is mid-sample), the state is taken and serialised;
    restoring it into the same instance and into a fresh, merely instantiated one reproduces the rest of
    the run bit for bit, and re-serialising the restored state gives the same bytes (filter memories,
    tick counter, velocity estimate, held inputs and outputs, parameters, time)."""
    h, n, k = 7e-4, 60, 23
    inputs, outputs = _scenario(name, h, n)
    r = case("case_state.py", {"fmu": str(fmus[name]), "params": ref.PARAMS[name], "h": h, "n": n, "k": k,
                               "inputs": inputs, "outputs": outputs})
    assert set(r["statuses"].values()) == {0}, (r["statuses"], r["log"])
    assert r["log"] == []
    assert np.any(np.array(r["reference"]) != 0.0)
    assert r["same"] == r["reference"]
    assert r["fresh"] == r["reference"]
    assert r["blob_same"] == r["blob"] and r["blob_fresh"] == r["blob"]
    info, arrays = from_bytes(bytes.fromhex(r["blob"]))
    # the state holds the whole core state: the same keys, shapes and values as the library core's
    core = ref.new_core(name, ref.PARAMS[name])
    for i in range(k):
        u = [inputs[p][i] for p in inputs]
        ref.step(core, i * h, h, u)
    expected = core.get_state()
    assert set(arrays) == set(expected)
    for key, value in expected.items():
        assert arrays[key].dtype == value.dtype and np.array_equal(arrays[key], value), key
    assert info["t_next"] == (k - 1) * h + h and info["phase"] == "step mode"
    assert all(info["values"][p] == v for p, v in ref.PARAMS[name].items())


@pytest.mark.parametrize("name", ALL)
def test_reset_gives_the_results_of_a_fresh_instance(fmus, case, name):
    """fmi2Reset after a run with other parameters, then the same run as a fresh instance: identical."""
    h, n = 5e-4, 40
    inputs, _ = _scenario(name, h, n)
    other = {"FractionalImpedance": {"K_d": 1000.0, "B_d": 5.0}, "DobPowerAssist": {"A": 50.0},
             "MotorPlant": {"M": 3.0}, "TickProbe": {"gain": 3.0}}[name]
    run = [["init", ref.PARAMS[name]], ["steps", 0.0, h, n, inputs]]
    cases = [{"name": "fresh", "fmu": name, "actions": run},
             {"name": "reset", "fmu": name, "actions": [["init", other], ["steps", 0.0, h, 7, inputs], ["terminate"],
                                                         ["reset"], *run]}]
    r = case("case_actions.py", {"fmus": {name: str(fmus[name])}, "cases": cases})
    fresh, reset = r["cases"]
    assert [a["status"] for a in fresh["actions"]] == ["OK", "OK"]
    assert [a["status"] for a in reset["actions"]] == ["OK"] * 6
    assert reset["actions"][-1]["value"] == fresh["actions"][-1]["value"]
    assert reset["actions"][1]["value"] != fresh["actions"][1]["value"][:7]  # the other parameters did matter
