"""Fit of the paper's multirate filter (Eq. 6) to a fractional target by GSPO (§II-B, Eq. 7/8, DESIGN §3).

Parametrisation (``n`` filter order, ``m`` rate ratio). The filter is ``f = c_0 N(z^-1) / A(z^(-1/m))``:

* ``A``, monic of degree ``m n``, is built from reflection coefficients ``k_i in [-1, 1]`` by the
  Schur–Cohn step-up recursion, then ``d_i = a_i rho^i`` with ``rho = 1 - pole_margin``: every candidate's
  poles lie inside the circle of radius ``rho``, by construction, never by penalty;
* ``N = 1 + b_1 z^-1 + ... + b_n z^-n`` is normalised (``|b_i| <= C(n, i) 2^i``: zeros up to radius 2);
  the gain ``c_0`` is never searched: a gain shifts every ``e_g`` by one constant, so the best ``|c_0|``
  makes the mean gain error zero, and its sign is the one with the smaller phase error.

The search point ``theta = [b_1 .. b_n, k_1 .. k_mn]``; :class:`FitProblem` gives its ``J``, vectorised
over a whole swarm. The global optimisers search only the poles: for given reflection coefficients the best
numerator is nearly a linear least-squares problem (``log(1 + e) ~ e``), so it is solved by weighted least
squares plus a Gauss–Newton step, vectorised over the swarm (variable projection). That turns the
numerator dimensions, where most of the fit's spurious local minima lie, into a closed-form solve. The
swarm searches ``s in [-1, 1]`` with ``k = sin(pi s / 2)``: the box edges are exactly the margin circle
(many optima put a pole there) and near them ``k`` moves only quadratically, which resolves poles close to
the margin. A final local polish frees everything (``b`` and ``u = arctanh k``, unbounded) and keeps the
better point.
"""

import time
from dataclasses import dataclass
from math import comb

import numpy as np

from ..param_checks import finite, in_range, integer_at_least
from ..progress import Progress
from .gspo import gspo_minimize
from .metrics import K_DEFAULT, FitErrors, check_band, evaluate, frequency_grid
from .multirate import MultirateFilter, check_rate, hold_response
from .targets import Target

__all__ = ["FitProblem", "FitResult", "finish_fit", "fit_multirate", "fit_result", "polish",
           "poly_from_reflection", "reflection_from_poly", "POLE_MARGIN_DEFAULT", "GSPO_DEFAULTS",
           "default_pole_margin"]

POLE_MARGIN_DEFAULT = 1e-3
# The rate ratio up to which the default margin is POLE_MARGIN_DEFAULT on the fast-rate poles (see
# default_pole_margin).
MARGIN_RATE_RATIO = 8
_W_GAIN, _W_PHASE = 20.0 / np.log(10.0), 180.0 / np.pi  # d(e_g)/d(ln|.|) [dB], d(e_p)/d(angle) [deg]
_GAUSS_NEWTON_STEPS = 1
# GSPO settings of the fit (tuned with bench/fit.py). Per search dimension: 20 particles and 150
# iterations. A run that improves by < 1e-5 over 20 iterations has found its basin (the polish does the
# rest), so a fresh swarm starts: up to 6 runs, each run's best is polished.
GSPO_DEFAULTS = {"restarts": 5, "patience": 20, "tol": 1e-5, "topology": "ring", "gs_evals": 10}


def poly_from_reflection(k):
    """Monic polynomial ``[1, a_1, ..., a_N]`` from reflection coefficients (step-up recursion).

    ``a^(i)_j = a^(i-1)_j + k_i a^(i-1)_(i-j)``, ``a^(i)_i = k_i``. All roots of ``x^N + a_1 x^(N-1) + ...``
    lie strictly inside the unit circle iff every ``|k_i| < 1`` (Schur–Cohn); ``|k_i| <= 1`` keeps them in
    the closed disc. Works on the last axis: ``k`` of shape ``(P, N)`` gives ``(P, N + 1)``.
    """
    k = np.asarray(k, dtype=float)
    a = np.zeros(k.shape[:-1] + (k.shape[-1] + 1,))
    a[..., 0] = 1.0
    for i in range(1, k.shape[-1] + 1):
        a[..., 1 : i + 1] = a[..., 1 : i + 1] + k[..., i - 1 : i] * a[..., i - 1 :: -1][..., :i]
    return a


def reflection_from_poly(a):
    """Reflection coefficients of a monic polynomial ``[1, a_1, ..., a_N]`` (step-down recursion).

    Raises ValueError when the polynomial has a root on or outside the unit circle.
    """
    a = np.asarray(a, dtype=float)
    if a.ndim != 1 or a.size < 1 or a[0] != 1.0:
        raise ValueError(f"a = {a.tolist()} must be a monic coefficient list [1, a_1, ...]")
    k = np.zeros(a.size - 1)
    for i in range(a.size - 1, 0, -1):
        k[i - 1] = a[i]
        if not abs(a[i]) < 1.0:
            raise ValueError(f"a = {a.tolist()} has a root on or outside the unit circle")
        a = (a[:i] - a[i] * a[i::-1][:i]) / (1.0 - a[i] ** 2)
    return k


def default_pole_margin(rate_ratio):
    """The pole margin of a fit at rate ratio ``m`` when none is given.

    :data:`POLE_MARGIN_DEFAULT` up to ``m = 8``; above, ``1 - (1 - 1e-3)^(8/m)``. A margin on the fast-rate
    poles bounds the slowest continuous-time pole at ``-m ln(1 - margin) / T`` (8 rad/s at ``m = 8``,
    ``T`` = 1 ms), and the optimum of an integrator's fit lies against it: with 1e-3 at every ``m`` the
    order-3 fit of ``1/s^0.8`` on 1-100 Hz (the FMUs' objective) reaches ``J`` = 5.09 at ``m = 8`` but 50 at
    16, 5.31 with this margin. Above 8 the margin therefore keeps ``m = 8``'s bound in continuous time
    (``rho^m`` fixed), where a fit at ``m = 8 k`` is exactly one at 8 with the denominator in ``x^k``.
    """
    m = integer_at_least("rate_ratio", rate_ratio, 1)
    if m <= MARGIN_RATE_RATIO:
        return POLE_MARGIN_DEFAULT
    return float(-np.expm1(MARGIN_RATE_RATIO / m * np.log1p(-POLE_MARGIN_DEFAULT)))


def _roots_of(den):
    """Roots of every row of monic denominators ``den`` (P, d + 1), through companion matrices (one batched
    eigenvalue call): the fast-rate poles of ``1/A`` in ``z^(1/m)``; NaN for a row that is not finite."""
    P, d = den.shape[0], den.shape[1] - 1
    ok = np.all(np.isfinite(den), axis=1)
    companion = np.zeros((P, d, d))
    companion[:, 0, :] = np.where(ok[:, None], -den[:, 1:], 0.0)
    companion[:, np.arange(1, d), np.arange(d - 1)] = 1.0
    return np.where(ok[:, None], np.linalg.eigvals(companion), np.nan)


class _ReIm:
    """A complex matrix ``B`` kept as real and imaginary parts, multiplied with real matrix products only."""

    def __init__(self, B):
        self.re, self.im = np.ascontiguousarray(B.real), np.ascontiguousarray(B.imag)

    def times(self, A):
        """``A @ B`` for a real ``A``."""
        return A @ self.re + 1j * (A @ self.im)

    def real_of(self, A):
        """``Re(A @ B)`` for a complex ``A``."""
        return A.real @ self.re - A.imag @ self.im

    def imag_of(self, A):
        """``Im(A @ B)`` for a complex ``A``."""
        return A.real @ self.im + A.imag @ self.re


class FitProblem:
    """The fit as a minimisation, shared by GSPO and the reference optimisers.

    Parameters are those of :func:`fit_multirate`. Calling the problem on ``theta`` of shape ``(P, D)``
    returns ``J`` of every row (``D = n + m n``); :meth:`search` is the pole-only objective of the global
    optimisers on ``s`` of shape ``(P, m n)`` inside :attr:`search_bounds` (``[-1, 1]`` each).
    """

    def __init__(self, target, band, *, order=1, rate_ratio=2, T=1e-3, hold_aware=False, K=K_DEFAULT,
                 pole_margin=None, max_out_of_band_db=None):
        if not isinstance(target, Target):
            raise ValueError(f"target = {target!r} must be a Target (integrator, differentiator, lowpass)")
        n = integer_at_least("order", order, 1)
        T, m = check_rate(T, rate_ratio)
        m = integer_at_least("rate_ratio", m, 2)  # a multirate fit: m = 1 is not one
        self.band = check_band(band, T, m)
        pole_margin = default_pole_margin(m) if pole_margin is None else in_range("pole_margin", pole_margin, 0.0, 1.0)
        self.f_hz = frequency_grid(self.band, K)
        self.target, self.n, self.m, self.T, self.K = target, n, m, T, int(K)
        self.hold_aware, self.pole_margin = bool(hold_aware), float(pole_margin)
        self.scale = target.scale(T)
        # Out of band, from the band's top to the fast Nyquist, the gain may exceed the target's by at most
        # max_out_of_band_db (a penalty on the excess): the in-band errors cannot see a lightly damped pole
        # pair up there, which rings between the ticks and amplifies noise.
        f_top = 0.999 * m / (2 * T)
        if max_out_of_band_db is None or self.band[1] >= f_top:
            self.max_out_of_band_db, self.f_out = None, np.empty(0)
        else:
            self.max_out_of_band_db = finite("max_out_of_band_db", max_out_of_band_db)
            self.f_out = np.geomspace(self.band[1], f_top, K + 1)[1:]
        f_all = np.concatenate([self.f_hz, self.f_out])
        x = np.exp(-1j * 2 * np.pi * f_all * T / m)  # one fast delay on the grid (band, then out of band)
        # Every product below is split into real matrix products: complex ones (zgemm) run up to 300x
        # slower with multithreaded OpenBLAS on a busy machine, real ones (dgemm) do not.
        x_pow = x[None, :] ** np.arange(m * n + 1)[:, None]  # denominator basis x^i, (m n + 1, K)
        self._den_basis = _ReIm(x_pow)
        self._num_basis = _ReIm(x_pow[:: m])  # numerator basis z^-i = x^(m i), (n + 1, K)
        # Products of basis pairs for the normal equations of the numerator (see _solve_numerator).
        i, j = np.divmod(np.arange((n + 1) ** 2), n + 1)
        xm = x_pow[:: m, : self.K].T  # the numerator is solved on the band only
        self._pair_conj = (xm[:, i] * np.conj(xm[:, j])).real  # (K, (n+1)^2)
        self._pair_prod = _ReIm(xm[:, i] * xm[:, j])
        self._num_basis_t = _ReIm(xm)
        # 1/F as the raw ratio N/A must meet it: without scale (and hold, if the objective models it).
        seen = self.scale * (hold_response(x, m) if self.hold_aware else 1.0)
        self._inv_raw = seen / target.response(2 * np.pi * f_all)
        self._rho_pow = (1.0 - self.pole_margin) ** np.arange(m * n + 1)
        b_max = [comb(n, i) * 2.0**i for i in range(1, n + 1)]
        self.bounds = np.array([(-b, b) for b in b_max] + [(-1.0, 1.0)] * (m * n))
        self.search_bounds = np.array([(-1.0, 1.0)] * (m * n))

    @property
    def objective_name(self):
        return "hold-aware" if self.hold_aware else "fast-rate"

    @property
    def dim(self):
        return self.bounds.shape[0]

    # -- the objective -------------------------------------------------------------------------------
    def _denominator(self, k):
        return poly_from_reflection(k) * self._rho_pow

    def _inv_target(self, k):
        """``1 / (A F)`` on the grid for reflection coefficients ``k`` (rows = candidates)."""
        return self._inv_raw / self._den_basis.times(self._denominator(k))

    def _errors_of(self, num, inv):
        """Gain errors [dB] and phase errors [deg] of ``+f`` and ``-f`` for numerators ``num``."""
        ratio = self._num_basis.times(num) * inv
        with np.errstate(divide="ignore", invalid="ignore"):
            e_g = _W_GAIN * np.log(np.abs(ratio))
        e_p = np.degrees(np.angle(ratio))
        return e_g, e_p, e_p - np.copysign(180.0, e_p)  # the last: phase error of -f

    def _J_of(self, num, inv, den, angles=None):
        e_g, e_p, e_p_neg = self._errors_of(num, inv)
        K = self.K
        g = e_g[:, :K]
        with np.errstate(invalid="ignore"):
            J = np.var(g, axis=1) + np.minimum(np.mean(e_p[:, :K] ** 2, axis=1), np.mean(e_p_neg[:, :K] ** 2, axis=1))
            if self.f_out.size:  # gain above the target's by more than allowed, with the fitted overall gain
                offset = np.mean(g, axis=1)[:, None] + self.max_out_of_band_db
                J = J + np.mean(np.maximum(e_g[:, K:] - offset, 0.0) ** 2, axis=1)
                e, above = self._pole_excess(num, den, offset, angles)
                J = J + np.sum(e**2, axis=1) / np.maximum(above, 1)
        return np.where(np.isfinite(J), J, np.inf)

    def residuals(self, theta, angles=None):
        """Residuals whose sum of squares is ``J`` (row by row), for least-squares polishes.

        In order: the centred gain errors and the phase errors of the better sign on the band (each over
        ``sqrt(K)``), then with an out-of-band limit the excesses on the out-of-band grid and at the poles
        (:meth:`_pole_excess`; ``angles``: see :meth:`pole_angles`). Returns shape ``(P, R)``; a row with a
        non-finite residual is all ``inf``.
        """
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        k = theta[:, self.n :]
        num, inv = self._num(theta[:, : self.n]), self._inv_target(k)
        e_g, e_p, e_p_neg = self._errors_of(num, inv)
        K = self.K
        g = e_g[:, :K]
        with np.errstate(invalid="ignore"):
            mean_g = np.mean(g, axis=1)[:, None]
            pick = np.mean(e_p[:, :K] ** 2, axis=1) <= np.mean(e_p_neg[:, :K] ** 2, axis=1)
            parts = [(g - mean_g) / np.sqrt(K), np.where(pick[:, None], e_p[:, :K], e_p_neg[:, :K]) / np.sqrt(K)]
            if self.f_out.size:
                offset = mean_g + self.max_out_of_band_db
                parts.append(np.maximum(e_g[:, K:] - offset, 0.0) / np.sqrt(self.f_out.size))
                e, above = self._pole_excess(num, self._denominator(k), offset, angles)
                parts.append(e / np.sqrt(np.maximum(above, 1))[:, None])
            res = np.concatenate(parts, axis=1)
        return np.where(np.all(np.isfinite(res), axis=1)[:, None], res, np.inf)

    def poles(self, theta):
        """Fast-rate poles of every row of ``theta``, shape ``(P, m n)`` (one batched eigenvalue call)."""
        return _roots_of(self._denominator(np.atleast_2d(np.asarray(theta, dtype=float))[:, self.n :]))

    def pole_angles(self, theta, near):
        """``|angle|`` of the fast-rate poles of every row of ``theta`` [rad per fast tick], from ``near``, the
        poles of a point close to all of them (:meth:`poles`), by two Newton steps per pole; None without an
        out-of-band limit (no gain at the poles in ``J``).

        ``J``'s gain at the poles needs them, and an eigenvalue problem per row is nearly all of ``J``'s
        cost at m n = 24 (30 ms a row at m n = 192). A polish's finite-difference batch moves each row by
        about 1e-7 from its centre: from the centre's poles two Newton steps find a simple pole to rounding,
        a double one to about 1e-7. Pass the result as ``angles`` to :meth:`residuals` and ``__call__``.
        (The centre's angles themselves will not do: at a pole next to a zero of the hold, the gain there
        moves to first order with the pole; measured, the polish then stops at 10x the J it reaches.)
        """
        if not self.f_out.size:
            return None
        den = self._denominator(np.atleast_2d(np.asarray(theta, dtype=float))[:, self.n :])
        p = np.broadcast_to(np.asarray(near, dtype=complex), (den.shape[0], den.shape[1] - 1)).copy()
        with np.errstate(all="ignore"):
            for _ in range(2):
                A, dA = np.ones_like(p), np.zeros_like(p)  # Horner for A and A' at once
                for c in den[:, 1:].T:
                    dA = dA * p + A
                    A = A * p + c[:, None]
                p = np.where(np.abs(dA) > 0, p - A / dA, p)
        return np.abs(np.angle(p))

    def _pole_excess(self, num, den, offset, angles=None):
        """Excess of the gain over ``offset`` [dB] at the frequencies of the poles above the band.

        A lightly damped pole pair peaks at its own angle, in a band narrower than any affordable grid's
        spacing (about ``pole_margin m / (pi T)`` Hz): measured, a penalty on the grid alone was beaten by a
        pole between its points (0.2 dB seen, +12.7 dB there). So the gain is also taken at every pole.
        Returns the excess per pole ``(P, m n)`` (0 for poles in or below the band) and the number of poles
        above the band per row; ``J`` adds the mean squared excess over those. ``angles``: the poles' angles, if
        known (:meth:`pole_angles`).
        """
        P, d = den.shape[0], den.shape[1] - 1
        angle = np.abs(np.angle(_roots_of(den))) if angles is None else angles
        f_pole = angle * self.m / (2 * np.pi * self.T)
        above = (f_pole > self.band[1]) & (f_pole > 0)
        if not np.any(above):
            return np.zeros((P, d)), np.zeros(P)
        x = np.exp(-1j * angle)  # one fast delay at the pole's frequency
        N, A, z = np.zeros_like(x), np.zeros_like(x), x**self.m  # by Horner: N in z^-1 = x^m, A in x
        for c in num.T[::-1]:
            N = N * z + c[:, None]
        for c in den.T[::-1]:
            A = A * x + c[:, None]
        seen = self.scale * (hold_response(x, self.m) if self.hold_aware else 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            F = self.target.response(2 * np.pi * np.where(above, f_pole, self.band[1]))
            e = _W_GAIN * np.log(np.abs(N * seen / (A * F))) - offset
        e = np.where(above & np.isfinite(e), np.maximum(e, 0.0), 0.0)
        return e, np.sum(above, axis=1)

    def _num(self, b):
        return np.concatenate([np.ones((b.shape[0], 1)), b], axis=1)

    def __call__(self, theta, angles=None):
        """``J`` of every row of ``theta``, with the numerator gain and sign in closed form (``angles``: see
        :meth:`pole_angles`)."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        k = theta[:, self.n :]
        return self._J_of(self._num(theta[:, : self.n]), self._inv_target(k), self._denominator(k), angles)

    def project(self, k):
        """Near-best normalised numerators ``b`` for reflection coefficients ``k``, and their ``J``.

        Weighted least squares on the linearised errors ``e = N/(A F) - 1`` (real rows weighted to dB,
        imaginary rows to degrees, as ``J`` weighs them), then Gauss–Newton steps on the exact log errors;
        per candidate the iterate with the lowest ``J`` is kept.
        """
        k = np.atleast_2d(np.asarray(k, dtype=float))
        inv = self._inv_target(k)
        band = inv[:, : self.K]
        c = self._solve_numerator(band, np.full(band.shape, _W_GAIN), np.zeros(band.shape))
        iterates = [c]
        for _ in range(_GAUSS_NEWTON_STEPS):
            with np.errstate(divide="ignore", invalid="ignore"):
                w = 1.0 / self._num_basis.times(c)[:, : self.K]  # d ln N / d c_i = z^-i / N
                ratio = band / w
                dc = self._solve_numerator(w, _W_GAIN * np.log(np.abs(ratio)), _W_PHASE * np.angle(ratio))
            c = np.where(np.isfinite(dc), c - dc, c)
            iterates.append(c)
        c = np.concatenate(iterates)
        with np.errstate(divide="ignore", invalid="ignore"):
            b = c[:, 1:] / c[:, :1]
        b = np.clip(np.where(np.isfinite(b), b, 0.0), self.bounds[: self.n, 0], self.bounds[: self.n, 1])
        tile = lambda a: np.tile(a, (len(iterates), 1))  # noqa: E731
        J = self._J_of(self._num(b), tile(inv), tile(self._denominator(k))).reshape(len(iterates), -1)
        pick = np.argmin(J, axis=0)
        rows = pick * k.shape[0] + np.arange(k.shape[0])
        return b[rows], J[pick, np.arange(k.shape[0])]

    def _solve_numerator(self, w, y_gain, y_phase):
        """Batch least squares ``W_g Re(B c) = y_gain``, ``W_p Im(B c) = y_phase`` with ``B_ki = z_k^-i w_k``.

        The normal matrix ``sum_k W_g^2 Re(B_ki) Re(B_kj) + W_p^2 Im(B_ki) Im(B_kj)`` is
        ``alpha |w|^2 Re(z^-i conj(z^-j)) + beta Re(w^2 z^-(i+j))`` summed over k (``alpha, beta`` =
        ``(W_g^2 +- W_p^2)/2``): two matrix products for the whole swarm instead of a loop.
        """
        q = self.n + 1
        alpha, beta = (_W_GAIN**2 + _W_PHASE**2) / 2.0, (_W_GAIN**2 - _W_PHASE**2) / 2.0
        gram = alpha * ((w.real**2 + w.imag**2) @ self._pair_conj) + beta * self._pair_prod.real_of(w * w)
        rhs = (self._num_basis_t.real_of(w * (_W_GAIN * y_gain))
               + self._num_basis_t.imag_of(w * (_W_PHASE * y_phase)))
        gram = gram.reshape(-1, q, q)
        # a candidate with a pole on the grid has non-finite sums: its numerator is NaN (J = inf), and the
        # others are solved without it (LAPACK refuses a batch holding one; measured, GSPO at n = 4, m = 4)
        ok = np.all(np.isfinite(gram), axis=(1, 2)) & np.all(np.isfinite(rhs), axis=1)
        c = np.full(rhs.shape, np.nan)
        with np.errstate(all="ignore"):
            try:
                c[ok] = np.linalg.solve(gram[ok], rhs[ok][:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:  # a singular candidate: fall back to pseudo-inverses
                c[ok] = (np.linalg.pinv(gram[ok]) @ rhs[ok][:, :, None])[:, :, 0]
        return c

    @staticmethod
    def reflection_from_search(s):
        """Reflection coefficients ``k = sin(pi s / 2)`` of search points ``s in [-1, 1]``."""
        return np.sin(0.5 * np.pi * np.atleast_2d(np.asarray(s, dtype=float)))

    def theta_from_search(self, s):
        """Full points ``theta`` for pole-only search points ``s`` (numerator by :meth:`project`)."""
        k = self.reflection_from_search(s)
        return np.concatenate([self.project(k)[0], k], axis=1)

    def search(self, s):
        """Pole-only objective of the global optimisers: ``J`` with the projected numerator."""
        return self.project(self.reflection_from_search(s))[1]

    # -- results -------------------------------------------------------------------------------------
    def filter(self, theta, label=""):
        """The :class:`MultirateFilter` of one point, with its closed-form gain and sign."""
        theta = np.asarray(theta, dtype=float)
        num = self._num(theta[None, : self.n])
        e_g, e_p, e_p_neg = (e[:, : self.K] for e in self._errors_of(num, self._inv_target(theta[None, self.n :])))
        sign = 1.0 if np.mean(e_p**2) <= np.mean(e_p_neg**2) else -1.0
        gain = sign * 10.0 ** (-np.mean(e_g) / 20.0)
        den = self._denominator(theta[None, self.n :])[0]
        return MultirateFilter(gain * num[0], den, rate_ratio=self.m, T=self.T, scale=self.scale, label=label)

    def out_of_band_db(self, filt):
        """Largest gain excess [dB] of ``filt`` over the target between the band's top and the fast Nyquist
        (this problem's view), or None without an out-of-band limit."""
        if not self.f_out.size:
            return None
        f_pole = np.abs(np.angle(filt.poles())) * self.m / (2 * np.pi * self.T)
        f = np.concatenate([self.f_out, f_pole[f_pole > self.band[1]]])  # the grid, and every pole's peak
        ratio = filt.response(f, hold_aware=self.hold_aware) / self.target.response(2 * np.pi * f)
        with np.errstate(divide="ignore"):
            return float(np.max(20 * np.log10(np.abs(ratio))))

    def errors(self, filt, hold_aware=None):
        """:class:`FitErrors` of any filter on this band (this problem's objective unless told)."""
        hold = self.hold_aware if hold_aware is None else hold_aware
        return evaluate(lambda f: filt.response(f, hold_aware=hold), self.target, self.band, self.K)

    # -- the unconstrained space of the local polish -------------------------------------------------
    def to_free(self, theta, clip=None):
        """The free point ``phi`` of one point ``theta`` (``u = arctanh k``, the numerator as it is).

        ``|k| = 1`` (a pole on the margin circle, the search box's edge) has no finite ``u``: the coefficients
        are kept off it by ``clip``; by default by 1e-6 or 1e-9, the larger that leaves ``J`` within 1e-9
        of itself, else by 1e-12. A large clip leaves a polish a slope to move a pole back inward from the
        circle, but with many poles on it, it moves them (measured: rate ratio 11, order 3, 33 poles, J = 5.8
        became 170 at 1e-6, and the polish could not start; at 1e-12 J moved by 1.3e-7 of itself).
        """
        if clip is None:
            J = self(np.asarray(theta, dtype=float)[None, :])[0]
            for clip in (1e-6, 1e-9):
                phi = self.to_free(theta, clip)
                if self(self.from_free(phi[None, :]))[0] <= J * (1 + 1e-9):
                    return phi
            clip = 1e-12
        phi = np.array(theta, dtype=float)
        phi[self.n :] = np.arctanh(np.clip(phi[self.n :], -1.0 + clip, 1.0 - clip))
        return phi

    def from_free(self, phi):
        theta = np.array(phi, dtype=float)
        theta[..., self.n :] = np.tanh(theta[..., self.n :])
        return theta


def polish(problem, theta, *, h=1e-7):
    """Local refinement of one point by BFGS in the free space; return ``(theta, J, nfev)``.

    The gradient is a central difference evaluated as one vectorised batch of ``2 D + 1`` points. BFGS,
    not L-BFGS-B: since scipy 1.15 L-BFGS-B calls BLAS on tiny vectors and with multithreaded OpenBLAS on
    a busy machine it became 10x slower than the whole objective (scipy issues #22438, #23191). The free
    space has no bounds, so the numerator is free too. The starting point is returned when nothing
    improves on it.
    """
    theta = np.asarray(theta, dtype=float)
    eye = h * np.eye(theta.size)
    nfev = 0

    def value_and_grad(phi):
        nonlocal nfev
        f = problem(problem.from_free(np.vstack([phi, phi + eye, phi - eye])))
        nfev += f.size
        if not np.all(np.isfinite(f)):
            return np.inf, np.zeros_like(phi)
        return f[0], (f[1 : theta.size + 1] - f[theta.size + 1 :]) / (2 * h)

    from scipy import optimize  # here only: the FMUs fit with numpy alone (.fastfit)

    J0 = float(problem(theta[None, :])[0])
    with np.errstate(all="ignore"):
        res = optimize.minimize(value_and_grad, problem.to_free(theta), jac=True, method="BFGS",
                                options={"maxiter": 1000, "gtol": 1e-9})
    cand = problem.from_free(res.x)
    J = float(problem(cand[None, :])[0])
    return (cand, J, nfev + 1) if J < J0 else (theta, J0, nfev + 1)


@dataclass(frozen=True)
class FitResult:
    """A fitted multirate filter and how it was obtained.

    Attributes
    ----------
    filter : MultirateFilter
        The fitted filter, ``scale = target.scale(T)``; its fast-rate poles within the margin circle
        ``|p| <= 1 - pole_margin`` (an optimum often has slow poles on it: ``is_stable(pole_margin)``, strict,
        may then be False to rounding; ``is_stable()`` holds).
    errors : FitErrors
        Errors in the objective that was fitted (see :attr:`objective`).
    errors_by_objective : dict
        ``{'fast-rate': FitErrors, 'hold-aware': FitErrors}``: the same filter in both views.
    seed, objective, band, target, nfev, seconds, method, pole_margin, K
        Seed, ``'fast-rate'`` or ``'hold-aware'``, band [Hz], :class:`Target`, objective evaluations,
        wall time [s], optimiser name, pole margin and grid size used.
    J_search : float
        Best ``J`` of the global search, before the polish.
    max_out_of_band_db, out_of_band_db : float or None
        The out-of-band limit asked for, and the largest excess of the gain over the target's seen between
        the band's top and the fast Nyquist (in the objective's view, with the overall gain of the fit).
    theta : ndarray
        The point of the fit in :class:`FitProblem`'s parametrisation (numerator ``b``, reflection
        coefficients ``k``): a warm start for a neighbouring problem.
    """

    filter: MultirateFilter
    errors: FitErrors
    errors_by_objective: dict
    seed: int
    objective: str
    band: tuple
    target: Target
    nfev: int
    seconds: float
    method: str
    pole_margin: float
    K: int
    J_search: float
    max_out_of_band_db: float | None = None
    out_of_band_db: float | None = None
    theta: np.ndarray | None = None

    def to_dict(self):
        """JSON-ready description: coefficients, errors, stability and provenance."""
        f = self.filter
        return {
            "num": f.num.tolist(),  # ascending powers of z^-1
            "den": f.den.tolist(),  # ascending powers of z^(-1/m), leading 1
            "order": f.order,
            "rate_ratio": f.rate_ratio,
            "T": f.T,
            "scale": f.scale,
            "band_hz": list(self.band),
            "K": self.K,
            **self.errors.to_dict(),
            "stable": bool(f.is_stable()),
            "max_pole_radius": float(np.max(np.abs(f.poles()))),
            "pole_margin": self.pole_margin,
            "seed": self.seed,
            "objective": self.objective,
            "method": self.method,
            "target": {"kind": self.target.kind, "order": self.target.order, "tau": self.target.tau,
                       "label": self.target.label()},
            "errors_by_objective": {k: v.to_dict() for k, v in self.errors_by_objective.items()},
            "J_search": self.J_search,
            "max_out_of_band_db": self.max_out_of_band_db,
            "out_of_band_db": self.out_of_band_db,
            "nfev": self.nfev,
            "seconds": self.seconds,
        }


def finish_fit(problem, thetas, *, method, seed, nfev, started):
    """Polish every candidate in ``thetas``, keep the best, build its :class:`FitResult`.

    Shared by GSPO and the reference optimisers, so they differ only in how they find candidates.
    """
    thetas = np.atleast_2d(thetas)
    J_search = float(np.min(problem(thetas)))
    best = None
    for theta in thetas:
        theta, J, n_polish = polish(problem, theta)
        nfev += n_polish
        if best is None or J < best[1]:
            best = (theta, J)
    return fit_result(problem, best[0], method=method, seed=seed, nfev=nfev, started=started, J_search=J_search)


def fit_result(problem, theta, *, method, seed, nfev, started, J_search):
    """The :class:`FitResult` of the point ``theta`` of ``problem`` (its filter, its errors in both views)."""
    filt = problem.filter(theta, label=f"{method} fit of {problem.target.label()} on "
                                       f"{problem.band[0]:g}-{problem.band[1]:g} Hz")
    both = {"fast-rate": problem.errors(filt, hold_aware=False),
            "hold-aware": problem.errors(filt, hold_aware=True)}
    return FitResult(filter=filt, errors=both[problem.objective_name], errors_by_objective=both,
                     seed=seed, objective=problem.objective_name, band=problem.band, target=problem.target,
                     nfev=nfev, seconds=time.perf_counter() - started, method=method,
                     pole_margin=problem.pole_margin, K=problem.K, J_search=J_search,
                     max_out_of_band_db=problem.max_out_of_band_db, out_of_band_db=problem.out_of_band_db(filt),
                     theta=np.asarray(theta, dtype=float))


def fit_multirate(target, band, *, order=1, rate_ratio=2, T=1e-3, seed=0, hold_aware=False, K=K_DEFAULT,
                  pole_margin=None, max_out_of_band_db=None, progress=False, **gspo_options):
    """Fit a multirate filter of order ``n`` to ``target`` on ``band`` with GSPO, then polish.

    Parameters
    ----------
    target : Target
        :func:`integrator`, :func:`differentiator` or :func:`lowpass` from :mod:`.targets`.
    band : (float, float)
        ``(f_lo, f_hi)`` [Hz], ``0 < f_lo < f_hi <= rate_ratio / (2 T)``.
    order : int
        Filter order ``n >= 1`` (numerator ``n + 1`` slow taps, denominator ``m n`` fast taps).
    rate_ratio : int
        ``m >= 2``.
    T : float
        Slow (input) period [s].
    seed : int
        Seed of GSPO; equal seeds give bit-identical results.
    hold_aware : bool
        Fit ``hold * f`` (the response the real multirate system has) instead of the fast-rate LTI ``f``.
    K : int
        Number of log-spaced grid frequencies.
    pole_margin : float, optional
        Every fast-rate pole lies within radius ``1 - pole_margin``, ``0 < pole_margin < 1``. Default:
        :func:`default_pole_margin` (1e-3 up to ``rate_ratio`` = 8).
    max_out_of_band_db : float, optional
        Between the band's top and the fast Nyquist the gain may exceed the target's by this much [dB],
        checked at ``K`` log-spaced points and at the frequency of every pole up there (where a lightly
        damped pair peaks); the squared excess is added to the search's ``J`` (the reported errors stay
        those of the band). Costs about 2x the fit time. ``None``: no limit, as in the paper.
    progress : bool
        Show progress on stderr (:class:`~fracimp_fmu.progress.Progress`, with the time left at most; a
        stalled last swarm run ends sooner).
    **gspo_options
        Passed to :func:`gspo_minimize` (e.g. ``swarm``, ``max_iter``).

    Returns
    -------
    FitResult

    Examples
    --------
    >>> from fracimp_fmu.fractional import integrator
    >>> res = fit_multirate(integrator(0.5), (50, 500))
    >>> round(res.errors.J, 3), res.filter.is_stable()
    (1.683, True)
    """
    started = time.perf_counter()
    problem = FitProblem(target, band, order=order, rate_ratio=rate_ratio, T=T, hold_aware=hold_aware,
                         K=K, pole_margin=pole_margin, max_out_of_band_db=max_out_of_band_db)
    dim = problem.search_bounds.shape[0]
    options = {**GSPO_DEFAULTS, "swarm": 20 * dim, "max_iter": 150 * dim, **gspo_options}
    label = f"fit {target.label()} n={problem.n} on {problem.band[0]:g}-{problem.band[1]:g} Hz"
    with Progress(label, options["max_iter"], unit="iterations", enabled=bool(progress)) as shown:
        user_callback = options.get("callback")

        def callback(nit, nfev, fun, x):
            shown.update(nit, f"J = {fun:.6g}")
            return user_callback(nit, nfev, fun, x) if user_callback is not None else False

        res = gspo_minimize(problem.search, problem.search_bounds, seed=seed, **{**options, "callback": callback})
        method = "gspo" if options["gs_evals"] else "pso"
        result = finish_fit(problem, problem.theta_from_search(res.run_x), method=method, seed=seed,
                            nfev=res.nfev, started=started)
        shown.close(f"{label}: J = {result.errors.J:.6g} ({res.nit} iterations, {len(res.run_fun)} swarm runs, "
                    f"{result.nfev} evaluations, {result.seconds:.2f} s)")
    return result
