"""Approximation errors of a filter against an ideal operator (the paper's Eq. 7/8, made well-posed).

``e_g = 20 log10 |f/F|`` [dB] and ``e_p = angle(f/F)`` [deg, principal value] at ``K`` log-spaced
frequencies including both band ends; objective ``J = mean(e_g^2) + mean(e_p^2)`` (DESIGN.md §3).
"""

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["K_DEFAULT", "check_band", "frequency_grid", "FitErrors", "errors", "evaluate", "log_ratio_errors"]

K_DEFAULT = 50


def check_band(band, T=None, rate_ratio=None):
    """Validate a band ``(f_lo, f_hi)`` [Hz]; with ``T`` and ``rate_ratio``, also against the fast Nyquist."""
    try:
        f_lo, f_hi = (float(v) for v in band)
    except (TypeError, ValueError):
        raise ValueError(f"band = {band!r} must be two frequencies (f_lo, f_hi) in Hz") from None
    if not (np.isfinite(f_lo) and np.isfinite(f_hi) and 0 < f_lo < f_hi):
        raise ValueError(f"band = ({f_lo:g}, {f_hi:g}) Hz must satisfy 0 < f_lo < f_hi (finite)")
    if T is not None:
        nyquist = rate_ratio / (2.0 * T)
        if f_hi > nyquist:
            raise ValueError(
                f"band upper edge {f_hi:g} Hz is above the fast Nyquist frequency "
                f"rate_ratio/(2 T) = {nyquist:g} Hz"
            )
    return f_lo, f_hi


def frequency_grid(band, K=K_DEFAULT):
    """``K`` log-spaced frequencies [Hz] from ``band[0]`` to ``band[1]`` inclusive."""
    if int(K) != K or K < 2:
        raise ValueError(f"K = {K!r} must be an integer >= 2")
    f_lo, f_hi = check_band(band)
    return np.logspace(np.log10(f_lo), np.log10(f_hi), int(K))


def log_ratio_errors(h, F):
    """Gain error [dB] and phase error [deg] of response ``h`` against ideal ``F`` (broadcasts)."""
    ratio = np.asarray(h) / np.asarray(F)
    with np.errstate(divide="ignore", invalid="ignore"):
        e_g = 20.0 * np.log10(np.abs(ratio))
    return e_g, np.degrees(np.angle(ratio))


@dataclass(frozen=True)
class FitErrors:
    """RMS and maximum errors and the objective ``J`` on a band."""

    rms_gain_db: float
    rms_phase_deg: float
    max_gain_db: float
    max_phase_deg: float
    J: float

    def to_dict(self):
        return asdict(self)


def errors(h, F):
    """:class:`FitErrors` of response ``h`` against ideal ``F`` on the same grid."""
    e_g, e_p = log_ratio_errors(h, F)
    return FitErrors(
        rms_gain_db=float(np.sqrt(np.mean(e_g**2))),
        rms_phase_deg=float(np.sqrt(np.mean(e_p**2))),
        max_gain_db=float(np.max(np.abs(e_g))),
        max_phase_deg=float(np.max(np.abs(e_p))),
        J=float(np.mean(e_g**2) + np.mean(e_p**2)),
    )


def evaluate(response, target, band, K=K_DEFAULT):
    """Errors of ``response(f_hz) -> complex`` (any approximation) against ``target`` on ``band``.

    Examples
    --------
    >>> from fracimp_fmu.fractional import MultirateFilter, integrator, published
    >>> p = published.FIG2["a"]
    >>> round(evaluate(p.filter.response, integrator(0.5), p.band).rms_gain_db, 2)
    0.42
    """
    f = frequency_grid(band, K)
    return errors(response(f), target.response(2 * np.pi * f))
