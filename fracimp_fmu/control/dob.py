"""Force-sensor-less power assist (paper §IV, Fig. 9): a disturbance observer (DOB) estimates the human
force from the position alone, a model impedance ``P_M`` turns it into a velocity reference, and a
velocity loop of gain ``A`` makes the device follow it.

Law (DESIGN.md §4, Fig. 9)::

    f_hat = Q (P_n^-1 v - F_m),   v_ref = P_M f_hat,   F_m = A (v_ref - v)
    P_n = 1/(M_n s + B_n),  Q = 1/(tau_q s + 1)^q,  P_M = 1/(M_m s + B_m + K_m s^-r_m)

With the nominal model equal to the plant, the human feels ``v/F_h -> Q P_M`` for ``A >> 1`` (Eq. 15).
"""

import math

import numpy as np

from . import core
from .core import (DAMPING_MAX, F_MIN, FIT_ORDER_MAX, FREQ_MAX, MASS_MAX, ORDER_MAX, STIFFNESS_MAX, X_MAX, MultirateCore, Param, Port,
                   TickFilter)
from .program import Program, dot, python_function

__all__ = ["DobPowerAssist", "check_parameters", "needs_fit", "velocity_weights"]

TAU_MAX = 100.0  # s: the slowest Q-filter
A_MAX = 1e12  # N s/m: the analysis takes the high-gain limit (Eq. 14, 15) at A = 1e12
Q_MAX = 10.0  # longest Q chain accepted: more lags are never a sensible Q-filter and only grow the state
# Fit band [Hz] and order: those of the shared fit table (fractional.cache.DEFAULT_BAND / DEFAULT_ORDER, kept
# equal by a test; not imported, so that loading this module needs numpy only).
F_LOW, F_HIGH, ORDER = 1.0, 100.0, 3


def _expm(M):
    """Matrix exponential by scaling and squaring of a Taylor series (numpy only; small, tame matrices)."""
    norm = float(np.max(np.sum(np.abs(M), axis=1))) if M.size else 0.0
    s = 0
    if norm > 0.25:  # the least s with norm / 2^s <= 1/4, exactly (frexp, not a C library's log2)
        mantissa, exponent = math.frexp(norm / 0.25)
        s = exponent - (mantissa == 0.5)
    X = M / math.ldexp(1.0, s)
    E = np.eye(M.shape[0])
    term = np.eye(M.shape[0])
    for k in range(1, 18):  # ||X|| <= 1/4: the remainder is below 1e-25
        term = term @ X / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def _zoh(Ac, Bc, h, average=False):
    """Exact discretisation of ``z' = Ac z + Bc u`` for ``u`` held over ``h`` seconds.

    Returns ``(Phi, Gamma)``; with ``average=True`` also ``(Ia, Ib)`` with
    ``(1/h) int_0^h z dt = Ia z_0 + Ib u`` (the mean of the state over the step). numpy only, no scipy:
    the core must run inside an FMU that ships nothing but numpy.
    """
    Ac = np.atleast_2d(np.asarray(Ac, dtype=float))
    Bc = np.asarray(Bc, dtype=float).reshape(Ac.shape[0], -1)
    n, p = Bc.shape
    Z = np.zeros((n + p, n + p))  # the held input as extra constant states
    Z[:n, :n] = Ac
    Z[:n, n:] = Bc
    # expm([[Z h, I h], [0, 0]]) = [[e^(Z h), int_0^h e^(Z t) dt], [0, I]] (Van Loan)
    big = np.zeros((2 * (n + p), 2 * (n + p)))
    big[: n + p, : n + p] = Z * h
    big[: n + p, n + p :] = np.eye(n + p) * h
    E = _expm(big)
    Phi, Gam = E[:n, :n], E[:n, n : n + p]
    if not average:
        return Phi, Gam
    mean = E[:n, n + p :] / h
    return Phi, Gam, mean[:, :n], mean[:, n : n + p]


def check_parameters(M_n, B_n, A, tau_q, q, M_m, B_m, K_m, r_m, T_in, rate_ratio, f_low, f_high, order):
    """Validate the parameters of :class:`DobPowerAssist`; return them as a dict of floats/ints.

    Each error is a ``ValueError`` naming the parameter and its allowed range; nothing is clamped. The
    band ``(f_low, f_high)`` is checked against the fast Nyquist frequency only when a fractional fit
    uses it (fractional ``q``, or ``K_m > 0`` with fractional ``r_m``).
    """
    p = core.check_parameters(DobPowerAssist.PARAMETERS, M_n=M_n, B_n=B_n, A=A, tau_q=tau_q, q=q, M_m=M_m, B_m=B_m,
                              K_m=K_m, r_m=r_m, T_in=T_in, rate_ratio=rate_ratio, f_low=f_low, f_high=f_high,
                              order=order)
    if not p["f_high"] > p["f_low"]:
        raise ValueError(f"f_high = {p['f_high']!r} Hz is outside the allowed range (f_low, inf) = "
                         f"({p['f_low']:g}, inf) Hz")
    if needs_fit(p):
        if p["rate_ratio"] < 2:
            raise ValueError(f"rate_ratio = {p['rate_ratio']!r} must be an integer >= 2 when q or r_m is "
                             f"fractional (the fractional parts are multirate filters)")
        nyquist = p["rate_ratio"] / (2.0 * p["T_in"])
        if p["f_high"] > nyquist:
            raise ValueError(f"f_high = {p['f_high']!r} Hz is outside the allowed range (f_low, "
                             f"rate_ratio/(2 T_in)] = ({p['f_low']:g}, {nyquist:g}] Hz")
    return p


def _fractional(v):
    return v != round(v)


def velocity_weights(rate_ratio):
    """Weights ``c_p = (2 p + 1 - m) / (2 m)``, ``p = 0 .. m - 1``, of the velocity interpolation.

    At tick phase ``p`` the velocity estimate is ``vbar_k + c_p (vbar_k - vbar_(k-1))`` with
    ``vbar_k = (x_k - x_(k-1)) / T_in``: the linear interpolation, between the midpoints of the last
    two input periods, to ``T_in`` before the middle of the tick (exact for a velocity ramp). They sum
    to zero; for ``m = 1`` the estimate is ``vbar_k``.
    """
    m = int(rate_ratio)
    return (2.0 * np.arange(m) + 1.0 - m) / (2.0 * m)


def needs_fit(p):
    """True when a parameter set needs a fractional fit (fractional ``q``, or ``K_m > 0`` with fractional ``r_m``)."""
    return _fractional(p["q"]) or (p["K_m"] > 0 and _fractional(p["r_m"]))


def _lowpass_fit(phi, tau, band, order, T, rate_ratio):
    """Multirate fit of ``(tau s + 1)^-phi`` (Eq. 16), from the shared fit cache (hold-aware, as the
    integrator fits: the controller holds each input sample for ``rate_ratio`` fast ticks, DESIGN.md §3)."""
    from ..fractional.cache import lowpass_filter

    return lowpass_filter(phi, tau, band, order, T, rate_ratio)


def _integrator_fit(r, band, order, T, rate_ratio):
    """Multirate fit of ``s^-r``, the same one the impedance controller gets (shared fit cache)."""
    from ..fractional.cache import integrator_filter

    return integrator_filter(r, band, order, T, rate_ratio)


def _check_filter(name, filt, T, rate_ratio):
    if filt.rate_ratio != rate_ratio or not np.isclose(filt.T, T, rtol=1e-12):
        raise ValueError(f"{name} runs at T = {filt.T!r} s, rate_ratio = {filt.rate_ratio!r}; the controller "
                         f"needs T = T_in = {T!r} s, rate_ratio = {rate_ratio!r}")
    if not filt.is_stable():
        raise ValueError(f"{name} has a fast-rate pole on or outside the unit circle")
    return filt


class DobPowerAssist(MultirateCore):
    """DOB-based force-sensor-less power assist (paper Fig. 9), position-only sensing.

    Parameters
    ----------
    M_n, B_n : float
        Nominal plant mass [kg] (> 0) and viscosity [N s/m] (>= 0): ``P_n = 1/(M_n s + B_n)``.
    A : float
        Velocity loop gain [N s/m], > 0.
    tau_q : float
        Q-filter time constant [s], > 0.
    q : float
        Q-filter order, real, in [1, 10]: ``Q = 1/(tau_q s + 1)^q`` (Eq. 16).
    M_m, B_m, K_m, r_m : float
        Model impedance ``P_M = 1/(M_m s + B_m + K_m s^-r_m)``: mass [kg] (> 0), viscosity [N s/m]
        (>= 0), fractional stiffness ``K_m`` [N s^(1 - r_m)/m] (>= 0) of order ``r_m`` in [0, 2)
        (``r_m = 0`` adds ``K_m`` to the viscosity, ``r_m = 1`` is a spring).
    T_in : float
        Input (position) sampling period [s].
    rate_ratio : int
        Output ticks per input sample; the fast period is ``T_fast = T_in / rate_ratio``.
    f_low, f_high : float
        Band [Hz] on which the fractional parts of ``Q`` and of ``K_m s^-r_m`` are fitted
        (``f_high`` at most the fast Nyquist frequency ``rate_ratio / (2 T_in)`` when a fit is used).
    order : int
        Order ``n`` of those multirate filters (Eq. 6).
    t0 : float
        Start time [s].
    q_frac_filter, int_filter : MultirateFilter, optional
        Precomputed approximations of ``(tau_q s + 1)^-(q - floor q)`` and ``s^-r_m`` at ``T_in`` and
        ``rate_ratio`` (checked for rate and stability; the Q part is rescaled to unit DC gain).
        Default: from the shared fit cache (:func:`fracimp_fmu.fractional.cache.lowpass_filter`,
        :func:`~fracimp_fmu.fractional.cache.integrator_filter`).

    Notes
    -----
    Blocks, their discretisation and rate (``T_fast = T_in / rate_ratio``; "ZOH" = exact for inputs held
    over the step):

    * **Velocity** ``v``: the backward differences ``vbar_k = (x_k - x_(k-1)) / T_in`` (the exact mean
      velocity over the last input period, i.e. the velocity at its midpoint if it varies linearly),
      interpolated linearly to each fast tick: ``v = vbar_k + c_p (vbar_k - vbar_(k-1))`` at tick phase
      ``p`` with ``c_p = (2 p + 1 - rate_ratio) / (2 rate_ratio)`` (:func:`velocity_weights`; -1/4 and
      +1/4 for ``rate_ratio = 2``), so that ``v`` is the velocity ``T_in`` before the middle of *every*
      tick. The ``c_p`` sum to zero: over an input period the estimate and its mean lag ``T_in`` are
      those of the held difference. Holding ``vbar_k`` over the period instead (a staircase whose lag grows
      from ``T_in/2 + T_fast/2`` to ``3 T_in/2 - T_fast/2`` across the ticks) makes ``F_m = A (v_ref - v)``
      compare a ``v_ref`` that moves every tick with a ``v`` that moves every ``T_in``, and the DOB's
      ``M_n s`` differentiate the staircase: whenever the device accelerates, ``F_m`` and ``F_h_est``
      then carry a ripple at ``1/T_in`` of about ``A T_fast |dv/dt|`` peak to peak (0.47 N and 0.21 N,
      1 kHz, 0.1 s after a 1 N push with the defaults). It is the intra-period shape of the slow assist
      mode ``s = -B_m/M_m`` (the lifted loop's eigenvalue 0.998 per period), so it dies only as the assisted
      motion settles (``M_m/B_m = 0.5 s``), and no retuning of the loop can damp it without changing the
      felt admittance. Interpolated, that mode carries 1/1000 of it (the curvature the linear
      interpolation misses, ``O((T_in B_m/M_m)^2)``): :func:`fracimp_fmu.analysis.dob.ripple_modes`.
      No further filter: ``Q`` low-passes the DOB path and a filter in the velocity loop would only add
      lag. The first sample only primes the estimate (``v = 0`` until the second; the difference before
      the first one counts as 0, as for a device at rest).
    * **Q P_n^-1 and Q**, integer part ``Q_int = (tau_q s + 1)^-floor(q)``: applied to
      ``P_n^-1 v - F_m`` as *one* proper two-input state-space system (``floor(q)`` lags; the ``M_n s``
      of ``P_n^-1`` is absorbed into the first lag, so ``v`` is never differentiated), ZOH at ``T_fast``;
      its output is the exact *mean* over each tick, not the value at its start (the start value
      overstates the ``M_n s`` term by ``T_fast / (2 tau_q)``, which the assistance amplifies about
      ``M_n / M_m`` times: 1 dB of admittance error at 1 Hz with the defaults).
    * **Force into the DOB**: ``F_m`` delayed by ``T_in + T_fast`` (``rate_ratio + 1`` ticks), so that
      the DOB compares ``v`` with the force that produced it: ``v`` stands for the velocity ``T_in``
      before the middle of the tick, and a force computed at a tick acts over the next one (the
      computation delay of one step, as the Jacobi master transfers it when the controller is stepped
      at its fast tick), so the force ``rate_ratio + 1`` ticks back acted over the tick whose middle
      lies ``T_in`` before this one's. Without it the assisted admittance is 2 dB low at 20 Hz; a
      longer controller communication step adds its excess over ``T_fast`` as a mismatch (the lifted
      analysis shows it).
    * **Fractional part of Q** ``(tau_q s + 1)^-(q - floor q)`` (Eq. 16), only for a non-integer ``q``:
      a multirate filter (input every ``T_in``, output every ``T_fast``) fitted on ``(f_low, f_high)``
      (GSPO, hold-aware objective, seed 0; about 2-7 s, once per process), rescaled to unit DC gain so
      that a constant push is estimated exactly. Its input sample is the mean of ``Q_int (...)`` over
      the previous input period (a point sample would bring back the ``M_n s`` error above).
    * **P_M**: ``M_m v_ref' = f_hat - B_m v_ref - K_m s^-r_m v_ref``. ``K_m = 0`` or integer ``r_m``
      (0: damper, 1: spring): ZOH at ``T_fast`` on the held ``f_hat``. Fractional ``r_m``: the mass-damper
      part ZOH at ``T_fast``; ``s^-r_m`` is the multirate filter of
      :func:`fracimp_fmu.fractional.cache.integrator_filter` on ``v_ref`` sampled every ``T_in``, fed back.
      (For ``1 < r_m < 2``, ``1/P_M`` is not positive real and the ideal model can itself be unstable.)
    * **F_m** ``= A (v_ref - v)`` every fast tick.

    Outputs: ``F_m``, ``F_h_est = f_hat`` (the DOB's Q-filtered estimate of the human force), and the
    diagnostics ``v_est``, ``v_ref``. Tick semantics as :class:`MultirateCore`; no direct feedthrough.

    Defaults (nominal model = the default :class:`MotorPlant`, 0.5 kg, 1 N s/m): ``M_m = 0.1 kg,
    B_m = 0.2 N s/m`` assists five-fold (the human feels a fifth of the mass and viscosity below the Q
    corner, 16 Hz); ``A = 100 N s/m`` (velocity loop at about 32 Hz), ``q = 1`` (the most robust order,
    see :mod:`fracimp_fmu.analysis.tradeoff`). Margins of the co-simulated loop (plant step 0.1 ms,
    controller stepped at its fast tick, :func:`fracimp_fmu.analysis.dob.default_report`): stable for a
    true mass from 0.794 to 4.89 M_n and a viscosity down to 0.798 B_n (Eq. 10's small-gain bound:
    +-20.6 % mass, tight on the light side); gain margins +1.96 / -13.8 dB on the motor force (the
    continuous Eq. 11 gives +1.96 dB), modulus margin 0.20, delay margin 3.1 ms. The small margins are
    the price of the assistance (Eq. 10, Fig. 10). After a step push the ripple at ``1/T_in`` (the
    deviation of the ticks from a straight line, :func:`fracimp_fmu.analysis.dob.tick_ripple`) peaks at
    3.7 % of the push in ``F_m`` right at the push and falls below 0.1 % within 50 ms (5 ``tau_q``):
    every mode that carries more dies at least as fast as ``Q``.
    """

    INPUTS = (Port("x", "m", "position (sampled every T_in)", 0.0, -X_MAX, X_MAX),)
    OUTPUTS = (
        Port("F_m", "N", "motor force"),
        Port("F_h_est", "N", "estimated human force (DOB output f_hat, Q-filtered)"),
        Port("v_est", "m/s", "velocity estimated from the position"),
        Port("v_ref", "m/s", "velocity reference from the model impedance P_M"),
    )
    PARAMETERS = (
        Param("M_n", 0.5, "kg", "nominal plant mass", 0.0, MASS_MAX, min_open=True),
        Param("B_n", 1.0, "N.s/m", "nominal plant viscosity", 0.0, DAMPING_MAX),
        Param("A", 100.0, "N.s/m", "velocity loop gain", 0.0, A_MAX, min_open=True),
        Param("tau_q", 0.01, "s", "Q-filter time constant", 0.0, TAU_MAX, min_open=True),
        Param("q", 1.0, "1", "Q-filter order (real)", 1.0, Q_MAX),
        Param("M_m", 0.1, "kg", "model impedance mass", 0.0, MASS_MAX, min_open=True),
        Param("B_m", 0.2, "N.s/m", "model impedance viscosity", 0.0, DAMPING_MAX),
        Param("K_m", 0.0, "N.s^(1-r_m)/m", "model impedance fractional stiffness", 0.0, STIFFNESS_MAX),
        Param("r_m", 0.5, "1", "order of the model stiffness term K_m s^-r_m", 0.0, 2.0, max_open=True),
        *MultirateCore.PARAMETERS,
        Param("f_low", F_LOW, "Hz", "lower edge of the band of the fractional fits", F_MIN, FREQ_MAX, note="< f_high"),
        Param("f_high", F_HIGH, "Hz", "upper edge of the band of the fractional fits", F_MIN, FREQ_MAX,
              note="> f_low, <= rate_ratio/(2 T_in) when a fit uses it"),
        Param("order", ORDER, "1", "order of the multirate filters of the fractional parts", 1, ORDER_MAX, int,
              note=f"<= {FIT_ORDER_MAX} where a filter is fitted"),
    )
    INTEGER_STATE = MultirateCore.INTEGER_STATE | {"primed"}

    def __init__(self, M_n=0.5, B_n=1.0, A=100.0, tau_q=0.01, q=1.0, M_m=0.1, B_m=0.2, K_m=0.0, r_m=0.5,
                 T_in=1e-3, rate_ratio=2, f_low=F_LOW, f_high=F_HIGH, order=ORDER, t0=0.0, *,
                 q_frac_filter=None, int_filter=None):
        p = check_parameters(M_n, B_n, A, tau_q, q, M_m, B_m, K_m, r_m, T_in, rate_ratio, f_low, f_high,
                             order)
        for key, value in p.items():
            setattr(self, key, value)
        h = p["T_in"] / p["rate_ratio"]
        band = (p["f_low"], p["f_high"])
        self._c_v = velocity_weights(p["rate_ratio"]).tolist()  # floats for the tick
        self._build_q(h, band, q_frac_filter)
        self._build_model(h, band, int_filter)
        super().__init__(T_in=p["T_in"], rate_ratio=p["rate_ratio"], t0=t0)
        self._tick = python_function(self.tick_program()).__get__(self)

    def parameters(self):
        """The parameter values by name (those of :attr:`PARAMETERS`)."""
        return {p.name: getattr(self, p.name) for p in self.PARAMETERS}

    def _build_q(self, h, band, q_frac_filter):
        """``Q_int (P_n^-1 v - F_m)`` as one state-space system, plus the fractional part of ``Q``."""
        n = int(np.floor(self.q))
        tau, Mn, Bn = self.tau_q, self.M_n, self.B_n
        # States: w = e_1 - (M_n/tau) v and the lags e_2..e_n; e_j is the output of j lags of 1/(tau s + 1).
        Ac = (np.eye(n, k=-1) - np.eye(n)) / tau
        Bc = np.zeros((n, 2))  # inputs [v, F_m]
        Bc[0] = [(Bn - Mn / tau) / tau, -1.0 / tau]
        if n >= 2:
            Bc[1, 0] = Mn / tau**2  # e_1 = w + (M_n/tau) v feeds e_2
        phi_q, gam_q, Ia, Ib = _zoh(Ac, Bc, h, average=True)
        c = np.zeros(n)
        c[-1] = 1.0
        # Output: the mean over the tick, not the value at its start. The start value weighs the decaying
        # response to each step of v by a left Riemann sum, which overstates the M_n s term by
        # h/(2 tau_q) (2.5 % of M_n with the defaults: the assisted admittance would be 1 dB off at 1 Hz).
        d = c @ Ib + np.array([Mn / tau if n == 1 else 0.0, 0.0])  # biproper only for one lag
        # As floats for the tick (see TickFilter): output (c, d) and step (phi, gamma).
        self._qi_out = ((c @ Ia).tolist(), d.tolist())
        self._qi_step = (phi_q.tolist(), gam_q.tolist())
        phi = self.q - n
        if phi == 0.0:
            self._qf = None
        else:
            filt = q_frac_filter if q_frac_filter is not None else _lowpass_fit(
                phi, tau, band, self.order, self.T_in, self.rate_ratio)
            filt = _check_filter("q_frac_filter", filt, self.T_in, self.rate_ratio)
            # A Q-filter must pass DC exactly, else the estimate of a constant push is off by the fit's
            # gain error; rescaling costs the fit's low-frequency gain error (a fraction of a dB).
            filt = type(filt)(filt.num, filt.den, filt.rate_ratio, filt.T, filt.scale / filt.dc_gain(),
                              label=f"{filt.label} (unit DC gain)")
            self._qf = TickFilter("Qf", filt)
        self.q_frac_filter = self._qf.filter if self._qf is not None else None

    def _build_model(self, h, band, int_filter):
        """``P_M``: exact mass-damper(-spring) part at the fast rate, fractional stiffness as a multirate filter."""
        Mm, Bm, Km, r = self.M_m, self.B_m, self.K_m, self.r_m
        spring = Km > 0 and r == 1.0
        damping = Bm + (Km if r == 0.0 else 0.0)
        if spring:  # states [v_ref, model position]
            Ac = np.array([[-damping / Mm, -Km / Mm], [1.0, 0.0]])
            Bc = np.array([[1.0 / Mm], [0.0]])
        else:
            Ac = np.array([[-damping / Mm]])
            Bc = np.array([[1.0 / Mm]])
        phi_m, gam_m = _zoh(Ac, Bc, h)
        self._pm_step = (phi_m.tolist(), gam_m[:, 0].tolist())  # as floats for the tick
        if Km > 0 and _fractional(r):
            filt = int_filter if int_filter is not None else _integrator_fit(
                r, band, self.order, self.T_in, self.rate_ratio)
            self._int = TickFilter("I", _check_filter("int_filter", filt, self.T_in, self.rate_ratio))
        else:
            self._int = None
        self.int_filter = self._int.filter if self._int is not None else None

    def _init_state(self, state):
        state["primed"] = [0]  # 1 once a first position sample is held
        state["x_prev"] = [0.0]  # last position sample [m]
        state["v"] = [0.0, 0.0]  # mean velocities of the last two input periods [m/s], newest first
        state["qi"] = [0.0] * len(self._qi_step[0])  # Q_int (P_n^-1 v - F_m) states [N]
        state["F_hist"] = [0.0] * (self.rate_ratio + 1)  # last rate_ratio + 1 motor forces [N], newest first
        state["pm"] = [0.0] * len(self._pm_step[0])  # P_M states: v_ref [m/s] (, model position [m])
        if self._qf is not None:
            state["e_mean"] = [0.0, 0.0]  # [running sum of Q_int (...) this input period, mean of the last]
        for f in (self._qf, self._int):
            if f is not None:
                f.init_state(state)

    def tick_program(self):
        """One fast tick as a :class:`~fracimp_fmu.control.program.Program` ``tick(sample, u)`` -> ``[F_m,
        F_h_est, v_est, v_ref]`` (the core runs it; the standalone FMU's C is written from it)."""
        m = self.rate_ratio
        (c, (d_v, d_F)), (phi, gam) = self._qi_out, self._qi_step
        pm_phi, pm_g = self._pm_step
        n, npm = len(phi), len(pm_phi)
        qx, px = [f"qx{i}" for i in range(n)], [f"px{i}" for i in range(npm)]
        consts = {"T_in": self.T_in, "A": self.A, "K_m": self.K_m, "rate_ratio": m, "c_v": self._c_v,
                  "q_c": c, "q_dv": d_v, "q_dF": d_F, "pm_g": pm_g,
                  **{f"q_phi{i}": row for i, row in enumerate(phi)},
                  **{f"q_gam{i}": row for i, row in enumerate(gam)},
                  **{f"pm_phi{i}": row for i, row in enumerate(pm_phi)}}
        states = {"kc": ("k", 1, "int"), "primed": ("primed", 1, "int"), "x_prev": ("x_prev", 1, "float"),
                  "vbar": ("v", 2, "float"), "qi": ("qi", n, "float"), "hist": ("F_hist", m + 1, "float"),
                  "pm": ("pm", npm, "float")}
        body = [
            ("if", "sample", [
                ("=", "vbar[1]", "vbar[0]"),
                ("if", "primed[0]", [("=", "vbar[0]", "(u[0] - x_prev[0]) / T_in")], []),
                ("=", "primed[0]", "1"),
                ("=", "x_prev[0]", "u[0]")], []),
            # The velocity T_in before the middle of this tick (linear interpolation of the period means):
            # the same lag at every tick, so v moves as smoothly as v_ref does (no ripple at 1/T_in).
            ("=", "v_new", "vbar[0]"), ("=", "v_old", "vbar[1]"),
            ("=", "v", "v_new + c_v[kc[0] % rate_ratio] * (v_new - v_old)"),
            ("=", "v_ref", "pm[0]"),
            ("=", "F_m", "A * (v_ref - v)"),
            # The DOB compares v with the force that caused it: v (a difference over the last input period,
            # then held) lags the tick by T_in on average, and a force acts from the tick after the one that
            # computed it, so the force enters delayed by T_in + T_fast.
            ("=", "F_old", "hist[rate_ratio]"), ("shift", "hist", "F_m"),
            *[("=", qx[i], f"qi[{i}]") for i in range(n)],
            # mean of Q_int (P_n^-1 v - F_m) over this tick
            ("=", "e", f"{dot([f'q_c[{i}]' for i in range(n)], qx)} + (q_dv * v + q_dF * F_old)"),
            *[("=", f"qi[{i}]", f"{dot([f'q_phi{i}[{j}]' for j in range(n)], qx)} + "
                                f"(q_gam{i}[0] * v + q_gam{i}[1] * F_old)") for i in range(n)],
        ]
        if self._qf is None:
            body.append(("=", "f_hat", "e"))
        else:
            states["acc"] = ("e_mean", 2, "float")
            states.update(self._qf.states())
            consts.update(self._qf.consts())
            body += [("if", "sample", [("=", "acc[1]", "acc[0] / rate_ratio"), ("=", "acc[0]", "0.0")], []),
                     ("=", "acc[0]", "acc[0] + e"),
                     *self._qf.statements("sample", "acc[1]", "f_hat")]
        if self._int is None:
            body.append(("=", "drive", "f_hat"))
        else:
            states.update(self._int.states())
            consts.update(self._int.consts())
            body += [*self._int.statements("sample", "v_ref", "y_int"), ("=", "drive", "f_hat - (K_m * y_int)")]
        body += [*[("=", px[i], f"pm[{i}]") for i in range(npm)],
                 *[("=", f"pm[{i}]", f"{dot([f'pm_phi{i}[{j}]' for j in range(npm)], px)} + pm_g[{i}] * drive")
                   for i in range(npm)]]
        return Program("tick", ("sample", "u"), states, body, ["F_m", "f_hat", "v", "v_ref"], consts)
