"""Felt impedance, stability and margins of the fractional impedance loop (paper Eq. 9, Fig. 5/6).

Two predictions of ``Z = F_h / v``: the continuous Eq. 9 and the exact sampled-data one, which rebuilds
the loop from the controller's coefficients with :mod:`.lifted` (input sampling at ``T_in``, derivative
filter, multirate filter on held samples, fast output ticks, the master's Jacobi transfer and the
ZOH plant at ``h_plant``). A simulation or co-simulation measures ``Z`` with
:func:`~.lifted.measure_response` (``measure_response(t, v, F_h, f)``) and must match the latter.
"""

import numpy as np

from ..control.impedance import FractionalImpedance, derivative_filter
from ..control.plant import MotorPlant
from .lifted import PeriodicSystem, Stability, TickSystem, jacobi_loop, loop_margins, stability_of

__all__ = ["H_PLANT", "Stability", "controller_ticks", "default_margins", "impedance_continuous",
           "impedance_discrete", "impedance_loop", "margins", "return_ratio", "stability", "velocity_stability"]

H_PLANT = 1e-4  # [s] plant step of the reference loop (simulate_loop's default)


def impedance_continuous(f_hz, M, B, M_d, B_d, K_d, r):
    """Eq. 9: ``Z(j w) = (M + M_d) j w + (B + B_d) + K_d (j w)^-r`` [N s/m] (ideal ``J_n = M``, ``B_n = B``).

    Examples
    --------
    >>> z = impedance_continuous(1 / (2 * np.pi), M=0.5, B=1.0, M_d=0.0, B_d=0.0, K_d=2.0, r=1.0)
    >>> complex(np.round(z, 12))  # w = 1 rad/s: 0.5 j + 1 + 2/j
    (1-1.5j)
    """
    s = 1j * 2 * np.pi * np.asarray(f_hz, dtype=float)
    return (M + M_d) * s + (B + B_d) + K_d * s ** (-float(r))


REFERENCES = ("v_ref", "x_ref")


def controller_ticks(ctrl, reference="v_ref"):
    """The controller as a :class:`~.lifted.TickSystem`: input ``[x, v_ref]`` (held), output ``[F_m, v_est]``.

    Built from the transfer functions of the blocks (independent of the core's tick code): Tustin
    integrator ``(T/2)(1 + z^-1)/(1 - z^-1)`` from ``v_ref`` to ``x_ref``, the derivative bank
    ``s H, s^2 H`` on ``e_x = x_ref - x`` and on ``x_ref``, gains, and ``K_d`` times the multirate filter on
    ``e_v``. With ``reference="x_ref"`` the second input is ``x_ref`` [m] itself and the integrator is left
    out: it is the reference generator, outside the feedback loop (no signal of the loop enters it).
    """
    if reference not in REFERENCES:
        raise ValueError(f"reference = {reference!r} must be one of {', '.join(REFERENCES)}")
    m, T = ctrl.rate_ratio, ctrl.T_in
    num, den = derivative_filter(ctrl.f_d, T)
    deriv = TickSystem.from_tf(num[1:], den, m)  # -> [s H, s^2 H]
    if reference == "v_ref":
        integ = TickSystem.from_tf([0.5 * T, 0.5 * T], [1.0, -1.0], m)
    else:
        integ = TickSystem.gain([[1.0]], m)
    # [x, v_ref] -> [x, x_ref] -> [e_x, x_ref, e_x]
    sys = TickSystem.gain([[1.0]], m).stack(integ)
    sys = sys.series(TickSystem.gain([[-1.0, 1.0], [0.0, 1.0], [-1.0, 1.0]], m))
    # -> [e_v, e_a, v_r, a_r, e_x]
    sys = sys.series(deriv.stack(deriv, TickSystem.gain([[1.0]], m)))
    k_spring = ctrl.K_d if ctrl.r == 1.0 else 0.0
    k_damp = ctrl.K_d if ctrl.r == 0.0 else 0.0
    # -> [e_v (to I_r), F_slow, v_est]
    G = [[1.0, 0, 0, 0, 0],
         [ctrl.B_d + k_damp, ctrl.M_d, ctrl.B_n, ctrl.J_n, k_spring],
         [-1.0, 0, 1.0, 0, 0]]
    sys = sys.series(TickSystem.gain(G, m))
    if ctrl.fractional:
        frac = TickSystem.multirate(ctrl.filter, gain=ctrl.K_d)
    else:
        frac = TickSystem.gain([[0.0]], m)
    sys = sys.series(frac.stack(TickSystem.gain(np.eye(2), m)))
    return sys.series(TickSystem.gain([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]], m))


def impedance_loop(ctrl, plant, h_plant=H_PLANT, h_ctrl=None, loop_gain=1.0, break_loop=False,
                   reference="v_ref"):
    """The sampled-data loop of ``ctrl`` and ``plant`` as a :class:`~.lifted.PeriodicSystem`.

    Inputs ``[F_h, v_ref, d]`` (``d`` adds to the force at the plant input), outputs ``[x, v, F_m]``
    where ``F_m`` is the controller output the plant feels in that step (published at the end of the
    controller step that computed it, DESIGN.md §6). ``break_loop=True`` cuts the controller's action on
    the plant (``loop_gain = 0``) for the open-loop response from ``d``. ``h_ctrl`` defaults to the
    controller's fast tick, as in :func:`~fracimp_fmu.control.simulate_loop`. ``reference="x_ref"``
    replaces the input ``v_ref`` by ``x_ref`` [m] (see :func:`controller_ticks`): the loop without its
    reference generator, whose eigenvalues are those of the feedback loop.
    """
    M, B = plant.M, plant.B
    return jacobi_loop(
        [[0.0, 1.0], [0.0, -B / M]], [[0.0], [1.0 / M]], controller_ticks(ctrl, reference),
        T_in=ctrl.T_in, h_plant=h_plant, h_ctrl=ctrl.fast_period if h_ctrl is None else h_ctrl,
        sense_x=[[1.0, 0.0], [0.0, 0.0]], sense_w=[[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        act_y=[[1.0, 0.0]], act_w=[[1.0, 0.0, 1.0]],
        out_x=[[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]], out_y=[[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]],
        loop_gain=0.0 if break_loop else loop_gain,
    )


def impedance_discrete(f_hz, ctrl, plant, h_plant=H_PLANT, h_ctrl=None):
    """Sampled-data prediction of the felt impedance ``Z = F_h / v`` [N s/m] at ``f_hz``.

    ``F_h`` and ``v`` are the plant-grid signals of the loop (``F_h`` held over each plant step, ``v`` the
    plant velocity at the step starts); ``Z`` is the ratio of their ``e^(j w t)`` components in steady
    state, i.e. what :func:`~.lifted.measure_response` measures from a simulation.
    """
    H = impedance_loop(ctrl, plant, h_plant, h_ctrl).harmonic_response(f_hz)
    return 1.0 / H[:, 1, 0]


def stability(ctrl, plant, h_plant=H_PLANT, h_ctrl=None):
    """Eigenvalues of the lifted loop; modes seen in ``x``, ``v`` or ``F_m`` must lie inside the unit circle.

    The reference generator is left out by construction (the loop driven by ``x_ref``, see
    :func:`controller_ticks`): its Tustin integrator ``v_ref -> x_ref`` has the eigenvalue 1 whatever
    the loop, and with a spring (``r = 1``) ``x`` follows ``x_ref``, so that mode *is* seen in ``x``; it
    is an open-loop block ahead of the loop (the loop's state never enters it), and the eigenvalues of
    the whole loop are those returned here plus that 1. The position of a loop without spring
    (``r != 1``) is seen in ``x`` and has the eigenvalue 1 (it drifts under a constant force, like a
    damper), so such a loop is reported with ``spectral_radius = 1``; use :func:`velocity_stability`
    for the force/velocity dynamics.
    """
    return stability_of(impedance_loop(ctrl, plant, h_plant, h_ctrl, reference="x_ref"))


def _velocity_loop(ctrl, plant, h_plant, h_ctrl, loop_gain=1.0):
    """The feedback loop (driven by ``x_ref``) with outputs ``[v, F_m]``: the position offset (an
    equilibrium) is then unobserved."""
    sys = impedance_loop(ctrl, plant, h_plant, h_ctrl, loop_gain, reference="x_ref")
    return PeriodicSystem(sys.A, sys.B, sys.C[:, 1:], sys.D[:, 1:], sys.h)


def velocity_stability(ctrl, plant, h_plant=H_PLANT, h_ctrl=None):
    """Like :func:`stability` but for the modes seen in ``v`` or ``F_m`` (a damper's drift excluded)."""
    return stability_of(_velocity_loop(ctrl, plant, h_plant, h_ctrl))


def return_ratio(f_hz, ctrl, plant, h_plant=H_PLANT, h_ctrl=None):
    """Harmonic return ratio ``L(j w)`` of the loop broken at the plant input (closed loop ``1 + L = 0``)."""
    H = impedance_loop(ctrl, plant, h_plant, h_ctrl, break_loop=True).harmonic_response(f_hz)
    return -H[:, 2, 2]


def margins(ctrl, plant, h_plant=H_PLANT, h_ctrl=None, f_grid=None):
    """Gain, phase, delay and modulus margins of the loop broken at the plant input (:func:`.lifted.loop_margins`).

    The exact gain margins scale the controller's force; stability there is that of the velocity and
    force (:func:`velocity_stability`). The harmonic readings take the fundamental only, which above the
    input Nyquist ``1/(2 T_in)`` is not the whole story of a multirate loop, and a fit with a lightly
    damped fast-rate pole pair has a narrow peak there that may fall between grid points; trust
    ``gain_margin_db`` when ``f_phase_cross`` lies above ``1/(2 T_in)``.
    """
    if f_grid is None:
        f_grid = np.logspace(-1, np.log10(0.999 * ctrl.rate_ratio / (2 * ctrl.T_in)), 600)
    return loop_margins(lambda f: return_ratio(f, ctrl, plant, h_plant, h_ctrl),
                        lambda k: _velocity_loop(ctrl, plant, h_plant, h_ctrl, k), f_grid)


def default_margins():
    """Margins of the default controller on the default plant (the numbers the docs quote)."""
    return margins(FractionalImpedance(), MotorPlant())
