"""Transfer functions, stability and margins of the loops (Eq. 9, 11-15), and the shared sampled-data model."""

from .impedance import (Stability, controller_ticks, default_margins, impedance_continuous, impedance_discrete,
                        impedance_loop, margins, return_ratio, stability, velocity_stability)
from .lifted import (Margins, PeriodicSystem, TickSystem, bin_frequencies, gain_margin_exact, jacobi_loop,
                     loop_margins, measure_response, tf_to_ss, zoh)

__all__ = [
    "Margins", "PeriodicSystem", "Stability", "TickSystem", "bin_frequencies", "controller_ticks", "default_margins",
    "gain_margin_exact", "impedance_continuous", "impedance_discrete", "impedance_loop", "jacobi_loop",
    "loop_margins", "margins", "measure_response", "return_ratio", "stability", "tf_to_ss",
    "velocity_stability", "zoh",
]
from . import dob, tradeoff  # noqa: E402  DOB power assist (§IV, Eq. 10-16) and the Fig. 10 trade-off
__all__ += ["dob", "tradeoff"]
