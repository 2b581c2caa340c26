"""CRONE: the paper's Eq. 1-3 corners, the Oustaloup recursion, gain, Tustin discretisation."""

import numpy as np
import pytest

from fracimp_fmu.fractional import differentiator, evaluate, integrator
from fracimp_fmu.fractional.crone import crone, crone_discrete, oustaloup_corners, paper_corners


def test_paper_corners_fig4_by_hand():
    # r = 0.5, 10-500 Hz, N = 2: zeta eta = 50^(1/2), zeta = eta = 50^(1/4) (Eq. 3), so
    # w_0 = 50^(1/8) 10, w'_0 = 50^(3/8) 10, w_1 = 50^(5/8) 10, w'_1 = 50^(7/8) 10.
    c = paper_corners(0.5, (10.0, 500.0), 2)
    np.testing.assert_allclose(c.poles, 10 * 50.0 ** np.array([1 / 8, 5 / 8]), rtol=1e-13)
    np.testing.assert_allclose(c.zeros, 10 * 50.0 ** np.array([3 / 8, 7 / 8]), rtol=1e-13)
    np.testing.assert_allclose(c.poles, [16.30689, 115.30715], rtol=1e-6)
    np.testing.assert_allclose(c.zeros, [43.36244, 306.61878], rtol=1e-6)
    zeta, eta = c.zeta, c.eta
    assert zeta * eta == pytest.approx(50.0**0.5, rel=1e-13)  # Eq. 3
    assert (zeta * eta) ** 0.5 == pytest.approx(zeta, rel=1e-13)  # Eq. 3
    assert c.poles[0] == pytest.approx(eta**0.5 * 10.0, rel=1e-13)  # Eq. 2
    assert c.zeros[-1] == pytest.approx(eta**-0.5 * 500.0, rel=1e-13)  # Eq. 2
    np.testing.assert_allclose(c.poles[1:] / c.zeros[:-1], zeta, rtol=1e-13)
    np.testing.assert_allclose(c.zeros / c.poles, eta, rtol=1e-13)


@pytest.mark.parametrize("N", [1, 2, 3, 7])
@pytest.mark.parametrize("band", [(10.0, 500.0), (1.0, 50.0)])
def test_paper_form_equals_oustaloup_at_half(N, band):
    p, o = paper_corners(0.5, band, N), oustaloup_corners(0.5, band, N)
    np.testing.assert_allclose(p.poles, o.poles, rtol=1e-12)
    np.testing.assert_allclose(p.zeros, o.zeros, rtol=1e-12)


def test_paper_form_refuses_other_orders():
    with pytest.raises(ValueError, match="r = 0.3.*only for r = 0.5"):
        paper_corners(0.3, (10.0, 500.0), 2)
    with pytest.raises(ValueError, match="only for r = 0.5"):
        crone(integrator(0.7), (10.0, 500.0), 3, method="paper")


@pytest.mark.parametrize("r", [0.2, 0.5, 0.8])
def test_oustaloup_recursion_structure(r):
    # Vinagre et al. 2000: eta = w'/w = (w_h/w_b)^(r/N), zeta = (w_h/w_b)^((1-r)/N), end cells at
    # half a zeta from the band edges (log scale).
    band, N = (2.0, 2000.0), 5
    c = oustaloup_corners(r, band, N)
    alpha = 1000.0 ** (1 / N)
    np.testing.assert_allclose(c.zeros / c.poles, alpha**r, rtol=1e-12)
    np.testing.assert_allclose(c.poles[1:] / c.zeros[:-1], alpha ** (1 - r), rtol=1e-12)
    assert c.poles[0] == pytest.approx(band[0] * alpha ** ((1 - r) / 2), rel=1e-12)
    assert c.zeros[-1] == pytest.approx(band[1] / alpha ** ((1 - r) / 2), rel=1e-12)


@pytest.mark.parametrize("r", [0.3, 0.5, 0.75])
def test_more_cells_approach_the_ideal_inside_the_band(r):
    # Evaluated three decades inside the band edges, where the band limit itself costs < 0.05 deg.
    e = [evaluate(crone(integrator(r), (0.01, 1e4), N).response, integrator(r), (10.0, 100.0)) for N in (6, 18)]
    assert e[1].max_gain_db < 0.01 * e[0].max_gain_db and e[1].max_phase_deg < 0.5 * e[0].max_phase_deg
    assert e[1].max_gain_db < 0.01 and e[1].max_phase_deg < 0.5
    assert crone(integrator(r), (0.01, 1e4), 18).is_stable()


def test_gain_is_the_classical_oustaloup_gain():
    # Matching the ideal at the geometric centre gives K = w_h^-r on prod (s + w')/(s + w) and
    # w_b^-r on the paper's prod (s/w' + 1)/(s/w + 1) (log-symmetry of the cells).
    for r, N in [(0.5, 2), (0.3, 4), (0.8, 3)]:
        g = crone(integrator(r), (10.0, 500.0), N)
        assert g.gain == pytest.approx((2 * np.pi * 500.0) ** -r, rel=1e-12)
        assert g.gain * np.prod(g.zeros / g.poles) == pytest.approx((2 * np.pi * 10.0) ** -r, rel=1e-12)


def test_differentiator_is_the_inverse():
    f = np.logspace(0, 3, 25)
    i = crone(integrator(0.4), (10.0, 500.0), 3)
    d = crone(differentiator(0.4), (10.0, 500.0), 3)
    np.testing.assert_allclose(i.response(f) * d.response(f), 1.0, rtol=1e-12)


def test_tustin_discretisation_frequency_warping():
    # Tustin with prewarping maps the analog frequency c tan(w T/2) to w, c = w_p/tan(w_p T/2).
    T, f_p = 1e-3, np.sqrt(10.0 * 500.0)
    g = crone(integrator(0.5), (10.0, 500.0), 2)
    d = g.discretise(T, f_p)
    assert d.rate_ratio == 1 and d.T == T and d.is_stable()
    f = np.array([1.0, 10.0, f_p, 100.0, 300.0, 490.0])
    w, w_p = 2 * np.pi * f, 2 * np.pi * f_p
    w_analog = w_p / np.tan(w_p * T / 2) * np.tan(w * T / 2)
    np.testing.assert_allclose(d.response(f), g.response(w_analog / (2 * np.pi)), rtol=1e-10)
    assert d.response(f_p) == pytest.approx(g.response(f_p), rel=1e-12)


def test_step_responses_continuous_and_discrete_agree():
    T = 1e-4
    g = crone(integrator(0.5), (10.0, 500.0), 2)
    d = g.discretise(T, np.sqrt(5000.0))
    t = np.arange(2000) * T
    y_c = g.simulate(t, np.ones_like(t))
    y_d = d.simulate(np.ones_like(t))
    dc = g.gain * np.prod(g.zeros / g.poles)
    assert y_c[-1] == pytest.approx(dc, rel=0.05)
    np.testing.assert_allclose(y_d[200:], y_c[200:], rtol=0.01)


@pytest.mark.parametrize("kwargs, match", [
    ({"N": 0}, "N = "), ({"N": 2.5}, "N = "), ({"band": (500.0, 10.0)}, "band"),
    ({"method": "foo"}, "method"), ({"target": integrator(1.5)}, "r = "),
])
def test_bad_arguments(kwargs, match):
    args = {"target": integrator(0.5), "band": (10.0, 500.0), "N": 2} | kwargs
    with pytest.raises(ValueError, match=match):
        crone(**args)


def test_bad_prewarp():
    with pytest.raises(ValueError, match="prewarp_hz"):
        crone(integrator(0.5), (10.0, 500.0), 2).discretise(1e-3, 600.0)


def test_crone_discrete_is_prewarped_at_the_band_centre():
    d = crone_discrete(integrator(0.5), (10.0, 500.0), 2, T=1e-3)
    g = crone(integrator(0.5), (10.0, 500.0), 2)
    f_c = np.sqrt(5000.0)
    assert d.response(f_c) == pytest.approx(g.response(f_c), rel=1e-12)
    assert abs(d.response(2 * f_c) - g.response(2 * f_c)) > 1e-6 * abs(g.response(2 * f_c))
    # Real at Nyquist: the single-rate phase error there is 90 r = 45 deg.
    assert abs(np.angle(d.response(500.0))) < 1e-9
