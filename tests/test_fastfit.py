"""The fast fit (fracimp_fmu.fractional.fastfit): the residuals are J's, the polish keeps stability and never
worsens, the shipped map is sound, and the fast fit's J matches the full GSPO's on problems off the map."""

import json
from pathlib import Path

import numpy as np
import pytest

from fracimp_fmu.fractional import differentiator, integrator, lowpass
from fracimp_fmu.fractional import fastfit, fit
from fracimp_fmu.fractional.fit import FitProblem, fit_multirate


@pytest.mark.parametrize("options", [dict(order=2), dict(order=3, hold_aware=True, max_out_of_band_db=3.0)])
def test_the_residuals_sum_of_squares_is_J(options):
    p = FitProblem(integrator(0.6), (2.0, 150.0), rate_ratio=2, T=1e-3, **options)
    theta = np.random.default_rng(1).uniform(0.5 * p.bounds[:, 0], 0.5 * p.bounds[:, 1], (20, p.dim))
    R = p.residuals(theta)
    J = p(theta)
    finite = np.isfinite(J)
    assert finite.sum() >= 10
    np.testing.assert_allclose(np.sum(R[finite] ** 2, axis=1), J[finite], rtol=1e-12)
    assert np.all(np.isinf(R[~finite]))


def test_the_polish_never_worsens_and_keeps_the_poles_inside_the_margin():
    p = FitProblem(integrator(0.5), (1.0, 50.0), order=2, rate_ratio=2, T=1e-3)
    rng = np.random.default_rng(0)
    for theta in p.theta_from_search(rng.uniform(-1, 1, (5, p.search_bounds.shape[0]))):
        J0 = p(theta[None])[0]
        out, J, nfev = fastfit.lm_polish(p, theta)
        assert J <= J0 and J == pytest.approx(p(out[None])[0], rel=1e-12) and nfev > 1
        # |k| <= 1: the poles in the closed disc of radius 1 - pole_margin (a search often puts some on it)
        assert np.all(np.abs(out[p.n:]) <= 1.0) and p.filter(out).is_stable(margin=p.pole_margin / 2)


def test_the_numpy_bfgs_goes_on_where_lm_stalls_as_far_as_scipys():
    from fracimp_fmu.fractional.fit import polish

    p = FitProblem(integrator(0.37), (2.0, 80.0), order=3, rate_ratio=2, T=1e-3, hold_aware=True,
                   max_out_of_band_db=3.0)
    theta, J_lm, _ = fastfit.lm_polish(p, fastfit._follow(p, fastfit.warm_starts(p)[0][1], 0)[0])
    out, J, nfev = fastfit.bfgs_polish(p, theta)
    J_scipy = polish(p, theta)[1]  # scipy's BFGS, the same objective and gradient
    assert J < 0.97 * J_lm and J <= J_scipy * (1 + 1e-5), (J_lm, J, J_scipy)  # measured: 0.956 J_lm
    assert J == pytest.approx(p(out[None])[0], rel=1e-8) and p.filter(out).is_stable(margin=p.pole_margin / 2)
    assert fastfit.bfgs_polish(p, out)[1] <= J  # never worse


def test_the_shipped_map_is_sound():
    doc = json.loads(fastfit.MAP_PATH.read_text())
    kinds = {(f["kind"], f["order"], tuple(f["band_norm"]), f["hold_aware"]) for f in doc["families"]}
    assert ("integrator", 3, (1e-3, 0.1), True) in kinds and ("lowpass", 3, (1e-3, 0.1), True) in kinds
    for fam in doc["families"]:
        T = 1e-3
        band = (fam["band_norm"][0] / T, fam["band_norm"][1] / T)
        for point in fam["points"][:: 7]:
            target = fastfit._target(fam["kind"], point["x"], fam["tau_norm"], T)
            p = FitProblem(target, band, order=fam["order"], rate_ratio=fam["rate_ratio"], T=T,
                           hold_aware=fam["hold_aware"], max_out_of_band_db=fam["max_out_of_band_db"])
            theta = np.asarray(point["theta"])
            assert np.all(np.abs(theta[p.n:]) <= 1.0)  # reflection coefficients: stable by construction
            assert p(theta[None])[0] == pytest.approx(point["J"], rel=1e-4)  # sums differ by batch shape


PROBLEMS = [  # off the map's grid in r, in band, or both
    (integrator(0.83), (1.0, 100.0), dict(order=1, hold_aware=True, max_out_of_band_db=3.0)),
    (integrator(0.42), (2.0, 70.0), dict(order=1, hold_aware=True, max_out_of_band_db=3.0)),
    (integrator(1.37), (40.0, 400.0), dict(order=1)),
    (integrator(0.62), (1.0, 60.0), dict(order=2)),
]


@pytest.mark.parametrize("target, band, options", PROBLEMS, ids=["r0.83", "r0.42 2-70", "r1.37 40-400", "r0.62 n2"])
def test_the_fast_fit_is_as_good_as_the_full_gspo(target, band, options):
    fast = fastfit.fit_fast(target, band, rate_ratio=2, T=1e-3, **options)
    full = fit_multirate(target, band, rate_ratio=2, T=1e-3, **options)
    assert fast.method == "warm-start"
    assert fast.errors.J <= 1.05 * full.errors.J, (fast.errors.J, full.errors.J)
    assert fast.filter.is_stable(margin=0.5e-3) and fast.seconds < full.seconds


def test_without_a_near_warm_start_the_route_is_gspo():
    assert fastfit.warm_starts(FitProblem(integrator(0.5), (1.0, 50.0), order=1, rate_ratio=9, T=1e-3)) == []
    assert fastfit.warm_starts(FitProblem(differentiator(0.5), (1.0, 50.0), order=1)) == []
    res = fastfit.fit_fast(differentiator(0.5), (1.0, 50.0), order=1, rate_ratio=2, T=1e-3, progress=False)
    assert res.method == "gspo" and res.filter.is_stable()
    assert fastfit.warm_starts(FitProblem(lowpass(0.5, 0.5), (1.0, 100.0), order=3, hold_aware=True)) == []
    near = fastfit.warm_starts(FitProblem(lowpass(0.5, 0.02), (1.0, 100.0), order=3, hold_aware=True))
    assert near and near[0][1]["tau_norm"] == 10.0  # tau_q / T_in = 20: continued from the mapped 10


# Full GSPO fits of problems beyond the m = 2 map's first families, made once (slow) by
# `python bench/fit.py --references tests/data/fit_references.json`: the independent truth here.
REFERENCES = json.loads((Path(__file__).parent / "data" / "fit_references.json").read_text())["problems"]
SERVED = ["r0.8 1-100 n3 m3", "r0.37 2-80 n3 m3",  # the map's m = 3 family (r = 1.33: 1.32x, see bench/fit.py)
          "r0.8 1-100 n3 m4", "r0.6 1-100 n3 m4", "r0.8 1-100 n2 m4", "q0.5 tau10ms 1-100 n3 m4",  # m = 2, mapped
          "r0.8 1-100 n2 m3", "r1.3 1-100 n2 m5", "r0.8 1-100 n2 m6",  # m = 6: its negative pole flipped
          "r0.8 1-100 n1 m7", "r0.8 1-100 n1 m8"]


def _reference(name):
    e = REFERENCES[name]
    target = integrator(e["x"]) if e["kind"] == "integrator" else lowpass(e["x"], e["tau"])
    return target, tuple(e["band_hz"]), dict(order=e["n"], rate_ratio=e["m"], T=e["T"], hold_aware=True,
                                             max_out_of_band_db=e["max_out_of_band_db"])


@pytest.mark.parametrize("name", SERVED)
def test_off_the_first_families_the_fast_fit_is_as_good_as_the_stored_full_gspo(name):
    target, band, options = _reference(name)
    res = fastfit.fit_fast(target, band, **options)
    assert res.method == "warm-start" and res.filter.is_stable()
    assert res.errors.J <= 1.05 * REFERENCES[name]["J"], (res.errors.J, REFERENCES[name]["J"])


@pytest.mark.parametrize("name", ["r0.8 1-100 n4 m2", "r0.8 1-100 n3 m2 T5ms", "r0.8 1-100 n3 m5"])
def test_where_no_family_serves_a_problem_no_warm_start_is_offered(name):
    """Order 4 in the FMUs' objective, T_in far from 1 ms (the T_in = 5 ms problem's top edge, in f T, is 5x
    the map's: continued, it reached 15.8x GSPO's J), order 3 at rate ratio 5 (mapped from m = 2: 1.74x), a
    rate ratio above 8: route "gspo"."""
    target, band, options = _reference(name)
    assert fastfit.warm_starts(FitProblem(target, band, **options)) == []
    assert fastfit.warm_starts(FitProblem(target, band, **{**options, "rate_ratio": 16})) == []


@pytest.mark.parametrize("m", [2, 3, 5, 8])
def test_moving_a_filter_to_another_rate_ratio_keeps_its_continuous_time_poles(m):
    T = 1e-3
    p2 = FitProblem(integrator(0.8), (1.0, 100.0), order=2, rate_ratio=2, T=T, hold_aware=True,
                    max_out_of_band_db=3.0)
    theta2 = np.asarray(REFERENCES["r0.8 1-100 n2 m4"]["theta"])[:2]  # a numerator; the poles below
    poles = np.array([0.99, 0.95 * np.exp(0.4j), 0.95 * np.exp(-0.4j), -0.7])
    k = fit.reflection_from_poly(np.poly(poles / (1 - p2.pole_margin)).real)
    pm = FitProblem(integrator(0.8), (1.0, 100.0), order=2, rate_ratio=m, T=T)
    moved = pm.filter(fastfit.map_rate(p2, np.concatenate([theta2, k]), m))
    s = np.log(poles[:3].astype(complex)) * 2 / T  # the continuous-time poles of the three not at -0.7
    want = np.concatenate([np.exp(s * T / m), [-0.7 ** (2 / m)], np.zeros(2 * (m - 2))])
    got = moved.poles()
    assert got.size == want.size
    for w in want:  # each wanted pole is there (the zeros at 0 of a multiple root: to its m-th root of 1e-16)
        assert np.min(np.abs(got - w)) < (1e-6 if w != 0 else 1e-16 ** (1 / (2 * (m - 2)))), (w, got)
    np.testing.assert_allclose(moved.num / moved.num[0], np.concatenate([[1.0], theta2]), rtol=1e-12)
    near_one = pm.filter(fastfit.map_rate(p2, np.concatenate([theta2, fit.reflection_from_poly(
        np.poly(np.array([0.9989, 0.5, 0.3, 0.1]) / (1 - p2.pole_margin)).real)]), m))
    assert np.max(np.abs(near_one.poles())) <= 1 - p2.pole_margin  # 0.9989^(2/m) beyond the margin: put on it
