"""Analysis of the DOB power-assist loop (Eq. 10-16) against independent truths: the block equations
solved per frequency, polynomial roots, and the plain-Python closed loop (simulate_loop)."""

import json

import numpy as np
import pytest

from fracimp_fmu.analysis import dob, lifted, tradeoff
from fracimp_fmu.analysis.dob import DobLoop
from fracimp_fmu.control import DobPowerAssist, MotorPlant, simulate_loop

F = np.logspace(-1, 2.5, 40)
DESIGNS = [  # (controller parameters, true plant M, B)
    ({}, 0.5, 1.0),
    (dict(q=1.5, tau_q=0.007, M_m=0.05, B_m=0.3), 0.7, 0.6),
    (dict(q=2.5, A=40.0, K_m=3.0, r_m=0.5, M_n=0.4, B_n=2.0), 0.5, 1.0),
    (dict(q=1.0, K_m=8.0, r_m=1.0, M_m=0.2, B_m=0.0), 0.35, 1.5),
]


def _blocks(loop, f):
    s = 2j * np.pi * f
    c = loop.controller
    Q = (c["tau_q"] * s + 1) ** -c["q"]
    P_M = 1 / (c["M_m"] * s + c["B_m"] + c["K_m"] * (s ** -c["r_m"] if c["r_m"] else 1.0))
    return Q, P_M, 1 / (c["M_n"] * s + c["B_n"]), 1 / (loop.M * s + loop.B), c["A"]


def _solve_fig9(loop, f, open_loop=False):
    """Fig. 9 as linear equations in (v, F_m, f_hat, v_ref), solved per frequency (no formula typed in).

    Closed: input F_h = 1, returns v. Open (broken at the plant input, u = 1 there, F_m not fed back):
    returns the loop gain -F_m / u.
    """
    out = []
    for fi in np.atleast_1d(f):
        Q, P_M, P_n, P, A = _blocks(loop, fi)
        fb = 0.0 if open_loop else 1.0
        M = np.array([
            [1.0, -P * fb, 0, 0],  # v = P (F_m + F_h)   (open: v = P u)
            [-Q / P_n, Q, 1.0, 0],  # f_hat = Q (P_n^-1 v - F_m)
            [0, 0, -P_M, 1.0],  # v_ref = P_M f_hat
            [A, 1.0, 0, -A],  # F_m = A (v_ref - v)
        ], complex)
        x = np.linalg.solve(M, [P, 0, 0, 0])
        out.append(-x[1] if open_loop else x[0])
    return np.array(out)


@pytest.mark.parametrize("params, M, B", DESIGNS)
def test_eq11_and_eq12_follow_from_the_block_structure(params, M, B):
    loop = DobLoop(M=M, B=B, **params)
    np.testing.assert_allclose(loop.admittance(F), _solve_fig9(loop, F), rtol=1e-10)  # Eq. 12 as printed
    np.testing.assert_allclose(loop.open_loop(F), _solve_fig9(loop, F, open_loop=True), rtol=1e-10)  # Eq. 11
    np.testing.assert_allclose(loop.admittance(F), loop.plant_admittance(F) / (1 + loop.open_loop(F)), rtol=1e-10)


@pytest.mark.parametrize("params, M, B", DESIGNS)
def test_eq14_and_eq15_are_the_high_gain_limits(params, M, B):
    loop = DobLoop(M=M, B=B, **{**params, "A": 1e12})
    np.testing.assert_allclose(loop.admittance_high_gain(F), _solve_fig9(loop, F), rtol=1e-6)
    np.testing.assert_allclose(loop.open_loop_high_gain(F), _solve_fig9(loop, F, open_loop=True), rtol=1e-6)


def test_text_limits_below_and_above_the_q_corner():
    """§IV text: Q ~ 1 gives P_M P / (P + P_M (1 - P_n^-1 P)) (A >> 1); Q ~ 0 gives P / (1 + A P)."""
    hi = DobLoop(M=0.6, A=1e9, tau_q=1e-8)  # Q = 1 up to far above the band
    Q, P_M, P_n, P, A = _blocks(hi, F)
    np.testing.assert_allclose(hi.admittance(F), P_M * P / (P + P_M * (1 - P / P_n)), rtol=1e-4)
    lo = DobLoop(M=0.6, tau_q=100.0, q=2.0)  # Q ~ 0 above 0.1 Hz
    Q, P_M, P_n, P, A = _blocks(lo, F[F > 1])
    np.testing.assert_allclose(lo.admittance(F[F > 1]), P / (1 + A * P), rtol=1e-3)


def _poly_loop(loop):
    """chi(s) of an integer-order design as numpy polynomials (independent of DobLoop.characteristic)."""
    c, k = loop.controller, loop.loop_gain
    D_o = np.poly1d([1.0])
    for _ in range(int(c["q"])):
        D_o *= np.poly1d([c["tau_q"], 1.0])
    if c["K_m"] and c["r_m"] == 1.0:  # multiply through by s
        s = np.poly1d([1.0, 0.0])
        D_M = np.poly1d([c["M_m"], c["B_m"], c["K_m"]])
        D, D_n = np.poly1d([loop.M, loop.B]), np.poly1d([c["M_n"], c["B_n"]])
        return D * (D_o * D_M + c["A"] * s) + k * c["A"] * (D_o * D_M - D_n * s)
    D_M = np.poly1d([c["M_m"], c["B_m"] + c["K_m"]])
    D, D_n = np.poly1d([loop.M, loop.B]), np.poly1d([c["M_n"], c["B_n"]])
    return D * (D_o * D_M + c["A"]) + k * c["A"] * (D_o * D_M - D_n)


@pytest.mark.parametrize("q", [1.0, 2.0, 3.0])
@pytest.mark.parametrize("model", [dict(), dict(K_m=4.0, r_m=1.0), dict(K_m=0.5, r_m=0.0)])
def test_argument_principle_counts_the_polynomial_roots(q, model):
    for mass in (0.2, 0.38, 0.45, 0.5, 1.5, 4.0):
        for k in (1.0, 1.5):
            loop = DobLoop(M=mass, q=q, tau_q=0.008, loop_gain=k, **model)
            expected = int(np.sum(_poly_loop(loop).r.real > 0))
            assert loop.rhp_poles() == expected, (mass, k)


def _root_boundary(loop, sign, mass=1.0, viscosity=0.0):
    """Boundary of the mass/viscosity error by bisection on the largest real part of np.roots."""
    def unstable(d):
        l = loop.with_model_error(1 + d * mass, 1 + d * viscosity)
        return np.max(_poly_loop(l).r.real) > 0
    a, b = 0.0, sign * 0.999 if sign < 0 else 50.0
    if not unstable(b):
        return sign * np.inf
    for _ in range(60):
        mid = 0.5 * (a + b)
        a, b = (mid, b) if not unstable(mid) else (a, mid)
    return 0.5 * (a + b)


@pytest.mark.parametrize("params", [dict(), dict(q=2.0, tau_q=0.0064), dict(q=3.0, tau_q=0.005, M_m=0.05),
                                    dict(K_m=4.0, r_m=1.0, M_m=0.2, B_m=0.5)])
@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.0, 1.0), (1.0, 1.0)])
def test_exact_boundary_matches_the_root_locus(params, direction):
    loop = DobLoop(**params)
    got = dob.stability_boundary(loop, *direction)
    for sign, value in zip((-1, 1), got):
        want = _root_boundary(loop, sign, *direction)
        if np.isfinite(want):
            assert value == pytest.approx(want, rel=1e-5, abs=1e-6), (sign, got, want)
        else:
            assert value == sign * np.inf


@pytest.mark.parametrize("params", [dict(), dict(q=1.5, tau_q=0.0076), dict(q=2.5, M_m=0.05, B_m=0.1),
                                    dict(K_m=2.0, r_m=0.5), dict(A=30.0, M_m=0.25, B_m=0.5)])
def test_small_gain_bound_is_never_larger_than_the_exact_boundary(params):
    loop = DobLoop(**params)
    for direction in ((1.0, 0.0), (0.0, 1.0), (1.0, 1.0)):
        sg = loop.small_gain(*direction)
        lo, hi = dob.stability_boundary(loop, *direction)
        assert 0 < sg <= min(-lo, hi) * (1 + 1e-6), (direction, sg, lo, hi)  # equal when the worst case is DC
    # whole plant scaled: Eq. 10 with Delta = D_n is 1 / ||S_n||_inf, the modulus margin
    assert loop.small_gain(1.0, 1.0) == pytest.approx(loop.margins().modulus_margin, rel=1e-4)


def test_default_design_margins():
    """The numbers the core's docstring quotes (continuous analysis)."""
    loop = DobLoop()
    lo, hi = dob.stability_boundary(loop, 1.0, 0.0)
    assert lo == pytest.approx(-0.2065, abs=5e-4) and hi == np.inf
    assert loop.small_gain(1.0, 0.0) == pytest.approx(-lo, rel=2e-3)  # Eq. 10 is tight on the light side
    m = loop.margins()
    k_lo, _ = dob.stability_boundary(loop, 1.0, 1.0)
    # the exact gain margin scales the felt motor force, i.e. the whole plant D -> D/k
    assert m.gain_margin_db == pytest.approx(20 * np.log10(1 / (1 + k_lo)), abs=0.02)
    assert m.modulus_margin == pytest.approx(0.2016, abs=1e-3)


CORES = {
    "default": {},
    "fractional_q": dict(q=1.5, tau_q=0.0076, order=1),
    "fractional_K": dict(K_m=2.0, r_m=0.5),
    "spring": dict(K_m=5.0, r_m=1.0, q=2.0, tau_q=0.0064),
}


@pytest.mark.parametrize("case", list(CORES))
@pytest.mark.parametrize("h_ctrl", [None, 1e-3])
def test_lifted_model_reproduces_the_simulated_loop(case, h_ctrl):
    """tick_system rebuilds the controller from block coefficients: a second implementation of the core."""
    core, plant = DobPowerAssist(**CORES[case]), MotorPlant(M=0.45, B=1.2)
    F_h = lambda t: np.sin(2 * np.pi * 3.0 * t) + 0.5 * np.sin(2 * np.pi * 37.0 * t)
    res = simulate_loop(core, plant, F_h, 0.6, h_ctrl=h_ctrl)
    sys = dob.discrete_loop(core, plant, h_ctrl=h_ctrl)
    y = sys.simulate(np.column_stack([res.F_h, np.zeros_like(res.F_h)]))
    for j, sig in enumerate((res.v, res.F_m, res.outputs["F_h_est"])):
        assert np.max(np.abs(y[:, j] - sig)) < 1e-9 * max(1.0, np.max(np.abs(sig))), j


def _measure(core, plant, f, settle=3.0):
    """Sine F_h at f, simulate_loop, DFT of v over the whole periods of the last second."""
    res = simulate_loop(core, plant, lambda t: np.sin(2 * np.pi * f * t), settle + 1.0)
    return lifted.measure_response(res.t, res.F_h, res.v, [f], t_start=settle)[0]


F_SIM = (1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)


@pytest.fixture(scope="module")
def measured():
    core, plant = DobPowerAssist(), MotorPlant()
    return core, plant, np.array([_measure(core, plant, f) for f in F_SIM])


def test_simulated_admittance_matches_the_discrete_prediction(measured):
    core, plant, H = measured
    pred = dob.discrete_admittance(core, plant, F_SIM)
    gain = 20 * np.log10(np.abs(H / pred))
    phase = np.degrees(np.angle(H / pred))
    assert np.max(np.abs(gain)) < 0.5 and np.max(np.abs(phase)) < 3.0, (gain, phase)


def test_simulated_admittance_matches_eq12_in_the_assist_band(measured):
    """2-20 Hz: within 2 dB of the continuous Eq. 12 (measured: <= 0.5 dB, at 20 Hz, and < 8 deg: the
    sampling and the Jacobi transfer delay the velocity loop by about 2 ms, which Eq. 12 ignores)."""
    core, plant, H = measured
    sel = [i for i, f in enumerate(F_SIM) if 2.0 <= f <= 20.0]
    Hc = DobLoop.from_core(core, plant).admittance(np.array(F_SIM)[sel])
    gain = 20 * np.log10(np.abs(H[sel] / Hc))
    assert np.max(np.abs(gain)) < 2.0, gain
    assert np.max(np.abs(np.degrees(np.angle(H[sel] / Hc)))) < 10.0


@pytest.mark.parametrize("params", [dict(), dict(q=2.0, tau_q=0.0064), dict(q=1.5, tau_q=0.0076, order=1)])
def test_discretisation_keeps_the_loop_on_eq12(params):
    """Design claim: the tick-mean DOB output and the force delayed by T_in + T_fast keep the co-simulated
    loop within 0.25 dB of Eq. 12 up to 10 Hz (measured <= 0.21 dB) and 1 dB at 20 Hz (0.5-0.75 dB, the
    loop's own delay); a point-sampled DOB output is 1 dB off at 1 Hz, an undelayed force 2 dB at 20 Hz."""
    core, plant = DobPowerAssist(**params), MotorPlant()
    f = np.array([0.5, 1.0, 2.0, 5.0, 10.0, 20.0])
    ratio = dob.discrete_admittance(core, plant, f) / DobLoop.from_core(core, plant).admittance(f)
    gain = np.abs(20 * np.log10(np.abs(ratio)))
    assert np.max(gain[:-1]) < 0.25 and gain[-1] < 1.0, gain
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 16.0


def _diverges(core, mass):
    """Judge stability from the trace: a 20 ms push, then does |v| grow between 1.5-2 s and 2.5-3 s?"""
    res = simulate_loop(core, MotorPlant(M=mass * core.M_n), lambda t: 1.0 if t < 0.02 else 0.0, 3.0)
    early = np.max(np.abs(res.v[(res.t >= 1.5) & (res.t < 2.0)]))
    late = np.max(np.abs(res.v[res.t >= 2.5]))
    return late > early


def _simulated_boundary(core, stable, unstable, steps=5):
    assert not _diverges(core, stable) and _diverges(core, unstable)
    for _ in range(steps):
        mid = 0.5 * (stable + unstable)
        stable, unstable = (stable, mid) if _diverges(core, mid) else (mid, unstable)
    return 0.5 * (stable + unstable)


def test_mass_sweep_finds_the_predicted_light_boundary():
    """Default design: a lighter true plant destabilises at M/M_n = 0.794 (discrete and continuous)."""
    core = DobPowerAssist()
    predicted = 1 + dob.discrete_boundary(core)[0]
    simulated = _simulated_boundary(core, stable=0.90, unstable=0.70)
    assert simulated == pytest.approx(predicted, rel=0.05)
    assert predicted == pytest.approx(1 + dob.stability_boundary(DobLoop.from_core(core))[0], rel=0.01)


def test_mass_sweep_finds_the_predicted_heavy_boundary():
    """q = 2: a heavier plant destabilises at M/M_n = 1.95 in the co-simulated loop (the continuous
    analysis says 2.93: the loop's delays matter here, only the lifted model predicts it)."""
    core = DobPowerAssist(q=2.0, tau_q=0.0064)
    predicted = 1 + dob.discrete_boundary(core, hi=4.0)[1]
    simulated = _simulated_boundary(core, stable=1.5, unstable=2.5)
    assert simulated == pytest.approx(predicted, rel=0.05)


def test_tradeoff_more_assistance_less_robustness(tmp_path):
    png, js = tradeoff.write_tradeoff(tmp_path, progress=False, assist=(2.0, 5.0, 10.0), q_values=(1.0, 2.0),
                                      q_discrete=(1.0,))
    assert png.stat().st_size > 10_000
    res = json.loads(js.read_text())
    q1, q2 = res["rows"]
    light = 1 - np.array(q1["mass_min"])
    assert np.all(np.diff(light) < 0)  # more assistance: a smaller lighter-plant error tolerated
    np.testing.assert_allclose(light, 1 / np.array(res["assist"]), rtol=0.05)  # ~ M_m / M_n
    np.testing.assert_allclose(q2["mass_min"], q1["mass_min"], rtol=0.01)  # q does not move that side
    assert all(v is None for v in q1["mass_max"])  # q = 1: any heavier plant (continuous)
    heavy = np.array(q2["mass_max"], dtype=float)
    assert np.all(np.isfinite(heavy)) and np.all(np.diff(heavy) < 0)  # q = 2 pays on the heavy side
    assert q2["noise_gain"][0] < q1["noise_gain"][0] / 3  # ... for less noise in the estimate
    assert np.all(np.array(q1["small_gain_mass"]) <= light * (1 + 1e-6))
    np.testing.assert_allclose(q1["mass_min_discrete"], q1["mass_min"], rtol=0.01)


# -- ripple at the input rate after a push (the 1 kHz buzz) ------------------------------------------------

T_PUSH = 0.1  # [s] a 1 N step of F_h, on an input tick, loop at rest before
RIPPLE_TOL = 1e-3  # [N per N of push] what counts as no ripple: 0.1 % of the push


@pytest.fixture(scope="module")
def push():
    """Default core and plant, 1 N push at 0.1 s: the tick ripple (dob.tick_ripple) of F_m and F_h_est."""
    core, plant = DobPowerAssist(), MotorPlant()
    res = simulate_loop(core, plant, lambda t: float(t >= T_PUSH), 1.0)
    every = round(core.fast_period / dob.H_PLANT)  # one sample per fast tick, as the plant feels it
    ripple = {name: dob.tick_ripple(sig[::every], core.rate_ratio)[:, 0]
              for name, sig in (("F_m", res.F_m), ("F_h_est", res.outputs["F_h_est"]))}
    return core, plant, ripple


def test_tick_ripple_sees_an_alternation_and_not_a_slope():
    F = np.array([0.0, 1.0, 1.2, 1.0, 1.2, 1.0, 1.2, 1.0])  # from F[1] on: +-0.1 about 1.1, period 2 ticks
    np.testing.assert_allclose(dob.tick_ripple(F, 2)[:, 0], [0.2, 0.2, 0.2])  # peak to peak
    ramp = 3.0 + 0.25 * np.arange(20)
    np.testing.assert_allclose(dob.tick_ripple(ramp, 2), 0.0, atol=1e-14)
    np.testing.assert_allclose(dob.tick_ripple(ramp, 4), 0.0, atol=1e-14)
    saw = np.tile([0.0, 1.0, 2.0], 5)  # a sawtooth at 1/T_in, rate_ratio 3: ticks 1, 2 off the line 0 -> 0
    np.testing.assert_allclose(dob.tick_ripple(np.r_[9.0, saw], 3), [[1.0, 2.0]] * 4)


def test_lifted_modes_predict_the_ripple_after_a_push(push):
    """The ripple of each input period after the push is ``sum_j beta_j lambda_j^k`` over the modes of the
    lifted loop (dob.ripple_modes): exactly what the simulation measures, for F_m and F_h_est."""
    core, plant, ripple = push
    k0 = round(T_PUSH / core.T_in)
    for name, r in ripple.items():
        rm = dob.ripple_modes(core, plant, name)
        assert np.all(r[:k0] == 0.0)
        np.testing.assert_allclose(r[k0:], rm["predict"](np.arange(r.size - k0))[:, 0], rtol=0, atol=1e-8)
        assert abs(rm["r_inf"][0]) < 1e-8  # a constant push: no ripple in steady state


def test_a_push_leaves_no_lasting_ripple_at_the_input_rate(push):
    """Regression (1 kHz buzz). The plant sees the velocity only every T_in; with the difference quotient
    held over the ticks, F_m = A (v_ref - v) compared a v_ref moving every tick with a staircase v, and the
    DOB's M_n s differentiated the staircase: F_m alternated by about A T_fast |dv/dt| (0.47 N 0.1 s after
    a 1 N push) and F_h_est by +-0.1 N. That ripple was the intra-period shape of the slow assist mode
    s = -B_m/M_m (tau = M_m/B_m = 0.5 s; beta = 0.57 N per N), so it lasted as long as the assisted
    motion settled (still 0.26 N at 0.5 s). With the velocity interpolated to a constant lag that mode
    carries 5.8e-4 N per N (the curvature the linear interpolation misses, O((T_in B_m/M_m)^2)); every
    mode with a larger share dies at least as fast as the Q-filter (tau <= tau_q), so the lifted bound
    ``sum_j |beta_j| |lambda_j|^k`` falls below 0.1 % of the push within 5 tau_q; measured: 0.065 % after
    40 ms, 3.7 % peak in the first tick (the push itself)."""
    core, plant, ripple = push
    k0 = round(T_PUSH / core.T_in)
    tau_assist = core.M_m / core.B_m
    for name, r in ripple.items():
        rm = dob.ripple_modes(core, plant, name)
        lam, tau, beta = rm["lam"], rm["tau"], np.abs(rm["beta"][:, 0])
        # the assist mode, where the continuous analysis puts it: s = -B_m/M_m (here also the plant's B/M)
        j = int(np.argmin(np.abs(lam - np.exp(-core.T_in / tau_assist))))
        assert np.log(lam[j]).real / core.T_in == pytest.approx(-1 / tau_assist, rel=1e-4)
        assert beta[j] < RIPPLE_TOL, (name, beta[j])  # was 0.57 (F_m) / 0.26 (F_h_est) N per N
        assert np.all(tau[beta >= RIPPLE_TOL] <= core.tau_q * 1.01), (name, tau[beta >= RIPPLE_TOL])
        k = np.arange(r.size - k0)
        bound = (np.abs(lam)[None, :] ** k[:, None]) @ beta
        quiet = round(5 * core.tau_q / core.T_in)  # 5 tau_q after the push
        assert np.all(bound[quiet:] < RIPPLE_TOL), (name, bound[quiet])
        # the simulation: within the bound, below 0.1 % of the push from 5 tau_q on
        assert np.all(np.abs(r[k0:]) <= bound + 1e-9)
        assert np.max(np.abs(r[k0 + quiet:])) < RIPPLE_TOL, (name, np.max(np.abs(r[k0 + quiet:])))
        # what is left is the assist mode's: it decays at the rate the lifted analysis gives it
        late = slice(k0 + 200, r.size - 1)  # fast modes gone (e^-20)
        rate = np.polyfit(np.arange(r.size)[late] * core.T_in, np.log(np.abs(r[late])), 1)[0]
        assert rate == pytest.approx(np.log(abs(lam[j])) / core.T_in, rel=1e-3), name


@pytest.mark.parametrize("case, rate_ratio", [(case, 2) for case in CORES] + [("default", 3), ("default", 4),
                                                                              ("spring", 4)])
def test_no_slow_mode_carries_a_ripple(case, rate_ratio):
    """Every design on its nominal plant: the modes slower than 3 tau_q carry less than 0.25 % of a push as
    ripple at 1/T_in (measured <= 0.13 %; with the held velocity 25-81 % in F_m). Fractional parts at other
    rate ratios are left out only because their fits take seconds."""
    core = DobPowerAssist(**{**CORES[case], "rate_ratio": rate_ratio})
    for name in ("F_m", "F_h_est"):
        rm = dob.ripple_modes(core, MotorPlant(), name, h_plant=core.fast_period / 5)
        beta = np.max(np.abs(rm["beta"]), axis=1)
        slow = rm["tau"] > 3 * core.tau_q
        assert np.all(beta[slow] < 2.5e-3), (name, rm["tau"][slow], beta[slow])
