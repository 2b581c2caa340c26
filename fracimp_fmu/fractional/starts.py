"""Starting points for a multirate fit made from the solution of a neighbouring problem.

A fit at rate ratio ``m`` or order ``n`` that no mapped family serves starts from a solved problem at
another rate ratio (:func:`rate_starts`) or a lower order (:func:`order_starts`): its poles and zeros are
placed where the new problem's optimum has them, then a local polish (:mod:`.fastfit`) finishes. Each
start is a point ``theta`` of :class:`~.fit.FitProblem` (numerator ``b``, reflection coefficients ``k``).

What the full GSPO fits at m = 3 to 8 look like (hold-aware objective, 1/s^r, 3 dB out-of-band limit),
which the starts copy:

* the poles of the slow dynamics: real, near ``z = 1``; the same continuous-time poles at every ``m``
  (a fast-rate pole ``p`` at ``m0`` is ``p^(m0/m)`` at ``m``);
* poles close to the zeros of the hold ``(1 + x + ... + x^(m-1))/m`` (the ``m``-th roots of 1 but 1, on
  the margin circle), one or two at each: they cancel the hold's in-band lag, which the slow-rate
  numerator alone cannot (m = 5, n = 3: pairs at 1.06 and 1.98 times ``2 pi / m`` and a triple at ``pi``);
* the rest at 0, or more poles near the hold's zeros.
"""

import itertools

import numpy as np

__all__ = ["hold_cancelling", "map_rate", "order_starts", "rate_starts"]

# Variants of hold_cancelling tried by rate_starts: (poles per hold zero: as at m0 or one, radius in the
# margin circle, the rest at 0 or near the hold zeros too). Measured on the stored GSPO fits (J to GSPO's):
# m = 5, n = 3 best 0.99x (pole mapping: 35x); m = 8, n = 2 1.000x with the rest near the zeros, 2.6x at 0.
HOLD_VARIANTS = tuple(itertools.product(("as-m0", 1), (0.999, 0.99), ("zero", "fill")))
_FILL_RADIUS = 0.98
# The slow-rate zeros c added by order_starts, each with its cancelling poles. Measured (J to GSPO's, the
# FMUs' objective, m = 2, order 3 to 4, each start polished): r = 0.8, c = 1.003 2.9x, 0.99 3.6x, the others
# 17.5x (no better than order 3); r = 0.5, c = 0.5 1.17x, 0 1.17x, -0.5 1.23x, 0.99 8.5x.
ORDER_ZEROS = (1.003, 0.99, 0.9, 0.5, 0.0, -0.5)


def _poles(problem, theta):
    return np.roots(problem._denominator(np.asarray(theta, dtype=float)[None, problem.n :])[0])


def _theta(problem, b, poles):
    """``theta`` of ``problem`` with normalised numerator ``b`` and the fast-rate ``poles`` (each within the
    margin circle)."""
    a = np.poly(np.asarray(poles, dtype=complex) / (1.0 - problem.pole_margin)).real
    return np.concatenate([np.asarray(b, dtype=float), _reflection_near_the_circle(a)])


def map_rate(problem, theta, m, flip=False):
    """The point ``theta`` of ``problem`` (rate ratio ``m0``) moved to rate ratio ``m``: the same poles.

    A fast-rate pole ``p`` (a root of the denominator in ``z^(1/m0)``) is ``exp(s T / m0)`` of a
    continuous-time pole ``s``; at ``T / m`` the same ``s`` is ``p^(m0 / m)`` (principal branch). A real
    negative pole (a resonance at the fast Nyquist) stays one, ``-|p|^(m0 / m)``, or with ``flip`` becomes
    ``+|p|^(m0 / m)`` (measured, s^-0.8 on 1-100 Hz, polished at m: at m = 4 only kept, n = 2 1.00x GSPO's J,
    flipped 1.26x; at m = 6 only flipped, n = 2 1.00x, kept 2.0x); the other ``(m - m0) n`` poles sit at 0
    and the slow-rate numerator is kept. Poles moved beyond the margin circle (a pole near 1 moves
    towards 1) are put on it. Returns ``theta`` of the problem at ``m`` (its reflection coefficients).
    """
    n, m0 = problem.n, problem.m
    poles = _poles(problem, theta)
    negative = (np.abs(poles.imag) < 1e-12) & (poles.real < 0)
    moved = np.where(negative, (1.0 if flip else -1.0) * np.abs(poles) ** (m0 / m),
                     poles.astype(complex) ** (m0 / m))
    return _theta(problem, np.asarray(theta, dtype=float)[:n],
                  np.concatenate([_inside(problem, moved), np.zeros((m - m0) * n)]))


def _inside(problem, poles):
    """``poles`` with those beyond the margin circle put just inside it."""
    rho = 1.0 - problem.pole_margin
    radius = np.maximum(np.abs(poles) / rho, 1e-300)
    return np.where(radius > 1.0 - 1e-9, poles / radius * (1.0 - 1e-9), poles)


def _hold_zeros(m, radius):
    """The zeros of the hold at rate ratio ``m`` (``exp(2 pi i k / m)``, k = 1 .. m - 1) scaled to ``radius``,
    grouped as one conjugate pair per ``k < m/2`` and the real ``-radius`` for even ``m``, nearest the band
    first."""
    for k in range(1, m // 2 + 1):
        z = radius * np.exp(2j * np.pi * k / m)
        yield [z, np.conj(z)] if 2 * k != m else [-radius]


def hold_cancelling(problem, theta, m, *, per_zero="as-m0", radius=0.999, rest="zero"):
    """The point ``theta`` of ``problem`` (rate ratio ``m0``) moved to rate ratio ``m`` with poles at the hold's
    zeros (see the module docstring).

    The poles of ``theta`` near a zero of the hold at ``m0`` (within a quarter of the spacing ``2 pi / m0``
    in angle, radius above 0.5) are the cancelling ones; the others are moved to ``m`` as in :func:`map_rate`.
    At ``m`` each hold zero, nearest the band first, gets ``per_zero`` poles (``"as-m0"``: as many as each
    zero had at ``m0``, at least one) at ``radius`` times the margin circle, while the degree ``m n`` allows;
    then ``rest="fill"`` adds one more round per zero at 0.98 of the circle, ``"zero"`` puts the rest at 0.
    """
    n, m0 = problem.n, problem.m
    rho = 1.0 - problem.pole_margin
    poles = _poles(problem, theta)
    spacing = 2 * np.pi / m0
    off = np.abs(np.angle(poles)) / spacing
    cancelling = (np.abs(off - np.round(off)) < 0.25) & (np.round(off) >= 1) & (np.abs(poles) > 0.5)
    core = _inside(problem, poles[~cancelling].astype(complex) ** (m0 / m))
    count = max(1, round(int(np.sum(cancelling)) / max(1, m0 - 1))) if per_zero == "as-m0" else int(per_zero)
    budget = m * n - core.size
    placed = []
    for group in _hold_zeros(m, radius * rho):
        if len(placed) + len(group) * count <= budget:
            placed += group * count
    while rest == "fill":
        before = len(placed)
        for group in _hold_zeros(m, _FILL_RADIUS * rho):
            if len(placed) + len(group) <= budget:
                placed += group
        if len(placed) == before:
            break
    poles_m = np.concatenate([core, np.asarray(placed, dtype=complex), np.zeros(budget - len(placed))])
    return _theta(problem, np.asarray(theta, dtype=float)[:n], poles_m)


def rate_starts(problem, theta, m):
    """Starts at rate ratio ``m`` from the point ``theta`` of ``problem`` (another rate ratio): the poles
    moved (:func:`map_rate`, real negative poles kept and flipped) and every :data:`HOLD_VARIANTS` of
    :func:`hold_cancelling`. Returns a list of distinct ``theta``."""
    starts = [map_rate(problem, theta, m, flip) for flip in (False, True)]
    starts += [hold_cancelling(problem, theta, m, per_zero=c, radius=r, rest=f) for c, r, f in HOLD_VARIANTS]
    return _distinct(starts)


def order_starts(problem, theta, n):
    """Starts of order ``n`` from the point ``theta`` of ``problem`` (order ``n0 < n``, the same rate ratio).

    A slow-rate zero ``1 - c z^-1`` on the numerator and the ``m`` fast poles of ``1 - c x^m`` (the ``m``-th
    roots of ``c``) on the denominator cancel (``x^m = z^-1``), so the order-``n0`` filter is a point of
    order ``n0 + 1`` with the same ``J``; from there the polish may use the new degrees of freedom. The full
    GSPO fits put the new zero just outside the unit circle (order 4 at m = 2: z = 1.003 and 1.007), where
    the poles cannot follow: they go on the margin circle, and the pair nearly cancels. Returns a list of
    distinct ``theta``, one per ``c`` of :data:`ORDER_ZEROS`, added ``n - n0`` times.
    """
    m, n0 = problem.m, problem.n
    b0 = np.concatenate([[1.0], np.asarray(theta, dtype=float)[:n0]])
    poles0 = _poles(problem, theta)
    roots = np.exp(2j * np.pi * np.arange(m) / m)
    starts = []
    for c in ORDER_ZEROS:
        b, poles = b0, poles0
        for _ in range(n - n0):
            b = np.convolve(b, [1.0, -c])
            poles = np.concatenate([poles, abs(c) ** (1.0 / m) * roots * (np.exp(1j * np.pi / m) if c < 0 else 1.0)])
        starts.append(np.concatenate([b[1:], _theta(problem, [], _inside(problem, poles))]))
    return _distinct(starts)


def _distinct(thetas):
    out = []
    for t in thetas:
        if not any(t.shape == o.shape and np.array_equal(t, o) for o in out):
            out.append(t)
    return out


def _reflection_near_the_circle(a):
    """Reflection coefficients of the monic ``a`` whose roots lie inside the unit circle, some within 1e-9 of
    it: :func:`~.fit.reflection_from_poly`'s step-down in extended precision, each ``|k|`` kept below 1
    (in double, rounding puts such a root on the circle and the step-down fails)."""
    a = np.asarray(a, dtype=np.longdouble)
    k = np.zeros(a.size - 1, dtype=np.longdouble)
    for i in range(a.size - 1, 0, -1):
        k[i - 1] = np.clip(a[i], -1.0 + 1e-12, 1.0 - 1e-12)
        a = (a[:i] - k[i - 1] * a[i::-1][:i]) / (1.0 - k[i - 1] ** 2)
    return k.astype(float)
