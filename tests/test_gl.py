"""Grünwald–Letnikov: weights against binomials, step response against 2 sqrt(t/pi), response limit."""

import numpy as np
import pytest
from scipy.special import binom

from fracimp_fmu.fractional import differentiator, integrator, lowpass
from fracimp_fmu.fractional.gl import gl_weights, grunwald_letnikov


@pytest.mark.parametrize("r", [0.5, -0.5, 0.3, 1.3, -1.7])
def test_weights_are_signed_binomials(r):
    j = np.arange(61)
    np.testing.assert_allclose(gl_weights(r, 60), (-1.0) ** j * binom(r, j), rtol=1e-12, atol=1e-15)


def test_integer_orders():
    np.testing.assert_array_equal(gl_weights(1, 5), [1, -1, 0, 0, 0, 0])  # backward difference
    np.testing.assert_array_equal(gl_weights(-1, 5), np.ones(6))  # rectangle-rule sum


def test_step_response_of_half_integrator_converges_to_2_sqrt_t_over_pi():
    T, n = 1e-3, 1000
    t_end = (n - 1) * T
    exact = 2 * np.sqrt(t_end / np.pi)
    errs = []
    for L in (50, 200, n - 1):
        y = grunwald_letnikov(integrator(0.5), L, T).simulate(np.ones(n))
        errs.append(abs(y[-1] / exact - 1))
    assert errs[0] > errs[1] > errs[2]
    # Full memory: sum_j w_j = binom(n - 1/2, n - 1), so the error is O(1/n) (about 0.375/n).
    assert errs[2] < 1e-3
    assert errs[0] > 0.3  # truncated memory forgets most of the integral


def test_response_tends_to_the_backward_difference_operator():
    T = 1e-3
    f = np.array([1.0, 10.0, 100.0, 400.0])
    z1 = np.exp(-2j * np.pi * f * T)
    h = grunwald_letnikov(differentiator(0.5), 100_000, T).response(f)
    np.testing.assert_allclose(h, T**-0.5 * (1 - z1) ** 0.5, rtol=1e-4)  # tail ~ L^-0.5 / (w T L)


def test_scale_and_shape():
    g = grunwald_letnikov(integrator(0.5), 10, 1e-3)
    assert g.scale == pytest.approx(1e-3**0.5) and g.rate_ratio == 1 and g.num.size == 11
    assert g.is_stable()


@pytest.mark.parametrize("L", [0, -3, 2.5, "x"])
def test_bad_memory(L):
    with pytest.raises(ValueError, match="L = "):
        grunwald_letnikov(integrator(0.5), L)


def test_bad_target_r_T():
    with pytest.raises(ValueError, match="target"):
        grunwald_letnikov(lowpass(0.5, 0.1), 10)
    with pytest.raises(ValueError, match="r = "):
        gl_weights(0.0, 10)
    with pytest.raises(ValueError, match="T = "):
        grunwald_letnikov(integrator(0.5), 10, T=-1.0)
