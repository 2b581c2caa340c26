"""Fractional filters without refitting: a memo, the shipped and baked tables, a persistent cache, a fast fit.

A controller (and every FMU instance) needs its multirate filters at once. :func:`integrator_filter`
(``1/s^r``) and :func:`lowpass_filter` (``(tau s + 1)^-q``, the DOB's fractional Q part) look a problem
up, in this order:

1. the in-process memo;
2. the fits baked into an FMU (``data/baked_fits.json``, written by ``fracimp build``, absent in the
   library) and the shipped table ``data/integrator_fits.json`` (precomputed for the default band,
   order, period and rate ratio; regenerate with ``python -m fracimp_fmu.fractional.cache``);
3. the user's persistent cache of fits (:func:`cache_dir`: ``$FRACIMP_FMU_CACHE``, else
   ``$XDG_CACHE_HOME/fracimp-fmu``, else ``~/.cache/fracimp-fmu``), one file per problem, written to a
   temporary file and renamed into place, so concurrent processes never see half an entry;
4. a new fit by :func:`~.fastfit.fit_fast` (numpy only: warm start from a map and a local polish, GSPO
   where no warm start is near), then stored in the persistent cache.

Keys match exactly after rounding (``r`` to 1e-9, frequencies and ``T`` to 9 significant digits), so an
entry is used only for the very problem it was fitted for, and only by the version of the fit that made it
(:data:`FIT_VERSION`). Every entry read from a file is re-checked
(sizes, finiteness, the target's scale, stability, and its recorded ``J`` recomputed) instead of
trusted; a bad cache entry is refused with a warning and refitted. Each filter's label says where it came
from (shown by the FMUs' ``filter_coefficients``). Listeners registered with :func:`reporting` hear of
every fit (what, how long) and every refused entry; the FMUs log them.
"""

import contextlib
import hashlib
import json
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from ..param_checks import bounded, in_range, positive
from .metrics import check_band, evaluate
from .multirate import MultirateFilter, check_rate
from .targets import integrator, lowpass

__all__ = ["BAKED_PATH", "CACHE_ENV", "CacheWarning", "DEFAULT_BAND", "DEFAULT_ORDER", "DEFAULT_T",
           "DEFAULT_RATE_RATIO", "DEFAULT_HOLD_AWARE", "OUT_OF_BAND_DB", "TABLE_R", "TABLE_PATH", "baked_table",
           "cache_dir", "cache_key", "clear_memo", "integrator_filter", "lowpass_filter", "lowpass_key",
           "recording", "regenerate_table", "reporting"]

DEFAULT_BAND = (1.0, 100.0)  # [Hz]: the 2-20 Hz demo band with room, up to the loop crossover (~40 Hz)
DEFAULT_ORDER = 3
DEFAULT_T = 1e-3
DEFAULT_RATE_RATIO = 2
# The controller holds each input sample for m fast ticks, so the fit that matters for the felt
# impedance is that of hold + filter (DESIGN.md §3, "beyond the paper").
DEFAULT_HOLD_AWARE = True
# A controller's filter must not ring above its band (the in-band errors cannot see that): every fit
# of 1/s^r here keeps its gain within this many dB of the target's from the band's top to the fast Nyquist.
OUT_OF_BAND_DB = 3.0
TABLE_R = (0.25, 0.5, 0.75, 1.25, 1.5)
TABLE_PATH = Path(__file__).with_name("data") / "integrator_fits.json"
BAKED_PATH = Path(__file__).with_name("data") / "baked_fits.json"
CACHE_ENV = "FRACIMP_FMU_CACHE"
FIT_SEED = 0
# What a fit of a key comes out as; part of a cache entry's file name, so a new version never reads an older
# one's entries (2: the default pole margin above rate ratio 8, fit.default_pole_margin, J 10x lower at 16;
# 3: order 4 at rate ratio 4 from its own family, above 4 from it, J 1.44x -> 1.00x GSPO's at 4, 1.76x -> 1.20x
# at 5; order 4 at T_in = 0.1, 2.5, 5 ms from families, 0.57-0.99x).
FIT_VERSION = 3
# A cached entry's recorded J must match the recomputed one to this relative tolerance.
_J_RTOL = 1e-6

_memo = {}  # key -> filter
_table = None  # key string -> entry (the shipped table, then the baked fits over it)
_entries = {}  # key -> entry of every fit this process looked up outside the shipped table (for baking)
_listeners = []
_recorders = []


class CacheWarning(UserWarning):
    """A persistent cache entry was refused (and refitted), or the cache could not be written."""


def _sig(x, digits=9):
    return float(f"{float(x):.{digits - 1}e}")


def cache_key(r, band, order, T, rate_ratio, hold_aware=DEFAULT_HOLD_AWARE):
    """The rounded, hashable key of a fit of ``1/s^r`` (also the table's key, as a string)."""
    return (round(float(r), 9), _sig(band[0]), _sig(band[1]), int(order), _sig(T), int(rate_ratio),
            bool(hold_aware))


def lowpass_key(q, tau, band, order, T, rate_ratio, hold_aware=DEFAULT_HOLD_AWARE):
    """The rounded, hashable key of a fit of ``(tau s + 1)^-q`` (rounded as :func:`cache_key`)."""
    return ("lowpass", round(float(q), 9), _sig(tau)) + cache_key(0.0, band, order, T, rate_ratio, hold_aware)[1:]


def _key_str(key):
    return json.dumps(list(key))


def _target_of(key):
    return lowpass(key[1], key[2]) if key[0] == "lowpass" else integrator(key[0])


def _problem_of(key):
    """``(target, band, options of the fit)`` of a key."""
    f_lo, f_hi, order, T, m, hold = key[-6:]
    oob = None if key[0] == "lowpass" else OUT_OF_BAND_DB
    return _target_of(key), (f_lo, f_hi), dict(order=order, rate_ratio=m, T=T, hold_aware=hold,
                                                 max_out_of_band_db=oob)


def _describe(key):
    target, band, o = _problem_of(key)
    return (f"{target.label()}, band {band[0]:g}-{band[1]:g} Hz, order {o['order']}, T = {o['T']:g} s, "
            f"rate_ratio = {o['rate_ratio']}")


# -- listeners ---------------------------------------------------------------------------------------------
@contextlib.contextmanager
def reporting(listener):
    """Send ``listener(level, message)`` (level ``'info'`` or ``'warning'``) every fit and every refused or
    unwritable cache entry while the block runs (an FMU logs them). Without a listener, warnings are
    :class:`CacheWarning` and infos are silent."""
    _listeners.append(listener)
    try:
        yield
    finally:
        _listeners.remove(listener)


@contextlib.contextmanager
def recording():
    """Collect the keys of every filter looked up while the block runs (a list, in lookup order)."""
    keys = []
    _recorders.append(keys)
    try:
        yield keys
    finally:
        _recorders.remove(keys)


def _report(level, message):
    if _listeners:
        for listener in list(_listeners):
            listener(level, message)
    elif level == "warning":
        warnings.warn(message, CacheWarning, stacklevel=4)


# -- the shipped and baked tables ----------------------------------------------------------------------------
def _table_key(entry_key):
    """A table entry's key: a list (baked fits) or the shipped table's dict form."""
    if isinstance(entry_key, dict):
        return cache_key(**entry_key)
    return tuple(entry_key)


def _load_table():
    global _table
    if _table is None:
        _table = {}
        if TABLE_PATH.exists():
            for entry in json.loads(TABLE_PATH.read_text())["fits"]:
                _table[_key_str(_table_key(entry["key"]))] = {**entry, "origin": "shipped table"}
        if BAKED_PATH.exists():
            for entry in json.loads(BAKED_PATH.read_text())["fits"]:
                _table[_key_str(_table_key(entry["key"]))] = {**entry, "origin": "baked into this FMU"}
    return _table


# Read now, not on first use: inside an FMU this module stays imported after the host has deleted the
# directory the FMU was unpacked to (fmpy and our master do), and a later instance must still find it.
_load_table()


def _checked_filter(entry, key, origin, check_J):
    """The filter of a stored entry after every check; ValueError saying what is wrong."""
    f = entry["filter"]
    target, band, o = _problem_of(key)
    filt = MultirateFilter(f["num"], f["den"], rate_ratio=f["rate_ratio"], T=f["T"], scale=f["scale"],
                           label=f"{target.label()} on {band[0]:g}-{band[1]:g} Hz, n = {o['order']}: {origin}")
    if (filt.order, filt.rate_ratio, _sig(filt.T)) != (o["order"], o["rate_ratio"], o["T"]):
        raise ValueError(f"its filter (order {filt.order}, rate_ratio {filt.rate_ratio}, T {filt.T:g}) is not "
                         f"of the problem")
    if not np.isclose(filt.scale, target.scale(filt.T), rtol=1e-12, atol=0.0):
        raise ValueError(f"its scale {filt.scale!r} is not the target's {target.scale(filt.T)!r}")
    if not filt.is_stable():
        raise ValueError("its filter is not stable (pole radius >= 1)")
    if check_J:
        J = evaluate(lambda fh: filt.response(fh, hold_aware=o["hold_aware"]), target, band).J
        if not (np.isfinite(J) and abs(J - float(entry["J"])) <= _J_RTOL * max(abs(J), 1e-300)):
            raise ValueError(f"its recorded J = {entry['J']!r} is not the filter's J = {J!r}")
    return filt


def baked_table(keys):
    """The content of ``data/baked_fits.json`` for the filters with ``keys`` (as :func:`recording` gives
    them), every one this process looked up outside the shipped table; ``None`` when there is none."""
    fits, seen = [], set()
    for key in keys:
        if key in _entries and key not in seen:
            seen.add(key)
            fits.append({k: v for k, v in _entries[key].items() if k in ("key", "filter", "J", "method")})
    if not fits:
        return None
    return {"about": "fits baked into this FMU by `fracimp build` (fracimp_fmu.fractional.cache)", "fits": fits}


# -- the persistent cache ------------------------------------------------------------------------------------
def cache_dir():
    """The persistent cache's directory: ``$FRACIMP_FMU_CACHE``, else ``$XDG_CACHE_HOME/fracimp-fmu``, else
    ``~/.cache/fracimp-fmu`` (the XDG convention)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "fracimp-fmu"


def _entry_path(key):
    name = hashlib.sha256(f"{_key_str(key)} {FIT_VERSION}".encode()).hexdigest()[:32]
    return cache_dir() / "fits" / (name + ".json")


def _read_cached(key):
    path = _entry_path(key)
    try:
        text = path.read_text()
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as err:
        _report("warning", f"fit cache entry {path} cannot be read ({err.strerror}); fitting again")
        return None
    try:
        entry = json.loads(text)
        if _key_str(tuple(entry["key"])) != _key_str(key):
            raise ValueError(f"its key {entry['key']} is not {list(key)}")
        return entry, _checked_filter(entry, key, f"from the fit cache ({path})", check_J=True)
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        _report("warning", f"fit cache entry {path} refused ({err}); fitting again")
        return None


def _write_cached(key, entry):
    path = _entry_path(key)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".part-", suffix=".json")
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(entry, f)
            os.replace(tmp, path)  # atomic: a reader sees the old entry or the whole new one
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except OSError as err:
        _report("warning", f"fit cache {path.parent} cannot be written ({err.strerror}): the fit is kept "
                           f"for this process only")


# -- fitting -------------------------------------------------------------------------------------------------
def _fit(key, progress=False):
    """A new fit for ``key`` by the fast fit (numpy only); returns its FitResult."""
    from .fastfit import fit_fast

    target, band, options = _problem_of(key)
    res = fit_fast(target, band, seed=FIT_SEED, progress=progress, **options)
    if not res.filter.is_stable():
        raise ValueError(f"the fit of {_describe(key)} is not stable")
    return res


def _lookup(key):
    for keys in _recorders:
        keys.append(key)
    if key in _memo:
        return _memo[key]
    entry = _load_table().get(_key_str(key))
    if entry is not None:
        try:
            filt = _checked_filter(entry, key, entry["origin"], check_J=False)
        except ValueError as err:
            raise ValueError(f"{entry['origin']} entry {list(key)}: {err}: regenerate it") from None
        if entry["origin"] != "shipped table":
            _entries[key] = {"key": list(key), "filter": entry["filter"], "J": entry.get("J"),
                             "method": entry.get("method")}
        _memo[key] = filt
        return filt
    cached = _read_cached(key)
    if cached is not None:
        _entries[key], _memo[key] = cached
        return cached[1]
    _report("info", f"fitting {_describe(key)} (no precomputed fit) ...")
    started = time.perf_counter()
    res = _fit(key)
    seconds = time.perf_counter() - started
    _report("info", f"fitted {_describe(key)}: {res.method} route, J = {res.errors.J:.4g}, took {seconds:.2f} s")
    entry = {"key": list(key), "filter": res.filter.to_dict(), "J": float(res.errors.J), "method": res.method,
             "seconds": seconds}
    _write_cached(key, entry)
    target, band, o = _problem_of(key)
    filt = MultirateFilter(res.filter.num, res.filter.den, rate_ratio=res.filter.rate_ratio, T=res.filter.T,
                           scale=res.filter.scale, label=f"{target.label()} on {band[0]:g}-{band[1]:g} Hz, "
                           f"n = {o['order']}: fitted at start-up ({res.method} route, {seconds:.2f} s)")
    _entries[key], _memo[key] = entry, filt
    return filt


def _check(r, band, order, T, rate_ratio):
    r = in_range("r", r, 0.0, 2.0)
    if r == 1.0:
        raise ValueError("r = 1.0: an integer order needs no fit (use an exact integrator)")
    T, m = _check_rate(T, rate_ratio)
    return r, check_band(band, T, m), _check_order(order), T, m


def _check_order(order):
    """The order of a multirate fit: an integer in [1, FIT_ORDER_MAX] (control.core, declared on the cores'
    ``order``)."""
    from ..control.core import FIT_ORDER_MAX  # here: the control package imports this module

    try:
        return bounded("order", order, 1, FIT_ORDER_MAX, integer=True)
    except ValueError as err:
        raise ValueError(f"{err} (the orders of a multirate fit)") from None


def _check_rate(T, rate_ratio):
    T, m = check_rate(T, rate_ratio)
    if m < 2:
        raise ValueError(f"rate_ratio = {rate_ratio!r} must be an integer >= 2 for a multirate fit")
    return T, m


def integrator_filter(r, band=DEFAULT_BAND, order=DEFAULT_ORDER, T=DEFAULT_T, rate_ratio=DEFAULT_RATE_RATIO,
                      hold_aware=DEFAULT_HOLD_AWARE):
    """Multirate approximation of ``1/s^r`` (physical scale), fitted at most once per user.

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
        From the memo, the baked or shipped table, the persistent cache, or a new fast fit (``seed = 0``,
        out-of-band limit :data:`OUT_OF_BAND_DB`), in that order.
    """
    r, band, order, T, m = _check(r, band, order, T, rate_ratio)
    return _lookup(cache_key(r, band, order, T, m, hold_aware))


def lowpass_filter(q, tau, band=DEFAULT_BAND, order=DEFAULT_ORDER, T=DEFAULT_T, rate_ratio=DEFAULT_RATE_RATIO,
                   hold_aware=DEFAULT_HOLD_AWARE):
    """Multirate approximation of ``(tau s + 1)^-q`` (the DOB's fractional Q part, Eq. 16), looked up like
    :func:`integrator_filter` (no out-of-band limit). ``0 < q < 1``, ``tau > 0`` [s]."""
    q = in_range("q", q, 0.0, 1.0)
    tau = positive("tau", tau, "s")
    T, m = _check_rate(T, rate_ratio)
    band = check_band(band, T, m)
    return _lookup(lowpass_key(q, tau, band, _check_order(order), T, m, hold_aware))


def clear_memo():
    """Forget the in-process fits (and the loaded tables), e.g. after regenerating the table."""
    global _table
    _memo.clear()
    _entries.clear()
    _table = None


def regenerate_table(path=TABLE_PATH, r_values=TABLE_R, band=DEFAULT_BAND, order=DEFAULT_ORDER, T=DEFAULT_T,
                     rate_ratio=DEFAULT_RATE_RATIO, hold_aware=DEFAULT_HOLD_AWARE, progress=True):
    """Fit every ``r`` in ``r_values`` for one band/order/T/m with the full GSPO and write the JSON table to
    ``path``. Returns the table as a dict. Each entry keeps its key, the filter and its errors on the band.
    """
    fits = []
    for r in r_values:
        key = cache_key(*_check(r, band, order, T, rate_ratio), hold_aware)
        res = _fit_full(key, progress)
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


def _fit_full(key, progress=False):
    from .fit import fit_multirate

    target, band, options = _problem_of(key)
    return fit_multirate(target, band, seed=FIT_SEED, progress=progress, **options)


if __name__ == "__main__":
    regenerate_table()
