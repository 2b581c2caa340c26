"""The FMUs in a second master: libcosim (OSP, through libcosimpy) against an fmpy loop.

Both run a controller FMU and the plant FMU in a closed loop (controller F_m -> plant, plant x ->
controller) with libcosim's semantics (Jacobi transfer after every step) and its time arithmetic
(integer nanoseconds: ``t = n h_ns / 1e9``, ``dt = t_(n+1) - t_n``). With the same times the FMUs must
agree bit for bit (the requirement is 1e-9 relative; anything above rounding would be a semantic bug).

Every case that loads an FMU runs in a subprocess and is judged by its JSON result line, not its exit
code: pythonfmu 0.7.0 can abort at process exit (``free(): corrupted unsorted chunks``) after correct
output (DESIGN.md §7; see tests/fmu_cases/harness.py). libcosim steps the FMUs from its worker threads.
"""

import numpy as np
import pytest

from fmu_cases import reference as ref

LOOPS = {
    "FractionalImpedance": {"B_d": 20.0, "M_d": 0.05},
    "DobPowerAssist": ref.PARAMS["DobPowerAssist"],
}


@pytest.mark.parametrize("controller", LOOPS)
@pytest.mark.parametrize("step_ns", (100_000, 700_000))
def test_libcosim_gives_the_results_of_fmpy(fmus, case, controller, step_ns):
    n = min(60_000_000 // step_ns, 400)  # 40 ms at 0.1 ms, 60 ms at 0.7 ms (not a multiple of the tick)
    args = {"controller": str(fmus[controller]), "plant": str(fmus["MotorPlant"]),
            "controller_params": LOOPS[controller], "plant_params": {"M": 0.5, "B": 1.0}, "F_h": 1.0,
            "step_ns": step_ns, "n": n}
    cosim = case("case_libcosim.py", {**args, "mode": "libcosim"})
    loop = case("case_libcosim.py", {**args, "mode": "fmpy"})
    assert cosim["ok"] and loop["status"] == 0 and loop["log"] == []
    assert cosim["steps"] == list(range(1, n + 1))
    assert cosim["times_ns"] == [k * step_ns for k in range(1, n + 1)]
    for name in ("F_m", "x", "v"):
        a, b = np.array(cosim[name]), np.array(loop[name])
        assert a.shape == b.shape == (n,)
        assert np.any(b != 0.0)
        assert ref.close(a, b, 1e-9), (name, np.max(np.abs(a - b)))
        assert np.array_equal(a, b), (name, "same time arithmetic: expected bitwise agreement",
                                      np.max(np.abs(a - b)))
