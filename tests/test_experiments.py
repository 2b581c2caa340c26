"""The paper's experiments through the FMUs (issue 6): orchestration/step_responses.py (experiment 1, Fig. 7),
felt_impedance.py (experiment 2, Eq. 9, a short run) and power_assist.py (experiment 3, §IV, Eq. 12).

They load pythonfmu FMUs, so each runs in a child process (tests/fmu_cases/case_experiment.py) judged by its
result line (pythonfmu 0.7.0 can abort at exit after correct output; tests/conftest.py). The truths are the
library's computations, the closed forms, the exact 2 sqrt(t/pi), Eq. 9, Eq. 12 and the exact sampled-data
model of the co-simulated loops; the tolerances are derived beside each assertion.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

from fracimp_fmu.analysis.dob import DobLoop
from fracimp_fmu.control import DobPowerAssist, FractionalImpedance
from fracimp_fmu.control.impedance import DERIVATIVE_ZETA, derivative_filter
from fracimp_fmu.fractional import grunwald_letnikov, integrator

EPS = np.finfo(float).eps
T, M_RATE = 1e-3, 2  # FMU defaults: input period, rate ratio
T_FAST = T / M_RATE


def _fmus_dir(fmus):
    d = Path(fmus["FractionalImpedance"]).parent
    assert Path(fmus["DobPowerAssist"]).parent == d and Path(fmus["MotorPlant"]).parent == d
    return str(d)


def _l1(b, a, n):
    return float(np.sum(np.abs(lfilter(b, a, np.r_[1.0, np.zeros(n - 1)]))))


# -- experiment 1: Fig. 7 ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def fig7(fmus, case, tmp_path_factory):
    out = tmp_path_factory.mktemp("step_responses")
    r = case("case_experiment.py", {"module": "step_responses", "call": "run",
                                     "kwargs": {"out_dir": str(out), "fmus_dir": _fmus_dir(fmus)}})
    assert (out / "step_responses.png").stat().st_size > 20000 and (out / "step_responses.json").is_file()
    return r["result"]


def test_step_response_system_file_holds_the_derived_drive(fig7):
    """The shaped x and v_ref make the velocity estimate an exact unit step; the file has those numbers."""
    assert fig7["drive"]["file_agrees"] and fig7["lowpass"]["file_agrees"]
    # Library check of the derivation on the sampled signals: e_x grows to 2 m over 2 s, so its rounding
    # (eps * 2 m) passes the estimate's l1 gain (sum |s H impulse response|, 1414 1/s) at most once.
    num, den = derivative_filter(250.0, T)
    assert fig7["drive"]["estimate_max_error"] <= EPS * 2.0 * _l1(num[1], den, 400)
    # The delay of the estimate behind a v_ref step: the DC group delay of H, 2 zeta / w (w pre-warped),
    # plus half an input period (the Tustin integral of the sampled step, differentiated back).
    w = 2.0 / T * math.tan(math.pi * 250.0 * T)
    assert fig7["velocity_estimate_delay_s"] == pytest.approx(2 * DERIVATIVE_ZETA / w + T / 2, rel=1e-9)


def test_fmu_step_responses_are_the_library_computation(fig7):
    """FMU traces against the library (same maths, other code), bounds from the rounding they go through."""
    n_slow = round(fig7["stop_time_s"] / T)
    e_x = 2.0 + 1e-3  # largest position error [m] of the drives (1 m/s for 2 s, plus the cosine)
    num, den = derivative_filter(250.0, T)
    # Rounding of e_x through the estimate, made by both sides, passed through the l1 gain of the filter.
    per_input = 2 * EPS * e_x * _l1(num[1], den, 400)
    filt = FractionalImpedance().filter
    l1_mr = float(np.sum(np.abs(filt.simulate(np.r_[1.0, np.zeros(2 * n_slow - 1)]))))
    # The recursion's own rounding, on both sides: at most eps times the sum of |terms| of a tick, each
    # passed through the all-pole part 1/A (its l1 gain is large: poles near 1, nearly cancelled by zeros).
    y_raw = float(np.max(np.abs(filt.simulate(np.ones(n_slow))))) / filt.scale
    per_tick = EPS * (np.sum(np.abs(filt.num)) + np.sum(np.abs(filt.den[1:])) * y_raw)
    recursion = 2 * per_tick * _l1([1.0], filt.den, 2 * n_slow) * filt.scale
    gl = grunwald_letnikov(integrator(0.5), 2000, T)
    l1_gl = float(np.sum(np.abs(gl.scale * gl.num)))
    bound = {"fractional": per_input * l1_mr + recursion, "fractional_vstep": per_input * l1_mr + recursion,
             "gl": (per_input + n_slow * EPS) * l1_gl,
             # Tustin sum of n_slow samples of v_ref, and the plant's exact ZOH recursion (n rows of eps).
             "integrator": n_slow * EPS * fig7["stop_time_s"], "lowpass": 2 * M_RATE * n_slow * EPS}
    for name, b in bound.items():
        assert b < 1e-9
        assert fig7["vs_library_max_abs"][name] <= b, (name, fig7["vs_library_max_abs"][name], b)
    assert fig7["vs_library_max_rel"]["lowpass"] < 1e-12


def test_fractional_step_responses_against_the_exact_one(fig7):
    """Stated approximation errors against 2 sqrt(t/pi) (t after the step)."""
    mr = {tuple(w["t_s"]): w for w in fig7["vs_exact"]["fractional"]}
    # The shipped 1-100 Hz, order-3 fit: inside the band's times (20-160 ms) within 3 % (measured 2.2 %,
    # RMS 1.3 %; the first table's fit, with a +51 dB peak at 665 Hz, rang between the ticks: 8.6 %).
    assert mr[0.02, 0.16]["max_rel"] < 0.03 and mr[0.02, 0.16]["rms_rel"] < 0.02
    assert mr[0.002, 0.02]["rms_rel"] < 0.05
    # Beyond the band it levels off at its DC gain K, as the low-pass with that K and its slowest pole:
    # both within 2 % of K at 2 s (the low-pass is 1 - exp(-2 s / 0.5 s) = 98.2 % there).
    fin = fig7["final"]
    assert abs(fin["fractional"] / fin["fractional_dc_gain"] - 1) < 0.01
    K, tau = fin["fractional_dc_gain"], fig7["lowpass"]["tau_s"]
    assert fin["lowpass"] == pytest.approx(-K * math.expm1(-fin["lowpass_t_s"] / tau), rel=1e-12)
    assert fin["exact 2 sqrt(t/pi)"] > 1.5 * fin["fractional"]  # the ideal keeps growing
    # Grünwald-Letnikov: sum of the weights Gamma(j+1.5)/(Gamma(1.5) j!) = 2 sqrt(j T/pi) (1 + 3/(8 j) + O(j^-2)).
    for w in fig7["vs_exact"]["gl"]:
        j = w["t_s"][0] / T
        assert w["max_rel"] <= 3 / (8 * j) + 1 / j**2, w
    # The estimated step lags by 1.2 ms: 10 % below the exact step's response at 10 ms, less later.
    assert fig7["vstep_vs_step_max_rel_after_10ms"] < 0.12


def test_fmu_integrator_is_exact_at_the_input_samples(fig7):
    # r = 1: K_d (x_ref - x), the sampled integral held over the fast ticks: t minus at most one fast tick.
    assert fig7["integrator_vs_t_max_abs"] == pytest.approx(T_FAST, rel=1e-9)
    assert fig7["probes"]["integrator"][1] == pytest.approx(0.01, rel=1e-12)


# -- experiment 2: the felt impedance, a short run ------------------------------------------------------------

def test_felt_impedance_short_run_matches_the_predictions(fmus, case):
    """1 s of transient and a 1 s window (1 Hz bins): the co-simulated F_h / v against the exact discrete
    prediction (0.5 dB / 3 deg, 1-100 Hz) and Eq. 9 (2 dB, 2-20 Hz) for r = 0, 0.5, 1."""
    r = case("case_experiment.py", {"module": "felt_impedance", "call": "measure",
                                     "kwargs": {"fmus": _fmus_dir(fmus), "settle": 0.5, "window": 1.0}})["result"]
    assert r["f_hz"][0] == 1.0 and r["f_hz"][-1] == 100.0
    for order in ("0.0", "0.5", "1.0"):
        res = r[order]
        assert res["vs_discrete_max_dB"] < 0.5 and res["vs_discrete_max_deg"] < 3.0, (order, res)
        assert res["vs_eq9_2_20Hz_max_dB"] < 2.0, (order, res)


# -- experiment 3: power assist -------------------------------------------------------------------------------

SETTLE = 2.0  # the slow assisted mode (0.5 s) leaves e^-4 of its start: < 0.2 dB at the worst bin


@pytest.fixture(scope="module")
def assist(fmus, case, tmp_path_factory):
    out = tmp_path_factory.mktemp("power_assist")
    r = case("case_experiment.py", {"module": "power_assist", "call": "run",
                                     "kwargs": {"out_dir": str(out), "fmus_dir": _fmus_dir(fmus), "settle": SETTLE}})
    assert (out / "power_assist.png").stat().st_size > 20000 and (out / "power_assist.json").is_file()
    return r["result"]


@pytest.mark.parametrize("design", ["q=1", "q=1.5"])
def test_dob_estimate_tracks_the_human_force(assist, design):
    res = assist["designs"][design]
    s, sine = res["step"], res["sine"]
    # Step: the estimate settles on the push (Q has unit DC gain; the model is the plant): no steady-state
    # error beyond rounding, and none of the slow assisted motion leaks into it.
    assert abs(s["steady_state_error_N"]) < 1e-4 and s["max_error_after_100ms_N"] < 1e-3
    # It rises as Q does, later by the loop's sampling delays (1-3 ms: T_in + T_fast for q = 1, see below).
    for k in ("t50", "t90"):
        assert 1.0 < s[f"{k}_ms"] - s[f"{k}_Q_ms"] < 3.0, (k, s)
    # 2 Hz sine: gain and delay of the estimate are those of the exact sampled-data model ...
    assert abs(sine["estimate_vs_discrete_dB"]) < 0.01 and abs(sine["estimate_vs_discrete_deg"]) < 0.05
    assert abs(sine["estimate_delay_ms"] - sine["estimate_delay_discrete_ms"]) < 0.01
    assert abs(sine["estimate_gain_dB"]) < 0.2
    # ... its time-domain RMS error is |1 - G| of that gain and delay (about omega * delay: 14-17 %) ...
    G = 10 ** (sine["estimate_gain_dB"] / 20) * np.exp(1j * np.radians(sine["estimate_phase_deg"]))
    assert sine["estimate_rms_error_rel"] == pytest.approx(abs(1 - G), rel=1e-3)
    assert sine["estimate_rms_error_rel"] < 0.2
    # ... and the delay exceeds the phase delay of Q alone by the sampling: v stands for the velocity T_in
    # before the middle of a tick, and the tick's output is published T_fast / 2 after it and held T_fast.
    excess = sine["estimate_delay_ms"] - sine["estimate_delay_continuous_ms"]
    if design == "q=1":
        assert excess == pytest.approx(1e3 * (T + T_FAST), abs=0.05)
    else:  # the fractional part runs on the mean of the previous input period: up to T_in more
        assert 1e3 * (T + T_FAST) < excess < 1e3 * (2 * T + T_FAST)
    # Across 1-100 Hz the estimate F_h_est / F_h is the discrete prediction.
    assert res["estimate"]["vs_discrete_max_dB"] < 0.01 and res["estimate"]["vs_discrete_max_deg"] < 0.1


@pytest.mark.parametrize("design", ["q=1", "q=1.5"])
def test_assisted_motion_against_the_unassisted_one(assist, design):
    res, off = assist["designs"][design], assist["designs"]["unassisted"]
    # Step: the plant alone (1/(M s + B)) and the assisted loop share the time constant M/B = M_m/B_m, so
    # the velocity ratio at 2 s is Eq. 12's DC assistance (B_m + A) B / (B_m (B + A)) = 4.96.
    c = DobPowerAssist()
    assert res["step"]["assist_ratio_eq12_dc"] == pytest.approx((c.B_m + c.A) * 1.0 / (c.B_m * (1.0 + c.A)), rel=1e-6)
    assert res["step"]["assist_ratio_v_final"] == pytest.approx(res["step"]["assist_ratio_eq12_dc"], rel=0.01)
    assert off["step"]["v_final"] == pytest.approx(-math.expm1(-1.9 / 0.5), rel=1e-9)  # 1 N from 0.1 s
    # 2 Hz: |T_yf / P| of Eq. 12 (13.8 dB), within the 2 dB allowed to Eq. 12 below 20 Hz.
    loop = DobLoop(q=res["design"]["q"], tau_q=res["design"]["tau_q_s"])  # default plant = nominal model
    eq12 = 20 * np.log10(abs(loop.admittance([2.0])[0] / loop.plant_admittance([2.0])[0]))
    assert abs(res["sine"]["assist_dB"] - eq12) < 0.5


def test_unassisted_plant_admittance_is_P(assist):
    # Exact ZOH integration: the ZOH equivalent of P (left: the transient, e^-4 of the start), which lags
    # P(j w) by half a plant step (omega h / 2 = 1.8 deg at 100 Hz).
    a = assist["designs"]["unassisted"]["admittance"]
    assert a["vs_P_zoh_max_dB"] < 0.05 and a["vs_P_zoh_max_deg"] < 0.3
    assert a["vs_P_max_dB"] < 0.05 and a["vs_P_max_deg"] < math.degrees(np.pi * 100 * 1e-4) + 0.3


@pytest.mark.parametrize("design", ["q=1", "q=1.5"])
def test_assisted_admittance_matches_eq12_and_the_discrete_prediction(assist, design):
    a = assist["designs"][design]["admittance"]
    assert a["vs_discrete_max_dB"] < 0.5 and a["vs_discrete_max_deg"] < 3.0, a
    assert a["vs_eq12_2_20Hz_max_dB"] < 2.0, a


def test_fractional_q_rolls_the_estimate_off_faster(assist):
    """Same -3 dB bandwidth (16 Hz); q = 1.5 rolls off 15 dB/decade more: at 100 Hz 3 dB lower or more,
    in the co-simulation as in the prediction, and the noise gain |Q P_n^-1| at 200 Hz is lower."""
    q1, q15 = assist["designs"]["q=1"], assist["designs"]["q=1.5"]
    assert q1["design"]["bandwidth_hz"] == pytest.approx(q15["design"]["bandwidth_hz"], rel=1e-12)
    assert q1["estimate"]["measured_dB"][-1] - q15["estimate"]["measured_dB"][-1] > 3.0
    assert q15["design"]["noise_gain_200Hz_Ns_per_m"] < 0.5 * q1["design"]["noise_gain_200Hz_Ns_per_m"]
