"""Coefficient sets printed in the paper, as data (never trusted: evaluate and check them).

Fig. 2: first-order (n = 1) multirate approximations of ``1/s^0.5`` with input at 1 ms and output at
0.5 ms (``T = 1e-3``, ``m = 2``), each optimised on its own band. The paper prints three significant
digits; with those digits set (b) has a fast-rate pole outside the unit circle (|p| = 1.0147).
"""

from dataclasses import dataclass

from .multirate import MultirateFilter
from .targets import integrator

__all__ = ["PublishedSet", "FIG2", "CFE3_GAIN", "CFE3_NUM", "CFE3_DEN"]


@dataclass(frozen=True)
class PublishedSet:
    name: str
    band: tuple
    filter: MultirateFilter
    source: str


def _fig2(name, band, n0, n1, d1, d2):
    target = integrator(0.5)
    filt = MultirateFilter([n0, n1], [1.0, d1, d2], rate_ratio=2, T=1e-3, scale=target.scale(1e-3),
                           label=f"paper Fig. 2 ({name})")
    return PublishedSet(name, band, filt, f"Fig. 2 ({name}): n0={n0}, n1={n1}, d1={d1}, d2={d2}")


FIG2 = {
    "a": _fig2("a", (50.0, 500.0), 0.709, -0.271, -0.992, 0.082),
    "b": _fig2("b", (1.0, 50.0), 0.338, -0.318, -1.81, 0.807),
    "c": _fig2("c", (1.0, 500.0), 0.739, -0.583, -1.07, 0.0724),
}

# §II-C: the third-order Tustin CFE of s^0.5 at T = 1 ms, ascending powers of z^-1.
CFE3_GAIN = 44.72
CFE3_NUM = (1.0, -0.5, -0.5, 0.125)
CFE3_DEN = (1.0, 0.5, -0.5, -0.125)
