"""Tick semantics of a multirate controller (DESIGN.md §5), independent of FMI.

Internal ticks lie on ``t_k = t0 + k T_in / rate_ratio`` with an integer ``k`` counted from the start
time (never an accumulated float). A step over ``[t, t + h)`` runs the ticks with ``t <= t_k < t + h``;
a tick with ``k % rate_ratio == 0`` lies on the ``T_in`` grid and samples the inputs; outputs are those
of the last tick run, held until the next one.
"""

import math

__all__ = ["TICK_TOL", "tick_index", "ticks_in"]

# Master times carry float jitter (fmpy moves times by an ulp); a tick within this fraction of a fast
# period of a communication point belongs to it.
TICK_TOL = 1e-6


def tick_index(t, t0, fast_period):
    """Smallest ``k`` with ``t0 + k fast_period >= t`` (up to :data:`TICK_TOL`)."""
    return math.ceil((t - t0) / fast_period - TICK_TOL)


def ticks_in(t, h, t0, fast_period):
    """``range`` of the tick indices ``k`` with ``t <= t_k < t + h``."""
    return range(tick_index(t, t0, fast_period), tick_index(t + h, t0, fast_period))
