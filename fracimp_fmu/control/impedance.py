"""Fractional-order impedance controller core (paper §III, Fig. 5/6, Eq. 9), plain Python and numpy.

``F_m = (J_n s + B_n) v_ref + C(s) (v_ref - v)`` with ``C(s) = M_d s + B_d + K_d I_r(s)``; the velocity is
estimated from the sampled position only. On the plant ``M v' = F_m + F_h - B v`` with ``J_n = M``,
``B_n = B`` and ``v_ref = 0`` the human feels ``Z(s) = (M + M_d) s + (B + B_d) + K_d s^-r`` (Eq. 9).
"""

import math

import numpy as np

from ..param_checks import in_range
from ..fractional import cache
from ..fractional.metrics import check_band
from ..fractional.multirate import MultirateFilter
from .core import (DAMPING_MAX, F_MIN, FIT_ORDER_MAX, FREQ_MAX, MASS_MAX, ORDER_MAX, STIFFNESS_MAX, V_MAX, X_MAX, MultirateCore,
                   Param, Port, TickFilter, check_parameters)
from .maths import fracimp_tan
from .program import Program, python_function

__all__ = ["FractionalImpedance", "derivative_filter", "METHODS", "DERIVATIVE_ZETA"]

METHODS = ("multirate", "cfe", "crone", "gl")
DERIVATIVE_ZETA = 1.0 / math.sqrt(2.0)  # Butterworth: flattest magnitude for the least phase lag
GL_MAX_MEMORY = 20000


def derivative_filter(f_d, T):
    """Tustin filters ``H, s H, s^2 H`` of the low-pass ``H = w^2 / (s^2 + 2 zeta w s + w^2)``.

    ``H`` is a second-order Butterworth low-pass (``zeta = 1/sqrt(2)``) with its cut-off pre-warped so
    that the digital filter has its -3 dB point exactly at ``f_d``; ``s`` is Tustin's
    ``(2/T)(1 - z^-1)/(1 + z^-1)``, which has no phase error, so the estimates lag only by ``H``.

    Parameters
    ----------
    f_d : float
        Cut-off [Hz], ``0 < f_d < 1/(2 T)``.
    T : float
        Sampling period [s].

    Returns
    -------
    num : ndarray, shape (3, 3)
        Rows: numerators of ``H``, ``s H`` [1/s], ``s^2 H`` [1/s^2], ascending powers of ``z^-1``.
    den : ndarray, shape (3,)
        Common monic denominator.
    """
    c = 2.0 / T
    w = c * fracimp_tan(math.pi * f_d * T)  # pre-warp: the analogue cut-off that maps onto f_d
    a = np.array([c * c + 2 * DERIVATIVE_ZETA * w * c + w * w, 2 * (w * w - c * c),
                  c * c - 2 * DERIVATIVE_ZETA * w * c + w * w])
    num = w * w * np.array([[1.0, 2.0, 1.0], [c, 0.0, -c], [c * c, -2 * c * c, c * c]])
    return num / a[0], a / a[0]


class _Biquad:
    """Direct-form-II realisation of the derivative rows ``s H``, ``s^2 H`` of :func:`derivative_filter`,
    memory in a core's state dict; :meth:`statements` give ``(s H u, s^2 H u)`` after the sample ``u``."""

    COEFFICIENTS = ("d_a1", "d_a2", "d_v0", "d_v1", "d_v2", "d_c0", "d_c1", "d_c2", "d_dc")

    def __init__(self, name, num, den):
        self.key, self.num, self.a = name, num, den[1:]
        self._dc = 1.0 + float(self.a.sum())  # A(1): the memory of a constant input u0 is u0 / A(1)

    def consts(self):
        """The coefficients by name (:data:`COEFFICIENTS`: denominator tail, the rows ``s H`` and
        ``s^2 H`` of the numerator, ``A(1)``); every bank of the same filter shares them."""
        values = [float(self.a[0]), float(self.a[1]), *np.asarray(self.num, dtype=float)[1:].ravel().tolist(),
                  self._dc]
        return dict(zip(self.COEFFICIENTS, values))

    @staticmethod
    def statements(alias, u, v, a):
        """After the sample ``u``: ``v = s H u``, ``a = s^2 H u`` (locals), memory ``alias`` ``[w1, w2]``."""
        return [("=", "w1", f"{alias}[0]"), ("=", "w2", f"{alias}[1]"),
                ("=", "w", f"{u} - (d_a1 * w1 + d_a2 * w2)"),
                ("=", f"{alias}[0]", "w"), ("=", f"{alias}[1]", "w1"),
                ("=", v, "d_v0 * w + (d_v1 * w1 + d_v2 * w2)"),
                ("=", a, "d_c0 * w + (d_c1 * w1 + d_c2 * w2)")]

    def init_state(self, state, u0=0.0):
        # Memory at the steady state of a constant input u0 (bumpless start at any position).
        state[self.key] = [u0 / self._dc] * 2


def _as_multirate(filt, m):
    """A single-rate filter at ``T`` as an equivalent multirate filter: denominator in fast delays.

    ``D(z^-1) = D(x^m)``: each of the ``m`` fast phases then runs the same recursion on the same samples,
    so every fast output equals the slow one (held), exactly as the single-rate filter.
    """
    if filt.rate_ratio == m:
        return filt
    if filt.rate_ratio != 1:
        raise ValueError(f"filter rate_ratio {filt.rate_ratio} cannot be run at rate_ratio {m}")
    n = filt.num.size - 1
    den = np.zeros(m * n + 1)
    den[: m * (filt.den.size - 1) + 1 : m] = filt.den
    return MultirateFilter(filt.num, den, rate_ratio=m, T=filt.T, scale=filt.scale, label=filt.label)


def _baseline_filter(method, r, band, order, T, m):
    """1/s^r from the paper's baselines (§II-A), single-rate filters embedded at rate ratio ``m``."""
    from ..fractional.targets import integrator

    if method == "gl":
        from ..fractional.gl import grunwald_letnikov

        # Memory long enough to reach the band's lower edge (the short-memory principle).
        L = min(GL_MAX_MEMORY, math.ceil(1.0 / (band[0] * T)))
        return _as_multirate(grunwald_letnikov(integrator(r), L, T), m)
    if not 0 < r < 1:
        raise ValueError(f"r = {r!r}: method = {method!r} needs 0 < r < 1 (use 'multirate' or 'gl')")
    if method == "cfe":
        from ..fractional.cfe import tustin_cfe

        return _as_multirate(tustin_cfe(integrator(r), order, T), m)
    try:
        from ..fractional.crone import crone
    except ImportError as err:  # its Tustin step uses scipy.signal
        raise ValueError(f"method = 'crone' needs {err.name or 'scipy'}, which is not installed") from None

    f_c = math.sqrt(band[0] * band[1])  # exact at the band centre, where the gain was matched
    return _as_multirate(crone(integrator(r), band, order).discretise(T, min(f_c, 0.45 / T)), m)


class FractionalImpedance(MultirateCore):
    """Position-feedback impedance controller with a fractional stiffness ``K_d s^-r`` (Eq. 9).

    Blocks and rates (input sampled every ``T_in``, output every ``T_in / rate_ratio``):

    * input tick (every ``T_in``): sample ``x`` and ``v_ref``; integrate ``x_ref += T_in (v_ref +
      v_ref_prev)/2`` (Tustin; anchored at the first sample of ``x``, so the start is bumpless);
      position error ``e_x = x_ref - x``;
    * velocity and acceleration from ``e_x`` (and ``x_ref`` for the feedforward) by :func:`derivative_filter`:
      ``s H`` and ``s^2 H`` with a Butterworth ``H`` of cut-off ``f_d``, Tustin, pre-warped. So
      ``e_v = s H e_x`` estimates ``v_ref - v`` and ``M_d s`` is realised as ``M_d s^2 H e_x``;
      diagnostic output ``v_est = s H x``;
    * ``F_slow = J_n s^2 H x_ref + B_n s H x_ref + M_d s^2 H e_x + B_d e_v (+ K_d e_x if r = 1,
      + K_d e_v if r = 0)``, held until the next input tick;
    * fast tick (every ``T_in / rate_ratio``): ``F_m = F_slow + K_d I_r e_v`` with ``I_r`` the multirate
      filter of ``1/s^r`` (its numerator uses the held ``e_v`` samples, its denominator recurses at the
      fast rate). ``r = 1`` is the exact integrator (``I_1 v = x``: a spring on ``e_x``, no filter lag),
      ``r = 0`` is ``I_0 = 1`` (a damper).

    The output of a tick depends on the input sampled at that tick (no extra delay inside the core); the
    master publishes a step's outputs at its end, so the output of the step from ``t`` reaches the plant
    from ``t + h_ctrl`` on, a computation delay of one controller step (see
    :func:`~fracimp_fmu.control.simulate_loop`). With the input held over ``T_in`` the loop's delay is
    ``T_in / 2 + h_ctrl`` at low frequency (1 ms at the defaults, ``h_ctrl`` = the fast tick).

    Parameters
    ----------
    M_d, B_d, K_d : float
        Added mass [kg], damping [N s/m] and fractional stiffness [N s^(1-r)/m] (``>= 0``).
    r : float
        Order of the stiffness, ``0 <= r < 2``.
    J_n, B_n : float
        Nominal plant mass [kg] and viscosity [N s/m] of the feedforward (``>= 0``); default: the
        default :class:`~fracimp_fmu.control.MotorPlant` (0.5 kg, 1 N s/m).
    f_d : float
        Cut-off of the derivative filter [Hz], ``0 < f_d < 1/(2 T_in)``.
    f_low, f_high : float
        Band of the ``1/s^r`` approximation [Hz], ``0 < f_low < f_high <= rate_ratio / (2 T_in)``.
    order : int
        Filter order ``n`` (Eq. 6); for ``cfe`` the CFE degree, for ``crone`` the number of cells.
    method : {'multirate', 'cfe', 'crone', 'gl'}
        Approximation of ``1/s^r``: the paper's multirate filter fitted by GSPO (cached, see
        :func:`~fracimp_fmu.fractional.cache.integrator_filter`), or a single-rate baseline: Tustin CFE
        (degree ``order``), CRONE/Oustaloup (``order`` cells on the band, Tustin pre-warped at its
        centre) and Grünwald–Letnikov (memory ``1/(f_low T_in)`` samples, at most 20000; ``order``
        unused). ``cfe`` and ``crone`` need ``0 < r < 1``.
    T_in : float
        Input sampling period [s].
    rate_ratio : int
        Output ticks per input sample (``>= 2`` when a multirate fit is needed).
    t0 : float
        Start time [s] of the tick grid.

    Notes
    -----
    Defaults (a stable, visibly fractional demo on the default plant M = 0.5 kg, B = 1 N s/m): ``r = 0.5``,
    ``K_d = 1200 N s^0.5/m`` (``|K_d (j w)^-0.5| = 107 N s/m`` at 20 Hz, 339 at 2 Hz), ``B_d = 30 N s/m``,
    ``M_d = 0``, ``f_d = 250 Hz``, fit band 1-100 Hz, order 3, hold-aware fit (max error 0.54 dB, 0.52 deg).
    The ``K_d s^-r`` term is the largest part of ``Z`` over 2-20 Hz (at least 1.5 times
    ``|M s + B + B_d|``): the phase of the felt ``Z`` is -42 to -19 deg there (Eq. 9: -41 to -7, the mass
    catching up at 20 Hz), between a damper's ~0 and a spring's -90. Margins of the loop broken at the
    plant input (:func:`fracimp_fmu.analysis.impedance.margins`, controller stepped at its fast tick):
    gain margin 12.6 dB (exact, lifted eigenvalues; stable down to zero gain), phase margin 38.3 deg at
    34 Hz, delay margin 3.1 ms, modulus margin 0.57; stepped every 1 ms (a computation delay of 1 ms)
    10.6 dB, 34.4 deg, 0.51. A larger ``K_d`` costs these margins. To compare orders at equal
    strength scale ``K_d = K_0 (2 pi 20 Hz)^r``: with ``K_0 = 150 N s/m`` the damper (``r = 0``) has
    7.6 dB / 55 deg, the spring (``r = 1``, 18850 N/m, a 31 Hz resonance with damping ratio 0.16)
    14.1 dB / 6 deg (raise ``B_d`` to 120 N s/m for 36 deg).
    ``K_d`` has the unit N s^(1-r)/m, which depends on ``r``: N s/m for a damper, N/m for a spring.
    """

    INPUTS = (Port("x", "m", "position of the device (sampled every T_in)", 0.0, -X_MAX, X_MAX),
              Port("v_ref", "m/s", "velocity reference", 0.0, -V_MAX, V_MAX))
    OUTPUTS = (Port("F_m", "N", "motor force"),
               Port("v_est", "m/s", "velocity estimated from the sampled position (s H x)"))
    PARAMETERS = (
        Param("M_d", 0.0, "kg", "added (desired) mass of the felt impedance", 0.0, MASS_MAX),
        Param("B_d", 30.0, "N.s/m", "added (desired) damping", 0.0, DAMPING_MAX),
        Param("K_d", 1200.0, "N.s^(1-r)/m", "fractional stiffness: K_d s^-r of the felt impedance", 0.0, STIFFNESS_MAX),
        Param("r", 0.5, "1", "order of the fractional stiffness (0 damper, 1 spring)", 0.0, 2.0, max_open=True),
        Param("J_n", 0.5, "kg", "nominal plant mass (feedforward of v_ref)", 0.0, MASS_MAX),
        Param("B_n", 1.0, "N.s/m", "nominal plant viscosity (feedforward of v_ref)", 0.0, DAMPING_MAX),
        Param("f_d", 250.0, "Hz", "cut-off of the velocity/acceleration estimate", 0.0, FREQ_MAX, min_open=True,
              note="< 1/(2 T_in)"),
        Param("f_low", cache.DEFAULT_BAND[0], "Hz", "lower edge of the 1/s^r approximation band", F_MIN, FREQ_MAX,
              note="< f_high"),
        Param("f_high", cache.DEFAULT_BAND[1], "Hz", "upper edge of the 1/s^r approximation band", F_MIN, FREQ_MAX,
              note="> f_low, <= rate_ratio/(2 T_in)"),
        Param("order", cache.DEFAULT_ORDER, "1", "order of the 1/s^r filter", 1, ORDER_MAX, int,
              note=f"<= {FIT_ORDER_MAX} for method = multirate"),
        Param("method", "multirate", "", "approximation of 1/s^r: multirate, cfe, crone or gl", type=str,
              choices=METHODS),
    ) + MultirateCore.PARAMETERS

    def __init__(self, M_d=0.0, B_d=30.0, K_d=1200.0, r=0.5, J_n=0.5, B_n=1.0, f_d=250.0,
                 f_low=cache.DEFAULT_BAND[0], f_high=cache.DEFAULT_BAND[1], order=cache.DEFAULT_ORDER,
                 method="multirate", T_in=1e-3, rate_ratio=2, t0=0.0):
        p = check_parameters(self.PARAMETERS, M_d=M_d, B_d=B_d, K_d=K_d, r=r, J_n=J_n, B_n=B_n, f_d=f_d,
                             f_low=f_low, f_high=f_high, order=order, method=method, T_in=T_in,
                             rate_ratio=rate_ratio)
        self.M_d, self.B_d, self.K_d, self.r, self.J_n, self.B_n = (p[k] for k in ("M_d", "B_d", "K_d", "r", "J_n",
                                                                                   "B_n"))
        T_in, m = p["T_in"], p["rate_ratio"]
        self.f_d = in_range("f_d", f_d, 0.0, 0.5 / T_in)
        try:
            self.f_low, self.f_high = check_band((f_low, f_high), T_in, m)
        except ValueError as err:
            raise ValueError(f"f_low = {f_low!r} Hz, f_high = {f_high!r} Hz: {err}") from None
        self.order = p["order"]
        self.method = method
        self.fractional = self.r not in (0.0, 1.0)
        self.filter = self._integrator(T_in, m) if self.fractional else None
        if self.filter is not None and not self.filter.is_stable():
            raise ValueError(f"the {method} approximation of s^-{self.r:g} has a pole on or outside the "
                             f"unit circle: choose another band, order or method")
        self.deriv_num, self.deriv_den = derivative_filter(self.f_d, T_in)
        self._de = _Biquad("deriv.e", self.deriv_num, self.deriv_den)
        self._dr = _Biquad("deriv.ref", self.deriv_num, self.deriv_den)
        self._Ir = TickFilter("I_r", self.filter) if self.fractional else None
        super().__init__(T_in=T_in, rate_ratio=m, t0=t0)
        self._tick = python_function(self.tick_program()).__get__(self)

    def _integrator(self, T, m):
        band = (self.f_low, self.f_high)
        if self.method == "multirate":
            if m < 2:
                raise ValueError(f"rate_ratio = {m} must be >= 2 for method = 'multirate' with r = {self.r:g}")
            return cache.integrator_filter(self.r, band, self.order, T, m)
        return _baseline_filter(self.method, self.r, band, self.order, T, m)

    def parameters(self):
        """The parameter values by name (those of :attr:`PARAMETERS`)."""
        return {p.name: getattr(self, p.name) for p in self.PARAMETERS}

    def _init_state(self, state):
        state["xref"] = [0.0, 0.0]  # [x_ref, v_ref at the previous input tick]
        state["hold"] = [0.0, 0.0, 0.0]  # [F_slow, v_est, e_v] held between input ticks
        self._de.init_state(state)
        self._dr.init_state(state)
        if self._Ir is not None:
            self._Ir.init_state(state)

    def tick_program(self):
        """One fast tick as a :class:`~fracimp_fmu.control.program.Program` ``tick(sample, u)`` -> ``[F_m,
        v_est]`` (the core runs it; the standalone FMU's C is written from it)."""
        on_sample = [
            ("=", "x", "u[0]"), ("=", "v_ref", "u[1]"),
            # anchor the reference at the first sample: no initial spring force; else Tustin integral of v_ref
            ("if", "kc[0] == 0", [("=", "xr[0]", "x"), ("=", "dr[0]", "x / d_dc"), ("=", "dr[1]", "x / d_dc")],
             [("=", "xr[0]", "xr[0] + 0.5 * T_in * (v_ref + xr[1])")]),
            ("=", "xr[1]", "v_ref"),
            ("=", "e_x", "xr[0] - x"),
            *_Biquad.statements("de", "e_x", "e_v", "e_a"),
            *_Biquad.statements("dr", "xr[0]", "v_r", "a_r"),
            ("=", "F", "J_n * a_r + B_n * v_r + M_d * e_a + B_d * e_v"),  # (J_n s + B_n) v_ref + ...
        ]
        if not self.fractional:  # exact I_1: K_d (x_ref - x); I_0 = 1 (r is read at run time in C)
            on_sample.append(("if", "r == 1.0", [("=", "F", "F + K_d * e_x")], [("=", "F", "F + K_d * e_v")]))
        on_sample += [("=", "hold[0]", "F"), ("=", "hold[1]", "v_r - e_v"), ("=", "hold[2]", "e_v")]
        body = [("if", "sample", on_sample, []),
                ("=", "F", "hold[0]"), ("=", "v_est", "hold[1]"), ("=", "e_v", "hold[2]")]
        states = {"kc": ("k", 1, "int"), "xr": ("xref", 2, "float"), "hold": ("hold", 3, "float"),
                  "de": ("deriv.e", 2, "float"), "dr": ("deriv.ref", 2, "float")}
        consts = {"T_in": self.T_in, "J_n": self.J_n, "B_n": self.B_n, "M_d": self.M_d, "B_d": self.B_d,
                  "K_d": self.K_d, "r": self.r, **self._de.consts()}
        if self._Ir is not None:  # Eq. 9: K_d I_r (v_ref - v), fast rate
            body += [*self._Ir.statements("sample", "e_v", "i_r"), ("=", "F", "F + K_d * i_r")]
            states.update(self._Ir.states())
            consts.update(self._Ir.consts())
        return Program("tick", ("sample", "u"), states, body, ["F", "v_est"], consts)
