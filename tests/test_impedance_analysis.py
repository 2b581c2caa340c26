"""Analysis of the impedance loop against simulation of the cores (the reference Jacobi loop) and Eq. 9.

The lifted model is built from the blocks' coefficients, not from the cores' code, so agreement with
``simulate_loop`` checks both. The frequency-domain checks use one multisine run per ``r`` (the loop is
linear), on DFT bins of the 1 s steady-state window, so the measurement has no leakage.
"""

import numpy as np
import pytest
from scipy import signal

from fracimp_fmu.analysis import (TickSystem, bin_frequencies, controller_ticks, impedance_continuous,
                                  impedance_discrete, impedance_loop, margins, measure_response, return_ratio,
                                  stability, tf_to_ss, velocity_stability, zoh)
from fracimp_fmu.analysis.impedance import _velocity_loop
from fracimp_fmu.analysis.lifted import jacobi_loop
from fracimp_fmu.control import MotorPlant, simulate_loop, zoh_step
from fracimp_fmu.control.impedance import FractionalImpedance, derivative_filter

K0, F_X = 150.0, 20.0  # |K_d (j w)^-r| = K0 at 20 Hz for every r


def controller(r, **kw):
    return FractionalImpedance(r=r, K_d=K0 * (2 * np.pi * F_X) ** r, **kw)


# --- building blocks -----------------------------------------------------------------------------------------

def test_tf_to_ss_matches_polynomial_response():
    num, den = [[0.2, -0.1, 0.4], [1.0, 0.0, 0.0]], [1.0, -1.2, 0.5]
    A, B, C, D = tf_to_ss(num, den)
    z = np.exp(1j * np.linspace(0.01, 3.1, 7))
    for row, c, d in zip(num, C, D):
        ss = np.array([c @ np.linalg.solve(zi * np.eye(2) - A, B[:, 0]) + d[0] for zi in z])
        np.testing.assert_allclose(ss, np.polyval(row[::-1], 1 / z) / np.polyval(den[::-1], 1 / z), rtol=1e-12)


def test_zoh_matches_the_exact_plant_step():
    M, B, h = 0.5, 1.0, 1e-4
    Phi, Gam = zoh([[0, 1], [0, -B / M]], [[0], [1 / M]], h)
    x1, v1 = zoh_step(M, B, h, 0.3, -0.2, 2.0)
    np.testing.assert_allclose(Phi @ [0.3, -0.2] + Gam[:, 0] * 2.0, [x1, v1], rtol=1e-12)


def test_sample_hold_and_series():
    m = 3
    sh = TickSystem.sample_hold(1, m).series(TickSystem.gain([[2.0]], m))
    xi, out = np.zeros(sh.n), []
    for k, u in enumerate([1.0, 5.0, 6.0, 2.0, 7.0, 8.0]):
        p = k % m
        out.append((sh.C[p] @ xi + sh.D[p] @ [u])[0])
        xi = sh.A[p] @ xi + sh.B[p] @ [u]
    assert out == [2.0, 2.0, 2.0, 4.0, 4.0, 4.0]


# --- the lifted loop reproduces the reference loop exactly ---------------------------------------------------

@pytest.mark.parametrize("r, rate_ratio, h_ctrl", [
    (0.5, 2, None), (0.5, 2, 1e-4), (0.5, 2, 1e-3), (0.5, 2, 2.5e-3), (0.0, 2, None), (1.0, 2, None),
    (1.0, 3, 5e-4),  # ticks every 1/3 ms fall between plant steps
])
def test_lifted_model_reproduces_simulate_loop_in_time(r, rate_ratio, h_ctrl):
    c = controller(r, M_d=0.1, rate_ratio=rate_ratio)
    plant = MotorPlant()
    F_h = lambda t: np.sin(2 * np.pi * 7 * t) + (t > 0.02)
    v_ref = lambda t: 0.02 * np.sin(2 * np.pi * 3 * t)  # exercises x_ref and the feedforward
    res = simulate_loop(c, plant, F_h, 0.2, h_ctrl=h_ctrl, v_ref=v_ref)
    sys = impedance_loop(c, plant, h_ctrl=h_ctrl)
    y = sys.simulate(np.stack([res.F_h, v_ref(res.t), np.zeros_like(res.t)], axis=1))
    for j, sig in enumerate((res.x, res.v, res.F_m)):
        assert np.max(np.abs(y[:, j] - sig)) < 1e-10 * np.max(np.abs(sig))


@pytest.mark.parametrize("method", ["cfe", "crone", "gl"])
def test_lifted_model_reproduces_the_baseline_methods(method):
    # GL memory 1/(f_low T_in): f_low = 10 Hz keeps it at 100 taps so the lifted matrices stay small
    c, plant = FractionalImpedance(method=method, order=3, f_low=10.0), MotorPlant()
    res = simulate_loop(c, plant, lambda t: np.sin(2 * np.pi * 7 * t) + (t > 0.02), 0.1)
    y = impedance_loop(c, plant).simulate(np.column_stack([res.F_h, 0 * res.t, 0 * res.t]))
    assert np.max(np.abs(y[:, 1] - res.v)) < 1e-10 * np.max(np.abs(res.v))


def test_controller_model_tracks_v_ref_with_nominal_feedforward():
    # J_n = M, B_n = B: v follows H v_ref, so at 2 Hz it tracks within the filter's and delays' error.
    c, plant = controller(0.5), MotorPlant()
    H = impedance_loop(c, plant).harmonic_response([2.0])
    assert abs(H[0, 1, 1] - 1) < 0.02
    assert controller_ticks(c).nu == 2 and controller_ticks(c).ny == 2


# --- felt impedance: measured vs predicted --------------------------------------------------------------------

WINDOW, H_PLANT = 1.0, 1e-4
F_TEST = bin_frequencies(np.logspace(0, 2, 8), WINDOW, H_PLANT)  # 1 ... 100 Hz


@pytest.fixture(scope="module")
def measured():
    """Z measured from one multisine run per r (the last WINDOW seconds of 2 s)."""
    phases = np.random.default_rng(0).uniform(0, 2 * np.pi, F_TEST.size)
    F_h = lambda t: np.sum(np.sin(2 * np.pi * F_TEST * t + phases))
    out = {}
    for r in (0.0, 0.5, 1.0):
        c, plant = controller(r), MotorPlant()
        res = simulate_loop(c, plant, F_h, 1.0 + WINDOW, h_plant=H_PLANT)
        out[r] = (c, plant, measure_response(res.t, res.v, res.F_h, F_TEST, t_start=1.0))
    return out


@pytest.mark.parametrize("r", [0.0, 0.5, 1.0])
def test_measured_impedance_matches_discrete_prediction(measured, r):
    c, plant, Z_meas = measured[r]
    ratio = Z_meas / impedance_discrete(F_TEST, c, plant)
    assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 0.5
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 3.0
    # The model is exact: what is left is the transient of the slowest mode in the window.
    assert np.max(np.abs(ratio - 1)) < 1e-3


@pytest.mark.parametrize("r", [0.0, 0.5, 1.0])
def test_measured_impedance_matches_eq9_on_2_to_20_hz(measured, r):
    c, plant, Z_meas = measured[r]
    band = (F_TEST >= 2) & (F_TEST <= 20)
    Z9 = impedance_continuous(F_TEST[band], plant.M, plant.B, c.M_d, c.B_d, c.K_d, c.r)
    assert band.sum() >= 3
    assert np.max(np.abs(20 * np.log10(np.abs(Z_meas[band] / Z9)))) < 2.0
    f = np.logspace(np.log10(2), np.log10(20), 30)  # and densely, from the (checked) discrete prediction
    Z9 = impedance_continuous(f, plant.M, plant.B, c.M_d, c.B_d, c.K_d, c.r)
    assert np.max(np.abs(20 * np.log10(np.abs(impedance_discrete(f, c, plant) / Z9)))) < 2.0


def test_half_order_phase_lies_between_damper_and_spring(measured):
    i5 = np.argmin(np.abs(F_TEST - 5))
    ph = {r: np.degrees(np.angle(measured[r][2][i5])) for r in measured}
    assert ph[0.0] > ph[0.5] + 20 and ph[0.5] > ph[1.0] + 20
    c, plant, _ = measured[0.5]
    ideal = np.degrees(np.angle(impedance_continuous(F_TEST[i5], plant.M, plant.B, 0, c.B_d, c.K_d, 0.5)))
    assert abs(ph[0.5] - ideal) < 5.0


# --- stability and margins -----------------------------------------------------------------------------------

def test_default_design_margins():
    m = margins(FractionalImpedance(), MotorPlant())
    assert m.gain_margin_db > 8 and m.phase_margin_deg > 35 and m.modulus_margin > 0.5
    # harmonic (Bode) reading and exact eigenvalue gain margin agree for this loop
    assert abs(m.harmonic_gain_margin_db - m.gain_margin_db) < 0.5
    assert m.gain_margin_low_db == -np.inf  # stable down to zero gain (the plant alone is stable)


def _scaled(c, k):
    """The controller with its force scaled by k (every term of Eq. 9 is linear in the gains)."""
    p = c.parameters()
    for name in ("M_d", "B_d", "K_d", "J_n", "B_n"):
        p[name] *= k
    return FractionalImpedance(**p)


def test_exact_gain_margin_is_where_simulation_starts_to_diverge():
    c, plant = FractionalImpedance(), MotorPlant()
    k = 10 ** (margins(c, plant).gain_margin_db / 20)
    growth = []
    for factor in (0.97, 1.03):
        res = simulate_loop(_scaled(c, k * factor), plant, lambda t: float(t < 1e-3), 1.0)
        growth.append(np.max(np.abs(res.v[-1000:])) / np.max(np.abs(res.v[:1000])))
    assert growth[0] < 1e-2 < 1e2 < growth[1]


def test_stability_flags_an_unstable_design_and_the_drift_of_a_damper():
    plant = MotorPlant()
    bad = controller(0.0, B_d=600.0)  # damping loop crossover far beyond what the delays allow
    assert not velocity_stability(bad, plant).stable
    res = simulate_loop(bad, plant, lambda t: float(t < 1e-3), 0.2)
    assert np.max(np.abs(res.v[-200:])) > 1e3 * np.max(np.abs(res.v[:200]))
    good = controller(0.0)
    assert velocity_stability(good, plant).stable
    st = stability(good, plant)  # the position of a damper drifts: eigenvalue 1, seen in x
    assert not st.stable and abs(st.spectral_radius - 1) < 1e-9
    assert stability(controller(1.0), plant).stable  # a spring holds the position


def _same_spectrum(a, b, tol):
    b = list(b)
    for x in a:
        i = int(np.argmin(np.abs(np.array(b) - x)))
        assert abs(b[i] - x) < tol, (x, b[i])
        b.pop(i)
    assert not b


@pytest.mark.parametrize("r", [0.0, 0.5, 1.0])
def test_stability_leaves_out_exactly_the_reference_integrator(r):
    # No signal of the loop enters the Tustin integrator v_ref -> x_ref: the loop's eigenvalues are those of
    # the loop driven by x_ref (what stability() analyses) plus the integrator's 1.
    c, plant = controller(r), MotorPlant()
    full = impedance_loop(c, plant)
    lam, seen = full.modes()
    st = stability(c, plant)
    big = lambda z: z[np.abs(z) > 1e-3]  # nilpotent (zero) eigenvalues are computed only to ~sqrt(eps)
    _same_spectrum(big(lam), np.append(big(st.poles), 1.0), 1e-9)
    if r == 1.0:  # with a spring x follows x_ref: that 1 is seen in x, so it has to be left out by structure
        assert seen[np.argmin(np.abs(lam - 1))]


@pytest.mark.parametrize("h_ctrl", [None, 1e-3])
def test_observed_modes_do_not_depend_on_the_units_of_the_states(h_ctrl):
    # The same loops in other state coordinates (each state in its own unit, factors 1e-3 ... 1e3): the same
    # modes seen. A tolerance relative to the largest gain fails this (the reference integrator's 1, seen
    # only in x, is ~1e-9 of the 1e6 N/m gains of the acceleration filter's states); with h_ctrl = 1 ms the
    # published force is a state computed a period earlier, and a damper's position must stay unseen in v.
    rng = np.random.default_rng(4)
    plant = MotorPlant()
    for r in (0.0, 0.5, 1.0):
        for sys in (impedance_loop(controller(r), plant, h_ctrl=h_ctrl),
                    _velocity_loop(controller(r), plant, H_PLANT, h_ctrl)):
            lam, seen = sys.modes()
            d = 10.0 ** rng.uniform(-3, 3, sys.A.shape[1])
            D, Di = np.diag(d), np.diag(1 / d)
            lam2, seen2 = type(sys)(D @ sys.A @ Di, D @ sys.B, sys.C @ Di, sys.D, sys.h).modes()
            for z, s in zip(lam, seen):
                if abs(z) > 1e-3:  # nilpotent (zero) eigenvalues are computed only to ~sqrt(eps)
                    assert seen2[np.argmin(np.abs(lam2 - z))] == s, (r, z, s)
    assert velocity_stability(controller(0.0), plant, h_ctrl=h_ctrl).stable


@pytest.mark.parametrize("h_ctrl", [1e-4, 5e-4, 1e-3])
def test_return_ratio_is_the_continuous_loop_with_the_delays_of_the_sampled_loop(h_ctrl):
    # r = 1, broken at the plant input: L = (B_d s H(s) + K_d) e^(-s tau) / (s (M s + B)), the spring on
    # e_x and the damper on the filtered velocity s H e_x (H the Butterworth at the pre-warped cut-off),
    # with tau = T_in/2 + h_ctrl: x sampled every T_in and the force held T_in (T_in/2), published one
    # controller step late (h_ctrl). The plant step cancels: the injected d and the recorded F_m are both
    # held over plant steps. What is left is second order in w T_in (the hold's gain 1 - (w T_in)^2/24,
    # Tustin's warping), while a delay wrong by one plant step shows as w h_plant (>= 3e-4 here, at 0.5 Hz).
    c, plant = controller(1.0), MotorPlant()
    f = np.array([0.5, 1.0, 2.0, 5.0])
    s = 2j * np.pi * f
    T, h = c.T_in, H_PLANT
    w = 2 / T * np.tan(np.pi * c.f_d * T)
    Hs = w**2 / (s**2 + np.sqrt(2) * w * s + w**2)
    L = return_ratio(f, c, plant, h_ctrl=h_ctrl)
    L_cont = (c.B_d * s * Hs + c.K_d) * np.exp(-s * (T / 2 + h_ctrl)) / (s * (plant.M * s + plant.B))
    assert np.all(np.abs(L / L_cont - 1) < (2 * np.pi * f * T) ** 2 / 12)
    # and exactly, from the blocks: ZOH plant at h_plant, x sampled at the input ticks, the digital
    # C(z) = B_d (s H)(z) + K_d at T_in, published h_ctrl later and held T_in (the mean of T_in/h_plant
    # plant-step delays).
    num, den = derivative_filter(c.f_d, T)
    zi = np.exp(-s * T)
    C = c.B_d * np.polyval(num[1][::-1], zi) / np.polyval(den[::-1], zi) + c.K_d
    Phi, Gam = zoh([[0.0, 1.0], [0.0, -plant.B / plant.M]], [[0.0], [1 / plant.M]], h)
    x_per_d = np.array([np.linalg.solve(np.exp(sk * h) * np.eye(2) - Phi, Gam[:, 0])[0] for sk in s])
    hold = np.mean(np.exp(-s[:, None] * h * np.arange(round(T / h))), axis=1)
    np.testing.assert_allclose(L, C * x_per_d * np.exp(-s * h_ctrl) * hold, rtol=1e-9)


# --- measurement --------------------------------------------------------------------------------------------

def test_measure_response_recovers_a_known_filter():
    h = 1e-4
    t = np.arange(20000) * h
    f = bin_frequencies([3.0, 40.0], 1.0, h)
    u = np.sin(2 * np.pi * f[0] * t) + 0.5 * np.cos(2 * np.pi * f[1] * t + 1)
    b, a = [0.1], [1.0, -0.9]
    y = signal.lfilter(b, a, u)
    _, H = signal.freqz(b, a, worN=f, fs=1 / h)
    np.testing.assert_allclose(measure_response(t, u, y, f), H, rtol=1e-9)
    with pytest.raises(ValueError, match="holds no whole period"):
        measure_response(t, u, y, [0.1])


def test_jacobi_loop_rejects_steps_that_do_not_fit():
    c = controller(1.0)
    with pytest.raises(ValueError, match=r"h_ctrl = 0.00025 s is not an integer multiple of h_plant"):
        jacobi_loop([[0.0]], [[1.0]], controller_ticks(c), T_in=1e-3, h_plant=1e-4, h_ctrl=2.5e-4,
                    sense_x=[[1.0], [0.0]], act_y=[[1.0, 0.0]], out_x=[[1.0]], out_y=[[0.0, 0.0]])
