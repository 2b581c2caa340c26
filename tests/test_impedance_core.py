"""FractionalImpedance core: filters against independent references, parameters, state, step responses.

The felt-impedance truths come from Eq. 9 itself: with a constant human force a spring (r = 1) settles at
``F / K_d``, a damper (r = 0) at the velocity ``F / (B + B_d + K_d)``, and the half-order element creeps
like ``F t^0.5 / (K_d Gamma(1.5))`` (the inverse Laplace transform of ``F / (s^2 Z(s))``).
"""

import inspect
import math

import numpy as np
import pytest
from scipy import signal

from fracimp_fmu.analysis import TickSystem, stability
from fracimp_fmu.control import MotorPlant, TickFilter, simulate_loop
from fracimp_fmu.control.impedance import FractionalImpedance, _as_multirate, derivative_filter
from fracimp_fmu.fractional import MultirateFilter, cache, evaluate, integrator, published

K0, F_X = 150.0, 20.0  # |K_d (j w)^-r| = K0 at F_X Hz for every r: equal strength, different order


def k_d(r):
    return K0 * (2 * np.pi * F_X) ** r


def controller(r, **kw):
    return FractionalImpedance(r=r, K_d=k_d(r), **kw)


def talbot(F, t, M=32):
    """Inverse Laplace transform by the fixed Talbot contour (Abate & Valko 2004), ~1e-8 accurate here."""
    k = np.arange(1, M)
    th = k * np.pi / M
    cot = 1 / np.tan(th)
    out = []
    for ti in np.atleast_1d(t):
        rr = 2 * M / (5 * ti)
        s = rr * th * (cot + 1j)
        sig = th + (th * cot - 1) * cot
        val = 0.5 * np.exp(rr * ti) * F(np.array([rr + 0j]))[0].real
        val += np.sum(np.real(np.exp(ti * s) * F(s) * (1 + 1j * sig)))
        out.append(rr / M * val)
    return np.array(out)


# --- filters --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("f_d", [20.0, 250.0, 450.0])
def test_derivative_filter_is_the_prewarped_tustin_butterworth(f_d):
    T = 1e-3
    num, den = derivative_filter(f_d, T)
    w = 2 / T * np.tan(np.pi * f_d * T)
    a = [1.0, np.sqrt(2) * w, w * w]
    for row, b in zip(num, ([w * w], [w * w, 0.0], [w * w, 0.0, 0.0])):
        bz, az = signal.bilinear(b, a, fs=1 / T)  # descending z = ascending z^-1 for equal degrees
        np.testing.assert_allclose(den, az / az[0], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(row, np.pad(bz / az[0], (3 - bz.size, 0)), rtol=1e-10, atol=1e-12 * abs(row).max())
    # -3 dB exactly at f_d, and s H is a derivative at low frequency
    _, h = signal.freqz(num[0], den, worN=[f_d, 1.0], fs=1 / T)
    assert abs(abs(h[0]) - 1 / np.sqrt(2)) < 1e-12
    f_lo = 1e-4 * f_d  # where |s H / s - 1| ~ sqrt(2) f / f_d is negligible
    _, hd = signal.freqz(num[1], den, worN=[f_lo], fs=1 / T)
    assert abs(hd[0] / (2j * np.pi * f_lo) - 1) < 1e-3


def test_tickfilter_matches_multirate_simulate_and_lifted_block():
    filt = published.FIG2["a"].filter
    u = np.random.default_rng(1).standard_normal(40)
    ref = filt.simulate(u)
    tf, st = TickFilter("f", filt), {}
    tf.init_state(st)
    ticks = np.array([tf.tick(st, k % 2 == 0, u[k // 2]) for k in range(2 * u.size)])
    np.testing.assert_allclose(ticks, ref, rtol=1e-12, atol=1e-15)
    blk = TickSystem.multirate(filt)  # independent realisation used by the analysis
    xi, out = np.zeros(blk.n), []
    for k in range(2 * u.size):
        p = k % 2
        out.append((blk.C[p] @ xi + blk.D[p] @ [u[k // 2]])[0])
        xi = blk.A[p] @ xi + blk.B[p] @ [u[k // 2]]
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("n", [0, 1, 3, 20], ids=["gain", "first-order", "third-order", "long-fallback"])
def test_tickfilter_of_any_order_matches_multirate_simulate(n):
    # Short filters run compiled straight-line code, long ones (> 32 coefficients) the sum form.
    rng = np.random.default_rng(3 + n)
    den = np.zeros(2 * n + 1)
    den[0] = 1.0
    den[1:3] = [-0.3, 0.05][: 2 * n]
    filt = MultirateFilter(rng.uniform(-1, 1, n + 1), den, rate_ratio=2, T=1e-3, scale=1.5)
    u = rng.standard_normal(60)
    tf, st = TickFilter("f", filt), {}
    tf.init_state(st)
    ticks = [tf.tick(st, k % 2 == 0, u[k // 2]) for k in range(2 * u.size)]
    np.testing.assert_allclose(ticks, filt.simulate(u), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("den", [[1.0, 0.0, 0.0, 0.0], [1.0, -0.5, 0.0, 0.0]], ids=["FIR", "trailing-zeros"])
def test_tickfilter_keeps_no_history_for_trailing_zeros_of_the_denominator(den):
    # A Grünwald-Letnikov FIR's denominator is 1 and L rate_ratio zeros: it needs no output history.
    filt = MultirateFilter([0.4, -0.3], den, rate_ratio=3, T=1e-3, scale=2.0)
    tf, st = TickFilter("f", filt), {}
    tf.init_state(st)
    assert len(st["f.y"]) == np.count_nonzero(den[1:]) and ("f_a" in tf.consts()) == (len(st["f.y"]) > 0)
    u = np.random.default_rng(4).standard_normal(30)
    ticks = [tf.tick(st, k % 3 == 0, u[k // 3]) for k in range(3 * u.size)]
    np.testing.assert_allclose(ticks, filt.simulate(u), rtol=1e-12, atol=1e-15)


def test_single_rate_filter_embeds_exactly_at_rate_ratio():
    single = MultirateFilter([0.3, -0.1, 0.05], [1.0, -0.9, 0.2], rate_ratio=1, T=1e-3, scale=2.0)
    emb = _as_multirate(single, 3)
    u = np.random.default_rng(2).standard_normal(30)
    np.testing.assert_allclose(emb.simulate(u), np.repeat(single.simulate(u), 3), rtol=1e-12, atol=1e-15)
    assert emb.is_stable() and emb.rate_ratio == 3


# --- parameters --------------------------------------------------------------------------------------------

def test_parameters_are_the_init_keywords_with_their_defaults():
    sig = inspect.signature(FractionalImpedance.__init__).parameters
    names = [p.name for p in FractionalImpedance.PARAMETERS]
    assert set(names) == set(sig) - {"self", "t0"}
    for p in FractionalImpedance.PARAMETERS:
        assert sig[p.name].default == p.default, p.name
    c = FractionalImpedance()
    assert c.parameters() == {p.name: p.default for p in FractionalImpedance.PARAMETERS}
    assert (c.J_n, c.B_n) == (MotorPlant().M, MotorPlant().B)  # defaults = the default plant


@pytest.mark.parametrize("kw, message", [
    ({"M_d": -0.1}, r"M_d = \-0\.1 kg is outside the allowed range \[0, 10000\] kg"),
    ({"B_d": -1}, r"B_d = \-1\.0 N\.s/m is outside the allowed range \[0, 1e\+06\] N\.s/m"),
    ({"K_d": float("nan")}, r"K_d = nan must be finite"),
    ({"K_d": -5}, r"K_d = \-5\.0 N\.s\^\(1\-r\)/m is outside the allowed range \[0, 1e\+08\] N\.s\^\(1\-r\)/m"),
    ({"r": 2.0}, r"r = 2.0 is outside the allowed range \[0, 2\)"),
    ({"r": -0.1}, r"r = -0.1 is outside the allowed range \[0, 2\)"),
    ({"r": "half"}, r"r = 'half' is not a number"),
    ({"J_n": -1}, r"J_n = \-1\.0 kg is outside the allowed range \[0, 10000\] kg"),
    ({"B_n": -1}, r"B_n = \-1\.0 N\.s/m is outside the allowed range \[0, 1e\+06\] N\.s/m"),
    ({"f_d": 500.0}, r"f_d = 500.0 is outside the allowed range \(0, 500\)"),
    ({"f_d": 0.0}, r"f_d = 0\.0 Hz is outside the allowed range \(0, 1e\+07\] Hz"),
    ({"f_low": 0.0}, r"f_low = 0\.0 Hz is outside the allowed range \[0\.001, 1e\+07\] Hz"),
    ({"f_low": 200.0, "f_high": 100.0}, r"f_low = 200.0 Hz, f_high = 100.0 Hz: .* 0 < f_lo < f_hi"),
    ({"f_high": 1500.0}, r"f_high = 1500.0 Hz: band upper edge 1500 Hz is above the fast Nyquist"),
    ({"order": 0}, r"order = 0 is outside the allowed range \[1, 20\]"),
    ({"order": 1.5}, r"order = 1\.5 must be an integer in \[1, 20\]"),
    ({"method": "pade"}, r"method = 'pade' must be one of multirate, cfe, crone, gl"),
    ({"T_in": 0.0}, r"T_in = 0\.0 s is outside the allowed range \[1e\-06, 1\] s"),
    ({"rate_ratio": 0}, r"rate_ratio = 0 is outside the allowed range \[1, 64\]"),
    ({"rate_ratio": 2.5}, r"rate_ratio = 2\.5 must be an integer in \[1, 64\]"),
    ({"rate_ratio": 1}, r"rate_ratio = 1 must be >= 2 for method = 'multirate' with r = 0.5"),
    ({"method": "cfe", "r": 1.5}, r"r = 1.5: method = 'cfe' needs 0 < r < 1"),
    ({"method": "crone", "r": 1.25}, r"r = 1.25: method = 'crone' needs 0 < r < 1"),
])
def test_every_invalid_parameter_is_refused_with_its_range(kw, message):
    with pytest.raises(ValueError, match=message):
        FractionalImpedance(**kw)


def test_unstable_coefficient_set_is_refused(monkeypatch):
    # The paper's Fig. 2(b) coefficients, as printed, have a fast pole at |p| = 1.0147.
    bad = published.FIG2["b"].filter
    monkeypatch.setattr(cache, "integrator_filter", lambda *a, **k: bad)
    with pytest.raises(ValueError, match=r"approximation of s\^-0.5 has a pole on or outside the unit circle"):
        FractionalImpedance()


def test_r_zero_and_one_need_no_filter_and_baselines_build():
    assert FractionalImpedance(r=0.0).filter is None and FractionalImpedance(r=1.0).filter is None
    for method in ("cfe", "crone", "gl"):
        c = FractionalImpedance(method=method, order=3)
        assert c.filter.is_stable() and c.filter.rate_ratio == c.rate_ratio


# --- state -------------------------------------------------------------------------------------------------

def _drive(c, k0, n):
    rng = np.random.default_rng(k0)
    out = []
    for k in range(k0, k0 + n):
        out.append(c.step(k * c.fast_period, c.fast_period, rng.standard_normal(2) * [1e-3, 1e-2]))
    return np.array(out)


@pytest.mark.parametrize("r", [0.0, 0.5, 1.0])
def test_state_round_trip_is_bit_exact(r):
    c = controller(r, M_d=0.1)
    _drive(c, 0, 37)  # odd: the saved state lies between input ticks
    saved = c.get_state()
    first = _drive(c, 37, 50)
    c.set_state(saved)
    again = _drive(c, 37, 50)
    assert np.array_equal(first, again)
    assert set(saved) >= {"k", "xref", "hold", "deriv.e", "deriv.ref"}
    assert ("I_r.u" in saved) == (r == 0.5)


def test_reset_equals_fresh_instance():
    c = controller(0.5, M_d=0.1)
    _drive(c, 0, 20)
    c.reset()
    assert np.array_equal(_drive(c, 0, 60), _drive(controller(0.5, M_d=0.1), 0, 60))


def test_start_is_bumpless_at_any_position():
    c = controller(1.0)
    ys = [c.step(k * 5e-4, 5e-4, [0.37, 0.0]) for k in range(10)]
    # x_ref anchored at the first sample, filters at rest there; only rounding of the s^2 H coefficients
    # (~1e6 at T = 1 ms) on the 0.37 m offset remains, ~1e-10 N instead of K_d x = 7000 N.
    assert np.max(np.abs(ys)) < 1e-9


def test_outputs_are_independent_of_the_communication_step():
    # Inputs held over 5 ms: then 0.5, 1 and 5 ms steps see the same input samples (DESIGN.md §5).
    u = np.repeat(np.random.default_rng(3).standard_normal((40, 2)) * [1e-3, 1e-2], 10, axis=0)  # per 0.5 ms
    at_5ms = {}
    for h in (5e-4, 1e-3, 5e-3):
        c, every = controller(0.5), round(h / 5e-4)
        y = [c.step(j * 5e-4, h, u[j]).copy() for j in range(0, u.shape[0], every)]
        at_5ms[h] = np.array(y)[10 // every - 1 :: 10 // every]  # after the tick at 4.5 ms, 9.5 ms, ...
    np.testing.assert_array_equal(at_5ms[5e-4], at_5ms[1e-3])
    np.testing.assert_array_equal(at_5ms[5e-4], at_5ms[5e-3])


# --- felt impedance in the time domain (Eq. 9) -------------------------------------------------------------

F_STEP = 1.0


def _step_run(r, stop):
    plant = MotorPlant()
    return simulate_loop(controller(r), plant, lambda t: F_STEP, stop), plant


def test_spring_static_deflection_is_force_over_stiffness():
    # Exact integrator: at DC F_m = -K_d x. The run lasts 26 time constants of the lifted loop's slowest
    # mode (the 32 Hz spring resonance, |lambda| = 0.9886 per 1 ms, tau = 87 ms with the output published
    # one controller step late), then 0.2 s: the transient is < e^-26 = 5e-12 of the step by then.
    st = stability(controller(1.0), MotorPlant())
    tau = -st.period / np.log(st.spectral_radius)
    assert 0.05 < tau < 0.2
    res, _ = _step_run(1.0, 26 * tau + 0.2)
    assert abs(res.x[-1] * k_d(1.0) / F_STEP - 1) < 1e-9
    assert np.ptp(res.x[-2000:]) < 1e-9 * res.x[-1]


def test_damper_velocity_is_force_over_total_damping():
    res, plant = _step_run(0.0, 0.3)
    c = controller(0.0)
    v_inf = F_STEP / (plant.B + c.B_d + c.K_d)
    # s H has unit DC gain on a ramp; the loop's slowest mode has tau ~ 2.7 ms, so 0.3 s is steady state.
    assert abs(res.v[-1] / v_inf - 1) < 1e-9
    assert abs(res.x[-1] - res.x[-1001] - v_inf * 0.1) < 1e-9 * v_inf * 0.1  # x grows linearly


def test_half_order_creeps_like_sqrt_t_between_spring_and_damper():
    res, plant = _step_run(0.5, 0.25)
    c = controller(0.5)
    t = np.array([0.02, 0.03, 0.05, 0.1, 0.15, 0.2])  # inside the fit band (1-100 Hz) seen from time
    x = np.interp(t, res.t, res.x)
    slope = np.polyfit(np.log(t), np.log(x), 1)[0]
    assert 0.4 < slope < 0.6  # spring -> 0, damper -> 1
    # Against the inverse Laplace transform of F / (s^2 Z(s)), Z from Eq. 9 with the ideal s^-0.5. The
    # filter's gain error on the band bounds the error of K_d s^-0.5, hence of the creep; 5 % more for the
    # loop's delays (they shape the first ~20 ms, where the response is set by tens of Hz).
    e_g = evaluate(lambda f: c.filter.response(f, hold_aware=True), integrator(0.5), (c.f_low, c.f_high))
    Z = lambda s: plant.M * s + plant.B + c.B_d + c.K_d * s**-0.5
    ideal = talbot(lambda s: F_STEP / (s**2 * Z(s)), t)
    np.testing.assert_allclose(x, ideal, rtol=10 ** (e_g.max_gain_db / 20) - 1 + 0.05)
    # and the pure power law F t^0.5 / (K_d Gamma(1.5)) once s^-0.5 dominates (t >> (B_t/K_d)^2)
    np.testing.assert_allclose(x, F_STEP * t**0.5 / (c.K_d * math.gamma(1.5)), rtol=0.15)


def test_core_states_stay_python_floats():
    """The ticks run on Python floats (numpy scalars cost several times more per operation): after steps
    with Python-float inputs every state entry holds only floats (ints for counters), and get_state gives
    float64/int64 arrays."""
    from fracimp_fmu.control.dob import DobPowerAssist

    for core in (FractionalImpedance(), DobPowerAssist(K_m=50.0, q=1.5), MotorPlant()):
        for k in range(8):
            if isinstance(core, MotorPlant):
                core.step(1e-4, 0.1 * k, 1.0)
            else:
                core.step(k * 5e-4, 5e-4, [0.001 * k, 0.01][: len(core.INPUTS)])
        for key, values in core.state.items():
            assert {type(v) for v in values} <= {float, int}, (type(core).__name__, key, values)
        assert {a.dtype.kind for a in core.get_state().values()} <= {"f", "i"}
