"""Starting points for a multirate fit made from the solution of a neighbouring problem.

A fit at rate ratio ``m`` or order ``n`` that no mapped family serves starts from a solved problem at
another rate ratio (:func:`rate_starts`; above 8 from 8: :func:`embed_rate` to its multiples,
:func:`by_hold_zero` to the others) or a lower order (:func:`order_starts`): its poles and zeros are placed
where the new problem's optimum has them, then a local polish (:mod:`.fastfit`) finishes. Each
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

__all__ = ["by_hold_zero", "embed_rate", "hold_cancelling", "map_rate", "order_starts", "rate_starts"]

# Variants of hold_cancelling tried by rate_starts: (poles per hold zero: as at m0 or one, radius in the
# margin circle, the rest at 0 or near the hold zeros too). Measured on the stored GSPO fits (J to GSPO's):
# m = 5, n = 3 best 0.99x (pole mapping: 35x); m = 8, n = 2 1.000x with the rest near the zeros, 2.6x at 0.
HOLD_VARIANTS = tuple(itertools.product(("as-m0", 1), (0.999, 0.99), ("zero", "fill")))
_FILL_RADIUS = 0.98
# The slow-rate zeros c added by order_starts, each with its cancelling poles. Measured (J to GSPO's, the
# FMUs' objective, m = 2, order 3 to 4, each start polished): r = 0.8, c = 1.003 2.9x, 0.99 3.6x, the others
# 17.5x (no better than order 3); r = 0.5, c = 0.5 1.17x, 0 1.17x, -0.5 1.23x, 0.99 8.5x.
ORDER_ZEROS = (1.003, 0.99, 0.9, 0.5, 0.0, -0.5)


def _theta(problem, b, poles):
    """``theta`` of ``problem`` with normalised numerator ``b`` and the fast-rate ``poles`` (each within the
    margin circle)."""
    a = _monic_from_roots(np.asarray(poles, dtype=complex) / (1.0 - problem.pole_margin))
    return np.concatenate([np.asarray(b, dtype=float), _reflection_near_the_circle(a)])


def _monic_from_roots(roots):
    """``[1, a_1, ..., a_N]`` of ``prod(1 - p y)`` over ``roots`` (closed under conjugation), from its values
    at the ``2^k >= N + 1`` roots of unity (one inverse FFT). ``np.poly`` multiplies the factors one by one:
    with ``N`` roots near the unit circle its partial products reach ``2^N`` and the rounding errors with
    them (measured, 33 poles at rate ratio 11: the in-band denominator 9 % off, a start's J 1583 instead of
    5.8); on the circle this product stays near 1. Roots at 0 add exact zeros at the end."""
    nonzero = roots[roots != 0]
    d = nonzero.size
    size = 1 << d.bit_length()
    y = np.exp(2j * np.pi * np.arange(size) / size)
    values = np.prod(1.0 - nonzero[:, None] * y[None, :], axis=0)
    a = np.fft.fft(values).real[: d + 1] / size
    return np.concatenate([a / a[0], np.zeros(roots.size - d)])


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
    poles = problem.poles(theta)[0]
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
    poles = problem.poles(theta)[0]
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


def embed_rate(problem, theta, to):
    """The point ``theta`` of ``problem`` (rate ratio ``m0``) as a point of the problem ``to`` at a multiple
    ``m = k m0`` of its rate ratio (the same order): the denominator ``A(x^k)``, the same numerator.

    With ``x = z^(-1/m)``, ``x^k`` is ``problem``'s fast delay, so the filter is the same one; only the hold
    differs, by ``(1 + x + ... + x^(k-1))/k`` (a lag of ``(k - 1) T / (2 m)``, which the polish takes up).
    Each pole ``p`` gives the ``k`` roots of ``x^k = p``: the slow poles stay where they were in
    continuous time, the others land on the new hold's zeros, as in the full GSPO fits. Their radius
    ``|p|^(1/k)`` is on ``to``'s margin circle where ``|p|`` is on ``problem``'s and ``to`` keeps ``rho^m``
    (:func:`~.fit.default_pole_margin` above rate ratio 8); beyond it they are put on it. Measured (order 3,
    ``1/s^0.8``, the FMUs' objective): from 8 to 16, J = 5.31 at the start, 5.14 after the polish.
    """
    m0, m = problem.m, to.m
    if m % m0 or problem.n != to.n:
        raise ValueError(f"rate_ratio {m} is not a multiple of {m0} at the same order ({to.n} against {problem.n})")
    k = m // m0
    roots = np.exp(2j * np.pi * np.arange(k) / k)
    poles = np.concatenate([complex(p) ** (1.0 / k) * roots for p in problem.poles(theta)[0]])
    return _theta(to, np.asarray(theta, dtype=float)[: problem.n], _inside(to, poles))


def by_hold_zero(problem, theta, to):
    """The point ``theta`` of ``problem`` (rate ratio ``m0``) moved to the problem ``to`` at another rate ratio
    ``m`` (the same order), each pole with the hold zero it sits at.

    A pole ``|p| exp(i (2 pi k / m0 + d))`` belongs to the hold zero ``k`` nearest its angle (``k = 0``: the
    slow poles). At ``m`` it becomes ``|p|^(m0/m) exp(i (2 pi j / m + d m0 / m))``: the same continuous-time
    damping and offset from the zero, at the zero ``j``. The slow poles stay at ``j = 0``; the zero ``j``
    of ``to`` (``0 < j < m/2``) takes the poles of the ``m0`` zero nearest ``j m0 / m`` among ``0 < k < m0/2``
    (``-j`` their conjugates), the real zero ``-1`` (even ``m``) those of ``-1`` at an even ``m0``. The zeros
    farthest from the band give up poles until the degree ``m n`` fits; the rest sit at 0. Measured (order
    3, ``1/s^0.8``, the FMUs' objective, from 8, polished): J = 5.15-5.26 at ``m`` = 9 to 13 in 0.1-0.4 s,
    against 5.3-11.6 in 10-13 s from rate ratio 2 (:func:`rate_starts`).
    """
    m0, m, n = problem.m, to.m, to.n
    if problem.n != n or m0 < 3:
        raise ValueError(f"order {n} differs from the neighbour's {problem.n}, or its rate ratio {m0} has no "
                         f"complex hold zero (3 or more needed)")
    poles = problem.poles(theta)[0]
    spacing = 2 * np.pi / m0
    k = np.round(np.angle(poles) / spacing).astype(int)
    offset, radius = np.angle(poles) - k * spacing, np.abs(poles)

    def moved(sel, j):
        return radius[sel] ** (m0 / m) * np.exp(1j * (2 * np.pi * j / m + offset[sel] * m0 / m))

    sources = [q for q in range(1, m0) if 2 * q < m0]
    pairs = []
    for j in range(1, (m + 1) // 2):
        q = min(sources, key=lambda q: abs(q - j * m0 / m))
        pairs.append([moved(k == q, j), moved(k == -q, -j)])
    minus = moved(np.abs(k) == m0 // 2, m // 2) if m % 2 == 0 and m0 % 2 == 0 else np.empty(0, complex)
    core = moved(k == 0, 0)
    budget = m * n - core.size - minus.size
    while sum(2 * len(up) for up, _ in pairs) > budget:
        far = next(pair for pair in reversed(pairs) if len(pair[0]))
        far[0], far[1] = far[0][:-1], far[1][:-1]
    placed = np.concatenate([core, minus] + [np.concatenate(pair) for pair in pairs])
    placed = np.concatenate([placed, np.zeros(max(0, m * n - placed.size))])[: m * n]
    return _theta(to, np.asarray(theta, dtype=float)[:n], _inside(to, placed))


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
    poles0 = problem.poles(theta)[0]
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
