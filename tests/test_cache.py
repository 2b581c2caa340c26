"""The fit cache (fracimp_fmu.fractional.cache): shipped table, persistent cache (concurrent writers,
tampered entries), fits with numpy only. Fits here are order 1 (a fraction of a second each)."""

import json
import os
import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest

from fracimp_fmu.fractional import cache, evaluate, integrator, published

BAND = (3.0, 30.0)


@pytest.fixture
def fresh_cache(monkeypatch, tmp_path):
    """An empty memo and table, and an empty persistent cache in tmp_path, for one test."""
    monkeypatch.setattr(cache, "_memo", {})
    monkeypatch.setattr(cache, "_entries", {})
    monkeypatch.setattr(cache, "_table", None)
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "fits-cache"))
    return tmp_path / "fits-cache"


@pytest.fixture(scope="module")
def good_fit(tmp_path_factory):
    """One real order-1 fit of s^-0.5 on BAND: its key and its cache entry (as written)."""
    root = tmp_path_factory.mktemp("good")
    old = os.environ.get(cache.CACHE_ENV)
    os.environ[cache.CACHE_ENV] = str(root)
    try:
        key = cache.cache_key(0.5, BAND, 1, cache.DEFAULT_T, cache.DEFAULT_RATE_RATIO)
        res = cache._fit(key)
        entry = {"key": list(key), "filter": res.filter.to_dict(), "J": float(res.errors.J), "method": res.method}
    finally:
        os.environ.pop(cache.CACHE_ENV) if old is None else os.environ.__setitem__(cache.CACHE_ENV, old)
    return key, entry, res


def _forget(monkeypatch):
    """What a new process knows: nothing in memory."""
    monkeypatch.setattr(cache, "_memo", {})
    monkeypatch.setattr(cache, "_entries", {})


def test_cache_dir_follows_xdg_and_the_override(monkeypatch, tmp_path):
    monkeypatch.delenv(cache.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir() == tmp_path / "xdg" / "fracimp-fmu"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "fracimp-fmu"
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "mine"))
    assert cache.cache_dir() == tmp_path / "mine"


def test_shipped_table_covers_the_defaults_and_its_errors_are_true(monkeypatch, fresh_cache):
    monkeypatch.setattr(cache, "_fit", lambda *a, **k: pytest.fail("a table key must not be refitted"))
    for r in cache.TABLE_R:
        f = cache.integrator_filter(r)
        assert f.is_stable() and f.order == cache.DEFAULT_ORDER and f.rate_ratio == cache.DEFAULT_RATE_RATIO
        assert f.label.endswith("shipped table")
        entry = cache._load_table()[cache._key_str(cache.cache_key(r, cache.DEFAULT_BAND, cache.DEFAULT_ORDER,
                                                                     cache.DEFAULT_T, cache.DEFAULT_RATE_RATIO))]
        e = evaluate(lambda fh: f.response(fh, hold_aware=True), integrator(r), cache.DEFAULT_BAND)
        assert abs(e.max_gain_db - entry["errors"]["max_gain_db"]) < 1e-9
        assert e.max_gain_db < 3.0 and e.max_phase_deg < 6.0
    assert cache.integrator_filter(0.5 + 1e-12) is cache.integrator_filter(0.5)  # rounded key, memo hit
    from importlib.resources import files
    assert (files("fracimp_fmu.fractional") / "data" / "integrator_fits.json").is_file()
    assert not cache.BAKED_PATH.exists()  # only FMUs carry baked fits


def test_shipped_fits_have_no_out_of_band_resonance(fresh_cache):
    """Between the band's top and the fast Nyquist the hold-aware gain stays near the ideal's: a lightly
    damped pole pair there (the first table had +51 dB at 665 Hz for s^-0.5) rings in every step response
    and amplifies noise, though the in-band errors cannot see it. Checked on a fine grid, not the fit's."""
    f_hz = np.linspace(cache.DEFAULT_BAND[1], 0.9999 * cache.DEFAULT_RATE_RATIO / (2 * cache.DEFAULT_T), 8000)
    for r in cache.TABLE_R:
        f = cache.integrator_filter(r)
        excess = 20 * np.log10(np.abs(f.response(f_hz, hold_aware=True) / integrator(r).response(2 * np.pi * f_hz)))
        assert excess.max() < cache.OUT_OF_BAND_DB, (r, excess.max(), f_hz[excess.argmax()])


def test_a_miss_fits_once_and_a_new_process_reads_the_cache(monkeypatch, fresh_cache):
    calls, heard = [], []
    real_fit = cache._fit
    monkeypatch.setattr(cache, "_fit", lambda key, progress=False: calls.append(key) or real_fit(key))
    with cache.reporting(lambda level, message: heard.append((level, message))):
        f = cache.integrator_filter(0.5, BAND, order=1)
        assert cache.integrator_filter(0.5, BAND, order=1) is f
    assert len(calls) == 1 and calls[0][:4] == (0.5, 3.0, 30.0, 1)
    assert [level for level, _ in heard] == ["info", "info"]
    assert heard[0][1].startswith("fitting s^-0.5, band 3-30 Hz, order 1")
    assert "took" in heard[1][1] and "fitted at start-up" in f.label
    # The problem's errors are the true ones of the filter, and the filter is stable.
    assert f.is_stable()
    _forget(monkeypatch)
    again = cache.integrator_filter(0.5, BAND, order=1)
    assert len(calls) == 1 and "from the fit cache" in again.label
    assert np.array_equal(again.num, f.num) and np.array_equal(again.den, f.den) and again.scale == f.scale
    with pytest.raises(ValueError, match="r = 1.0: an integer order needs no fit"):
        cache.integrator_filter(1.0)


def _entry_files(root):
    return sorted((root / "fits").glob("*.json"))


@pytest.mark.parametrize("tamper, reason", [
    (lambda e: e["filter"]["den"].__setitem__(1, -2.5), "not stable|recorded J"),
    (lambda e: e["filter"]["num"].__setitem__(0, float("nan")), "finite"),
    (lambda e: e["filter"].__setitem__("scale", 1.0), "scale"),
    (lambda e: e["filter"]["num"].__setitem__(1, e["filter"]["num"][1] * 1.01), "recorded J"),
    (lambda e: e.__setitem__("key", [0.6, 3.0, 30.0, 1, 0.001, 2, True]), "key"),
    (None, "refused"),  # not JSON at all
])
def test_a_tampered_entry_is_refused_with_a_warning_and_refitted(monkeypatch, fresh_cache, good_fit, tamper,
                                                                  reason):
    key, entry, res = good_fit
    calls = []
    monkeypatch.setattr(cache, "_fit", lambda key, progress=False: calls.append(key) or res)
    cache._write_cached(key, entry)
    (path,) = _entry_files(fresh_cache)
    if tamper is None:
        path.write_text("{not json")
    else:
        bad = json.loads(path.read_text())
        tamper(bad)
        path.write_text(json.dumps(bad))
    with pytest.warns(cache.CacheWarning, match=reason):
        again = cache.integrator_filter(0.5, BAND, order=1)
    assert calls == [key] and "fitted at start-up" in again.label
    assert json.loads(path.read_text())["filter"] == entry["filter"]  # rewritten with the good fit
    _forget(monkeypatch)
    assert "from the fit cache" in cache.integrator_filter(0.5, BAND, order=1).label and calls == [key]


def test_an_unwritable_cache_warns_and_the_fit_is_still_used(monkeypatch, fresh_cache, good_fit):
    monkeypatch.setattr(cache, "_fit", lambda key, progress=False: good_fit[2])
    fresh_cache.parent.joinpath("blocker").write_text("")
    monkeypatch.setenv(cache.CACHE_ENV, str(fresh_cache.parent / "blocker" / "cache"))
    with pytest.warns(cache.CacheWarning, match="cannot be written"):
        f = cache.integrator_filter(0.5, BAND, order=1)
    assert f.is_stable()


_ROUNDS = 100
_WRITER = textwrap.dedent("""
    import json, sys, warnings
    from fracimp_fmu.fractional import cache
    warnings.simplefilter("error")  # a refused (half-written) entry would raise
    key, entry = json.loads(sys.argv[1])
    key = tuple(key)
    seen = 0
    for i in range(%d):
        cache._write_cached(key, entry)
        got = cache._read_cached(key)
        seen += got is not None
    print(seen)
""") % _ROUNDS


def test_concurrent_processes_never_see_half_an_entry(fresh_cache, good_fit):
    key, entry, _ = good_fit
    env = {**os.environ, cache.CACHE_ENV: str(fresh_cache)}
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, json.dumps([list(key), entry])], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(3)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0] * 3, [err for _, err in outs]
    assert [int(out) for out, _ in outs] == [_ROUNDS] * 3
    assert [p.name for p in (fresh_cache / "fits").iterdir()] == [_entry_files(fresh_cache)[0].name]  # no leftovers


def test_regenerated_table_round_trips(monkeypatch, tmp_path, fresh_cache):
    class Fake:
        filter = published.FIG2["a"].filter
        errors = evaluate(filter.response, integrator(0.5), (1.0, 100.0))

    monkeypatch.setattr(cache, "_fit_full", lambda key, progress=False: Fake)
    path = tmp_path / "fits.json"
    cache.regenerate_table(path, r_values=(0.5,), progress=False)
    monkeypatch.setattr(cache, "TABLE_PATH", path)
    monkeypatch.setattr(cache, "_fit", lambda *a, **k: pytest.fail("must come from the table"))
    monkeypatch.setattr(cache, "_checked_filter", lambda entry, key, origin, check_J: cache.MultirateFilter(
        **{k: entry["filter"][k] for k in ("num", "den", "rate_ratio", "T", "scale")}))  # Fig. 2's set is unstable
    got = cache.integrator_filter(0.5)
    for name in ("num", "den"):
        assert np.array_equal(getattr(got, name), getattr(Fake.filter, name))
    assert (got.scale, got.T, got.rate_ratio) == (Fake.filter.scale, Fake.filter.T, Fake.filter.rate_ratio)


_NUMPY_ONLY = textwrap.dedent("""
    import sys
    class Block:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] == "scipy":
                raise ImportError("scipy is blocked: a numpy-only FMU host")
    sys.meta_path.insert(0, Block())
    from fracimp_fmu.fractional import cache
    f = cache.integrator_filter(0.3, (3.0, 30.0), order=1)
    print(f.is_stable(), "scipy" in sys.modules, f.label)
""")


def test_a_miss_is_fitted_with_numpy_only(fresh_cache):
    env = {**os.environ, cache.CACHE_ENV: str(fresh_cache)}
    out = subprocess.run([sys.executable, "-c", _NUMPY_ONLY], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("True False ") and "fitted at start-up" in out.stdout


def test_lowpass_fits_are_cached_too(monkeypatch, fresh_cache):
    f = cache.lowpass_filter(0.5, 0.01, BAND, order=1)
    assert f.is_stable() and f.scale == 1.0
    _forget(monkeypatch)
    assert "from the fit cache" in cache.lowpass_filter(0.5, 0.01, BAND, order=1).label
    with pytest.raises(ValueError, match=r"q = 1.5 is outside the allowed range \(0, 1\)"):
        cache.lowpass_filter(1.5, 0.01)


def test_recording_and_baked_table(monkeypatch, fresh_cache):
    with cache.recording() as keys:
        cache.integrator_filter(0.5)  # shipped: nothing to bake
        cache.integrator_filter(0.5, BAND, order=1)
    assert len(keys) == 2
    table = cache.baked_table(keys)
    assert [e["key"] for e in table["fits"]] == [list(keys[1])]
    path = fresh_cache.parent / "baked.json"
    path.write_text(json.dumps(table))
    monkeypatch.setattr(cache, "BAKED_PATH", path)
    monkeypatch.setattr(cache, "_table", None)
    _forget(monkeypatch)
    monkeypatch.setattr(cache, "_fit", lambda *a, **k: pytest.fail("a baked key must not be refitted"))
    assert cache.integrator_filter(0.5, BAND, order=1).label.endswith("baked into this FMU")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cache.baked_table([]) is None


def test_a_fit_beyond_the_fit_orders_is_refused_naming_order_and_its_range():
    from fracimp_fmu.control import DobPowerAssist, FractionalImpedance
    from fracimp_fmu.control.core import FIT_ORDER_MAX

    for call in (lambda: cache.integrator_filter(0.8, order=FIT_ORDER_MAX + 1),
                 lambda: cache.lowpass_filter(0.5, 0.01, order=FIT_ORDER_MAX + 1),
                 lambda: FractionalImpedance(r=0.8, order=FIT_ORDER_MAX + 1),
                 lambda: DobPowerAssist(q=1.5, order=FIT_ORDER_MAX + 1)):
        with pytest.raises(ValueError, match=rf"order = {FIT_ORDER_MAX + 1} is outside the allowed range "
                                             rf"\[1, {FIT_ORDER_MAX}\] \(the orders of a multirate fit\)"):
            call()
    assert FractionalImpedance(r=0.8, order=FIT_ORDER_MAX + 1, method="crone").order == FIT_ORDER_MAX + 1
    for core in (FractionalImpedance, DobPowerAssist):  # declared on the Param (README, modelDescription)
        (p,) = [p for p in core.PARAMETERS if p.name == "order"]
        assert f"<= {FIT_ORDER_MAX}" in p.note


def test_a_new_version_of_the_fit_does_not_read_the_entries_of_an_older_one(monkeypatch, tmp_path):
    """The file of an entry depends on cache.FIT_VERSION: after a change of what a fit of a key comes out as
    (2: the pole margin above rate ratio 8), an older entry is not found, so it is fitted anew."""
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path))
    key = cache.cache_key(0.8, (1.0, 100.0), 3, 1e-3, 16)
    path = cache._entry_path(key)
    monkeypatch.setattr(cache, "FIT_VERSION", cache.FIT_VERSION - 1)
    assert cache._entry_path(key) != path and cache._entry_path(key).parent == path.parent
