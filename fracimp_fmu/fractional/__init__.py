"""Digital approximations of fractional operators ``s^-r``, ``s^r`` and ``(tau s + 1)^-q`` (paper §II)."""

from . import published
from .metrics import FitErrors, check_band, errors, evaluate, frequency_grid
from .multirate import MultirateFilter, check_rate, hold_response
from .targets import Target, differentiator, integrator, lowpass

__all__ = [
    "FitErrors", "MultirateFilter", "Target", "check_band", "check_rate", "differentiator", "errors",
    "evaluate", "frequency_grid", "hold_response", "integrator", "lowpass", "published",
]
