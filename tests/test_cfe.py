"""Tustin CFE: the paper's third-order example, and the convergents against an independent Padé route."""

from fractions import Fraction

import numpy as np
import pytest
from scipy.special import binom

from fracimp_fmu.fractional import differentiator, integrator, lowpass, published
from fracimp_fmu.fractional.cfe import cfe_coefficients, tustin_cfe


def test_paper_third_order_example_exactly():
    f = tustin_cfe(differentiator(0.5), 3, T=1e-3)
    np.testing.assert_allclose(f.num, published.CFE3_NUM, rtol=0, atol=1e-12)
    np.testing.assert_allclose(f.den, published.CFE3_DEN, rtol=0, atol=1e-12)
    assert f.scale == pytest.approx(np.sqrt(2000.0), rel=1e-15)
    assert round(f.scale, 2) == published.CFE3_GAIN
    assert f.rate_ratio == 1 and f.is_stable()


def _taylor_by_binomials(r, n):
    """Taylor coefficients of ((1-x)/(1+x))^r as the product of two binomial series (not the recurrence)."""
    j = np.arange(n)
    a = binom(r, j) * (-1.0) ** j  # (1 - x)^r
    b = binom(-r, j)  # (1 + x)^-r
    return np.convolve(a, b)[:n]


def _pade_exact(c, k):
    """[k/k] Padé of the series c (Fractions) by solving the Toeplitz system exactly."""
    # q_0 = 1; sum_j q_j c_(n-j) = 0 for n = k+1 .. 2k.
    rows = [[c[n - j] if n - j >= 0 else Fraction(0) for j in range(1, k + 1)] + [-c[n]]
            for n in range(k + 1, 2 * k + 1)]
    for i in range(k):  # Gauss-Jordan with exact arithmetic
        piv = next(p for p in range(i, k) if rows[p][i] != 0)
        rows[i], rows[piv] = rows[piv], rows[i]
        rows[i] = [v / rows[i][i] for v in rows[i]]
        for p in range(k):
            if p != i and rows[p][i] != 0:
                rows[p] = [a - rows[p][i] * b for a, b in zip(rows[p], rows[i])]
    q = [Fraction(1)] + [rows[i][k] for i in range(k)]
    p = [sum(q[j] * c[n - j] for j in range(n + 1)) for n in range(k + 1)]
    return p, q


def _taylor_exact(r, n):
    r = Fraction(r)
    c = [Fraction(1), -2 * r]
    for j in range(1, n - 1):  # (1 - x^2) g' = -2 r g
        c.append(((j - 1) * c[j - 1] - 2 * r * c[j]) / (j + 1))
    return c[:n]


@pytest.mark.parametrize("r", [0.5, 0.3, 0.9, -0.5, -0.25])
@pytest.mark.parametrize("k", [1, 2, 3, 6, 10])
def test_convergent_is_the_pade_approximant(r, k):
    num, den = cfe_coefficients(r, k)
    p, q = _pade_exact(_taylor_exact(r, 2 * k + 1), k)
    np.testing.assert_allclose(num, [float(v) for v in p], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(den, [float(v) for v in q], rtol=1e-9, atol=1e-12)
    # The convergent's own series agrees with g's through x^(2k) and not beyond.
    n = 2 * k + 2
    series = np.zeros(n)
    for i in range(n):  # long division num/den
        series[i] = (num[i] if i < num.size else 0.0) - sum(
            den[j] * series[i - j] for j in range(1, min(i, k) + 1))
    taylor = _taylor_by_binomials(r, n)
    np.testing.assert_allclose(series[: 2 * k + 1], taylor[: 2 * k + 1], rtol=1e-8, atol=1e-10)
    assert abs(series[2 * k + 1] - taylor[2 * k + 1]) > 1e-9


@pytest.mark.parametrize("k", [2, 5, 10])
def test_symmetry_and_integrator_is_the_inverse(k):
    num, den = cfe_coefficients(0.4, k)
    np.testing.assert_allclose(den, num * (-1.0) ** np.arange(k + 1), atol=1e-12)  # D(x) = N(-x)
    d = tustin_cfe(differentiator(0.4), k, T=1e-3)
    i = tustin_cfe(integrator(0.4), k, T=1e-3)
    f = np.logspace(0, np.log10(450), 30)
    np.testing.assert_allclose(d.response(f) * i.response(f), 1.0, rtol=1e-10)


def test_accuracy_improves_with_degree_and_matches_tustin_target():
    # The convergents approximate the Tustin-warped s^0.5, (2/T)^0.5 ((1-x)/(1+x))^0.5, not s^0.5:
    # check the Tustin function itself so the test is independent of warping. They converge fastest
    # at fs/4 (x = -j, where the series in x is most central) and slowly near the branch points
    # x = +-1 (DC and Nyquist).
    T = 1e-3
    f = np.logspace(np.log10(30), np.log10(470), 40)
    x = np.exp(-2j * np.pi * f * T)
    exact = np.sqrt(2 / T) * np.sqrt((1 - x) / (1 + x))
    errs = [np.max(np.abs(tustin_cfe(differentiator(0.5), k, T).response(f) / exact - 1)) for k in (3, 6, 10)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-3


@pytest.mark.parametrize("bad", [0, -1, 2.5, 31, "3", None])
def test_bad_degree(bad):
    with pytest.raises(ValueError, match="degree"):
        tustin_cfe(differentiator(0.5), bad)


@pytest.mark.parametrize("r", [0.0, 1.0, -1.0, 1.5, np.nan])
def test_bad_r(r):
    with pytest.raises(ValueError, match="r = "):
        cfe_coefficients(r, 3)


def test_bad_target_and_T():
    with pytest.raises(ValueError, match="r = "):
        tustin_cfe(differentiator(1.5), 3)
    with pytest.raises(ValueError, match="target"):
        tustin_cfe(lowpass(0.5, 0.1), 3)
    with pytest.raises(ValueError, match="T = "):
        tustin_cfe(differentiator(0.5), 3, T=0.0)
