"""Fractional integrators ``1/s^r`` without refitting: an in-process memo over a shipped table of fits.

A GSPO fit (:func:`~fracimp_fmu.fractional.fit.fit_multirate`) takes seconds; a controller (and every FMU
instance) needs its filter at once. :func:`integrator_filter` looks the key up in memory, then in
``data/integrator_fits.json`` (precomputed for the default band, order, period and rate ratio), and fits
only on a miss. Regenerate the table with::

    python -m fracimp_fmu.fractional.cache            # writes fracimp_fmu/fractional/data/integrator_fits.json

Keys match exactly after rounding (``r`` to 1e-9, frequencies and ``T`` to 9 significant digits), so a
table entry is used only for the very problem it was fitted for; every loaded filter is re-checked
(sizes, finiteness, stability) instead of trusted.
"""

import json
import sys
from pathlib import Path

import numpy as np

from ..checks import in_range, integer_at_least
from .metrics import check_band
from .multirate import MultirateFilter, check_rate

__all__ = ["DEFAULT_BAND", "DEFAULT_ORDER", "DEFAULT_T", "DEFAULT_RATE_RATIO", "DEFAULT_HOLD_AWARE",
           "OUT_OF_BAND_DB", "TABLE_R", "TABLE_PATH", "integrator_filter", "cache_key", "regenerate_table",
           "clear_memo"]

DEFAULT_BAND = (1.0, 100.0)  # [Hz]: the 2-20 Hz demo band with room, up to the loop crossover (~40 Hz)
DEFAULT_ORDER = 3
DEFAULT_T = 1e-3
DEFAULT_RATE_RATIO = 2
# The controller holds each input sample for m fast ticks, so the fit that matters for the felt
# impedance is that of hold + filter (DESIGN.md §3, "beyond the paper").
DEFAULT_HOLD_AWARE = True
# A controller's filter must not ring above its band (the in-band errors cannot see that): every fit
# here keeps its gain within this many dB of the target's from the band's top to the fast Nyquist.
OUT_OF_BAND_DB = 3.0
TABLE_R = (0.25, 0.5, 0.75, 1.25, 1.5)
TABLE_PATH = Path(__file__).with_name("data") / "integrator_fits.json"
FIT_SEED = 0

_memo = {}
_table = None


def _sig(x, digits=9):
    return float(f"{float(x):.{digits - 1}e}")


def cache_key(r, band, order, T, rate_ratio, hold_aware=DEFAULT_HOLD_AWARE):
    """The rounded, hashable key of a fit problem (also the table's key, as a string)."""
    return (round(float(r), 9), _sig(band[0]), _sig(band[1]), int(order), _sig(T), int(rate_ratio),
            bool(hold_aware))


def _key_str(key):
    return json.dumps(list(key))


def _check(r, band, order, T, rate_ratio):
    r = in_range("r", r, 0.0, 2.0)
    if r == 1.0:
        raise ValueError("r = 1.0: an integer order needs no fit (use an exact integrator)")
    T, m = check_rate(T, rate_ratio)
    if m < 2:
        raise ValueError(f"rate_ratio = {rate_ratio!r} must be an integer >= 2 for a multirate fit")
    band = check_band(band, T, m)
    return r, band, integer_at_least("order", order, 1), T, m


def _load_table():
    global _table
    if _table is None:
        _table = {}
        if TABLE_PATH.exists():
            for entry in json.loads(TABLE_PATH.read_text())["fits"]:
                _table[_key_str(cache_key(**entry["key"]))] = entry
    return _table


# Read now, not on first use: inside an FMU this module stays imported after the host has deleted the
# directory the FMU was unpacked to (fmpy and our master do), and a later instance must still find it.
_load_table()


def _filter_from_entry(entry, key):
    f = entry["filter"]
    filt = MultirateFilter(f["num"], f["den"], rate_ratio=f["rate_ratio"], T=f["T"], scale=f["scale"],
                           label=f"table fit of s^-{key[0]:g} on ({key[1]:g}, {key[2]:g}) Hz")
    if not filt.is_stable():
        raise ValueError(f"table entry {key} is not stable (pole radius >= 1): regenerate {TABLE_PATH.name}")
    return filt


def _fit(key, progress=False):
    r, f_lo, f_hi, order, T, m, hold = key
    try:
        from .fit import fit_multirate  # imported on a miss only: fitting needs scipy.optimize
    except ImportError as err:  # e.g. inside an FMU that bundles numpy only
        raise ValueError(f"no precomputed fit of s^-{r:g} for band ({f_lo:g}, {f_hi:g}) Hz, order {order}, "
                         f"T = {T:g} s, rate_ratio = {m}, and fitting one needs {err.name or 'scipy'}") from None
    from .targets import integrator

    res = fit_multirate(integrator(r), (f_lo, f_hi), order=order, rate_ratio=m, T=T, seed=FIT_SEED,
                        hold_aware=hold, max_out_of_band_db=OUT_OF_BAND_DB, progress=progress)
    if not res.filter.is_stable():
        raise ValueError(f"the fit of s^-{r:g} on ({f_lo:g}, {f_hi:g}) Hz is not stable")
    return res


def integrator_filter(r, band=DEFAULT_BAND, order=DEFAULT_ORDER, T=DEFAULT_T, rate_ratio=DEFAULT_RATE_RATIO,
                      hold_aware=DEFAULT_HOLD_AWARE):
    """Multirate approximation of ``1/s^r`` (physical scale), fitted once per process.

    Parameters
    ----------
    r : float
        Order, ``0 < r < 2``, ``r != 1``.
    band : (float, float)
        Fit band [Hz], below the fast Nyquist ``rate_ratio / (2 T)``.
    order : int
        Filter order ``n`` (Eq. 6).
    T : float
        Slow (input) period [s].
    rate_ratio : int
        ``m >= 2``.
    hold_aware : bool
        Objective of the fit (DESIGN.md §3): hold + filter (default) or the fast-rate LTI view.

    Returns
    -------
    MultirateFilter
        From the memo, the shipped table, or a new GSPO fit (``seed = 0``), in that order.
    """
    r, band, order, T, m = _check(r, band, order, T, rate_ratio)
    key = cache_key(r, band, order, T, m, hold_aware)
    if key not in _memo:
        entry = _load_table().get(_key_str(key))
        _memo[key] = _filter_from_entry(entry, key) if entry else _fit(key).filter
    return _memo[key]


def clear_memo():
    """Forget the in-process fits (and the loaded table), e.g. after regenerating the table."""
    global _table
    _memo.clear()
    _table = None


def regenerate_table(path=TABLE_PATH, r_values=TABLE_R, band=DEFAULT_BAND, order=DEFAULT_ORDER, T=DEFAULT_T,
                     rate_ratio=DEFAULT_RATE_RATIO, hold_aware=DEFAULT_HOLD_AWARE, progress=True):
    """Fit every ``r`` in ``r_values`` for one band/order/T/m and write the JSON table to ``path``.

    Returns the table as a dict. Each entry keeps its key, the filter and its errors on the band.
    """
    fits = []
    for r in r_values:
        key = cache_key(*_check(r, band, order, T, rate_ratio), hold_aware)
        res = _fit(key, progress)
        fits.append({
            "key": {"r": key[0], "band": [key[1], key[2]], "order": key[3], "T": key[4],
                    "rate_ratio": key[5], "hold_aware": key[6]},
            "filter": res.filter.to_dict(),
            "errors": res.errors.to_dict(),
            "pole_radius": float(np.max(np.abs(res.filter.poles()))),
        })
        if progress:
            e = res.errors
            print(f"  s^-{key[0]:g}: max errors {e.max_gain_db:.3f} dB, {e.max_phase_deg:.3f} deg", file=sys.stderr)
    table = {"about": f"GSPO fits of 1/s^r (fracimp_fmu.fractional.fit.fit_multirate, seed 0, "
                      f"max_out_of_band_db {OUT_OF_BAND_DB:g}); "
                      "regenerate with `python -m fracimp_fmu.fractional.cache`",
             "fits": fits}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(table, indent=1) + "\n")
    clear_memo()
    return table


if __name__ == "__main__":
    regenerate_table()
