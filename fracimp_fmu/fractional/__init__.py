"""Digital approximations of fractional operators ``s^-r``, ``s^r`` and ``(tau s + 1)^-q`` (paper §II)."""

from . import published
from .metrics import FitErrors, check_band, errors, evaluate, frequency_grid
from .multirate import MultirateFilter, check_rate, hold_response
from .targets import Target, differentiator, integrator, lowpass

__all__ = [
    "FitErrors", "MultirateFilter", "Target", "check_band", "check_rate", "differentiator", "errors",
    "evaluate", "frequency_grid", "hold_response", "integrator", "lowpass", "published",
]

# Baselines (paper §II-A/C): Tustin CFE, CRONE/Oustaloup, Grünwald–Letnikov.
from .cfe import cfe_coefficients, tustin_cfe
from .crone import ContinuousZpk, crone, crone_discrete, oustaloup_corners, paper_corners
from .gl import gl_weights, grunwald_letnikov

__all__ += [
    "ContinuousZpk", "cfe_coefficients", "crone", "crone_discrete", "gl_weights", "grunwald_letnikov",
    "oustaloup_corners", "paper_corners", "tustin_cfe",
]
