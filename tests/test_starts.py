"""Starts of a fit from a neighbouring solution (fracimp_fmu.fractional.starts): where each construction puts
the poles and zeros, checked against the construction's own algebra (continuous-time poles kept, the hold's
zeros, an exactly cancelled pole-zero pair)."""

import numpy as np
import pytest

from fracimp_fmu.fractional import fit, integrator, starts
from fracimp_fmu.fractional.fit import FitProblem

T = 1e-3


def _problem(n, m, **options):
    return FitProblem(integrator(0.8), (1.0, 100.0), order=n, rate_ratio=m, T=T, hold_aware=True,
                      max_out_of_band_db=3.0, **options)


def _theta(problem, b, poles):
    return np.concatenate([b, fit.reflection_from_poly(np.poly(np.asarray(poles) / (1 - problem.pole_margin)).real)])


def _has(got, want, tol):
    return all(np.min(np.abs(got - w)) < tol for w in want)


@pytest.mark.parametrize("m", [2, 3, 5, 8])
def test_moving_a_filter_to_another_rate_ratio_keeps_its_continuous_time_poles(m):
    p2, pm = _problem(2, 2), _problem(2, m)
    theta2 = np.array([-1.4, 0.45])  # a numerator; the poles below
    poles = np.array([0.99, 0.95 * np.exp(0.4j), 0.95 * np.exp(-0.4j), -0.7])
    moved = pm.filter(starts.map_rate(p2, _theta(p2, theta2, poles), m))
    s = np.log(poles[:3].astype(complex)) * 2 / T  # the continuous-time poles of the three not at -0.7
    want = np.concatenate([np.exp(s * T / m), [-0.7 ** (2 / m)], np.zeros(2 * (m - 2))])
    got = moved.poles()
    assert got.size == want.size
    for w in want:  # each wanted pole is there (the zeros at 0 of a multiple root: to its m-th root of 1e-16)
        assert np.min(np.abs(got - w)) < (1e-6 if w != 0 else 1e-15 ** (1 / (2 * (m - 2)))), (w, got)
    np.testing.assert_allclose(moved.num / moved.num[0], np.concatenate([[1.0], theta2]), rtol=1e-12)
    near_one = pm.filter(starts.map_rate(p2, _theta(p2, theta2, [0.9989, 0.5, 0.3, 0.1]), m))
    assert np.max(np.abs(near_one.poles())) <= 1 - p2.pole_margin  # 0.9989^(2/m) beyond the margin: put on it


@pytest.mark.parametrize("m", [3, 4, 5, 8])
def test_hold_cancelling_puts_poles_at_the_zeros_of_the_hold_and_keeps_the_slow_poles(m):
    """From an m = 2 filter of order 3 with two poles at the hold's zero (-1): at m, as many at each zero of
    the hold at m (``per_zero="as-m0"``) while the degree 3 m allows, the slow poles moved as by map_rate."""
    p2, pm = _problem(3, 2), _problem(3, m)
    rho = 1 - p2.pole_margin
    slow = np.array([0.999, 0.977, 0.888, 0.3])
    theta = starts.hold_cancelling(p2, _theta(p2, [-2.6, 2.3, -0.65], np.concatenate([slow, [-0.998, -0.997]])), m)
    got = pm.filter(theta).poles()
    assert got.size == 3 * m
    assert _has(got, np.minimum(slow ** (2 / m), rho * (1 - 1e-9)), 1e-6)
    zeros = np.exp(2j * np.pi * np.arange(1, m) / m)  # of (1 + x + ... + x^(m-1)) / m
    assert np.allclose(np.abs(np.polyval(np.ones(m), zeros)), 0, atol=1e-12)
    # per zero nearest the band first, two poles each at 0.999 of the margin circle while 3 m - 4 allows
    placed, budget = 0, 3 * m - 4
    for k in range(1, m // 2 + 1):
        group = 1 if 2 * k == m else 2
        if placed + 2 * group <= budget:
            near = np.abs(got - 0.999 * rho * zeros[k - 1]) < 1e-4
            assert near.sum() == 2, (k, got)  # a double root: found to about sqrt(eps)
            placed += 2 * group
    assert np.sum(np.abs(got) < 1e-3) == budget - placed  # the rest at 0
    one = pm.filter(starts.hold_cancelling(p2, theta_2 := _theta(p2, [-2.6, 2.3, -0.65],
                                                                  np.concatenate([slow, [-0.998, -0.997]])), m,
                                           per_zero=1, rest="fill"))
    assert np.sum(np.abs(one.poles()) < 1e-3) <= 1  # "fill": every pole but at most one near the hold's zeros
    assert len(starts.rate_starts(p2, theta_2, m)) >= 6


@pytest.mark.parametrize("m", [2, 3, 4])
def test_raising_the_order_with_a_cancelled_pair_keeps_the_filter(m):
    """Order 2 to 4: a zero 1 - c z^-1 and the m-th roots of c as poles, twice, cancel exactly (x^m = z^-1):
    for c inside the unit circle the same N/A on the whole fast-rate circle."""
    p, p4 = _problem(2, m), _problem(4, m)
    poles = np.array([0.99, 0.9, 0.5, -0.6] + [0.7 * np.exp(s * 1j * np.pi * k / m) for k in range(1, m - 1)
                                                for s in (1, -1)])  # 2 m poles in conjugate pairs
    theta = _theta(p, [-1.3, 0.4], poles)
    x = np.exp(-1j * np.linspace(0.01, np.pi, 300))  # one fast delay

    def raw(problem, t):  # N(x^m) / A(x), the filter before its closed-form gain
        num = np.concatenate([[1.0], t[: problem.n]])
        return np.polyval(num[::-1], x**m) / np.polyval(problem._denominator(t[None, problem.n :])[0][::-1], x)

    raised = starts.order_starts(p, theta, 4)
    assert len(raised) == len(starts.ORDER_ZEROS)
    for c, t in zip(starts.ORDER_ZEROS, raised):
        assert t.size == p4.dim and p4.filter(t).is_stable()
        if abs(c) < 1:
            np.testing.assert_allclose(raw(p4, t), raw(p, theta), rtol=1e-7)
        else:  # beyond the circle the poles stop on the margin: the zero 1.003 and poles at 0.999^(1/m) remain
            # (within it by Schur-Cohn: |k| < 1; np.roots splits the double root there by ~sqrt(eps cond))
            assert np.all(np.abs(t[p4.n:]) < 1.0)
            assert np.max(np.abs(p4.filter(t).poles())) <= (1 - p.pole_margin) * (1 + 1e-3)


@pytest.mark.parametrize("m0, k", [(8, 2), (8, 4), (3, 3)])
def test_a_filter_embedded_at_a_multiple_of_its_rate_ratio_is_the_same_filter(m0, k):
    """A(x^k) at rate ratio k m0 is the filter at m0 (x^k is its fast delay): the same fast-rate response at
    every frequency, each pole p replaced by the k roots of x^k = p. From 8 the new margin circle is the old
    one's image (rho^m kept, fit.default_pole_margin), so nothing is clipped; from 3 to 9 the roots beyond it
    are put on it."""
    p0, pm = _problem(2, m0), _problem(2, k * m0)
    rest = 0.6 * np.exp(1j * np.linspace(0.3, 2.8, m0 - 2))  # distinct: np.roots splits a multiple root
    poles = np.concatenate([[0.995, 0.9, 0.95 * np.exp(0.4j), 0.95 * np.exp(-0.4j)], rest, np.conj(rest)])
    theta0 = _theta(p0, [-1.4, 0.45], poles)
    f0, fm = p0.filter(theta0), pm.filter(starts.embed_rate(p0, theta0, pm))
    f = np.geomspace(0.5, 400.0, 60)
    shift = k * m0 == 9  # roots of 0.995 beyond the margin at 9: moved onto it, the response near it changes
    np.testing.assert_allclose(fm.response(f) / fm.num[0], f0.response(f) / f0.num[0], rtol=1e-3 if shift else 1e-8)
    want = np.concatenate([p ** (1 / k) * np.exp(2j * np.pi * np.arange(k) / k) for p in poles.astype(complex)])
    assert _has(fm.poles(), want[np.abs(want) < 1 - pm.pole_margin], 1e-5)
    assert fm.is_stable(pm.pole_margin * (1 - 1e-6))


def test_embedding_needs_a_multiple_of_the_rate_ratio_and_the_same_order():
    p4 = _problem(2, 4)
    theta = _theta(p4, [-1.4, 0.45], [0.9] * 8)
    for to in (_problem(2, 6), _problem(3, 8)):
        with pytest.raises(ValueError, match="multiple"):
            starts.embed_rate(p4, theta, to)


def test_denominators_from_many_roots_near_the_circle_keep_their_in_band_values():
    """34 roots as a fit at rate ratio 11 has them (four slow ones near 1, three at each zero of the hold, on
    radius 0.9993): the polynomial starts.py builds evaluates in the band as the product of its factors does
    (the independent truth), where np.poly's coefficients, built factor by factor, do not."""
    angles = 2 * np.pi * np.arange(1, 6) / 11
    upper = np.concatenate([0.9993 * np.exp(1j * (angles + d)) for d in (-0.02, 0.0, 0.02)])
    roots = np.concatenate([[0.9993, 0.9992, 0.9991, 0.9038], upper, np.conj(upper)])
    x = np.exp(-1j * 2 * np.pi * np.geomspace(1.0, 100.0, 50) * T / 11)
    exact = np.prod(1.0 - roots[:, None] * x[None, :], axis=0)
    ours = np.polyval(starts._monic_from_roots(roots)[::-1], x)
    assert np.max(np.abs(ours / exact - 1)) < 1e-6  # measured 1.5e-8
    assert np.max(np.abs(np.polyval(np.poly(roots).real[::-1], x) / exact - 1)) > 1e-4  # measured 8.6e-4
    assert starts._monic_from_roots(np.zeros(3, complex)).tolist() == [1.0, 0.0, 0.0, 0.0]


def test_moving_poles_with_their_hold_zeros_keeps_their_damping_and_offset():
    """From rate ratio 8 (order 2: two slow poles, two at each complex hold zero offset by +0.02 and -0.03 rad,
    a pair at -1) to 12: each pole |p| e^(i(2 pi k/8 + d)) becomes |p|^(8/12) e^(i(2 pi j/12 + d 8/12)) at the
    zeros j = 1..5 (sources k = 1, 1, 2, 3, 3: the nearest to 8 j/12), the pair at -1 stays there."""
    p8, p12 = _problem(2, 8), _problem(2, 12)
    r = 0.999 * (1 - p8.pole_margin)
    offsets = (0.02, -0.03)
    upper = [r * np.exp(1j * (2 * np.pi * k / 8 + d)) for k in (1, 2, 3) for d in offsets]
    upper.append(r * np.exp(1j * (np.pi - 0.01)))
    poles = np.concatenate([[0.99, 0.95], upper, np.conj(upper)])
    got = p12.filter(starts.by_hold_zero(p8, _theta(p8, [-1.4, 0.45], poles), p12)).poles()
    ratio = 8 / 12
    want = [0.99**ratio, 0.95**ratio]
    for j in range(1, 6):
        z = [r**ratio * np.exp(1j * (2 * np.pi * j / 12 + d * ratio)) for d in offsets]
        want += z + list(np.conj(z))
    want += [r**ratio * np.exp(1j * (np.pi - 0.01 * ratio)), r**ratio * np.exp(-1j * (np.pi - 0.01 * ratio))]
    assert got.size == len(want) == 24 and _has(got, np.array(want), 1e-6)
    with pytest.raises(ValueError, match="hold zero"):
        starts.by_hold_zero(_problem(2, 2), _theta(_problem(2, 2), [-1.4, 0.45], [0.9, 0.8, 0.7, 0.6]), p12)
