"""The fast fit (fracimp_fmu.fractional.fastfit): the residuals are J's, the polish keeps stability and never
worsens, the shipped map is sound, and the fast fit's J matches the full GSPO's on problems off the map."""

import json
from pathlib import Path

import numpy as np
import pytest

from fracimp_fmu.fractional import differentiator, integrator, lowpass
from fracimp_fmu.fractional import fastfit, starts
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
    assert J < 0.99 * J_lm and J <= J_scipy * (1 + 1e-5), (J_lm, J, J_scipy)  # measured: 0.976 J_lm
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
            assert p(theta[None])[0] == pytest.approx(point["J"], rel=1e-6)  # sums differ by batch shape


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
SERVED = ["r0.8 1-100 n3 m3", "r0.37 2-80 n3 m3", "r1.33 1-100 n3 m3",  # the map's families at m = 3 to 8
          "r0.8 1-100 n3 m4", "r0.6 1-100 n3 m4", "r0.8 1-100 n2 m4", "r0.8 1-100 n2 m3", "r1.3 1-100 n2 m5",
          "r0.8 1-100 n2 m6", "r0.8 1-100 n1 m7", "r0.8 1-100 n1 m8", "r0.8 1-100 n3 m5", "r0.8 1-100 n3 m6",
          "r0.8 1-100 n3 m7", "r0.8 1-100 n3 m8", "r0.5 1-100 n3 m6",
          "r0.8 1-100 n3 m2 T0.1ms", "r0.8 1-100 n3 m2 T5ms",  # and at T_in = 0.1, 5 ms
          "r1.33 0.5-150 n2 m2", "r1.33 0.5-150 n3 m2",  # a wide band
          "r0.8 1-100 n4 m2", "r0.5 1-100 n4 m2",  # order 4: the map's exact points, and within their reach
          "r0.62 1-100 n4 m2", "r0.83 1-100 n4 m2",  # (r = 1.13: 1.073x; GSPO's seeds differ by 19 % near it)
          "r0.8 1-100 n5 m2",  # order 5: its points only
          "r1.3 1-100 n4 m3", "r0.62 1-100 n4 m3",  # order 4 at rate ratio 3 (r = 0.83: 1.069x)
          "r0.5 1-100 n4 m4", "r0.8 1-100 n4 m4", "r0.62 1-100 n4 m4",  # and at 4 (r = 0.83: 1.065x)
          "r0.83 1-100 n4 m2 T5ms", "r0.62 1-100 n4 m2 T2.5ms", "r0.83 1-100 n4 m2 T0.1ms"]  # other T_in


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


@pytest.fixture
def rate_ratio_2_only(monkeypatch):
    """The map without its families at other rate ratios, as for a rate ratio beyond the map."""
    monkeypatch.setattr(fastfit, "_map", {k: v for k, v in fastfit._load_map().items() if k[2] == 2})


@pytest.mark.parametrize("name", ["r0.8 1-100 n3 m5", "r0.8 1-100 n2 m8", "q0.5 tau10ms 1-100 n3 m4"])
def test_from_rate_ratio_2_the_neighbour_route_is_as_good_as_the_stored_full_gspo(name, rate_ratio_2_only):
    """Measured: 0.998x, 1.001x and (the DOB's Q part) 0.33x GSPO's J, in 4-11 s against GSPO's 300, 400, 7 s."""
    target, band, options = _reference(name)
    assert fastfit.warm_starts(FitProblem(target, band, **options)) == []
    res = fastfit.fit_fast(target, band, **options)
    assert res.method == "neighbour" and res.filter.is_stable()
    assert res.errors.J <= 1.05 * REFERENCES[name]["J"], (res.errors.J, REFERENCES[name]["J"])


def test_at_a_multiple_of_8_the_fit_starts_from_rate_ratio_8_embedded():
    """Order 3, r = 0.8 at rate ratio 16: the m = 8 family's filter with its denominator in x^2 (the default
    margins make it the same filter, fit.default_pole_margin), polished. Measured: J = 5.14 in 1.1 s, 1.03x
    the full GSPO's at 8 (4.99; with the margin 1e-3 at 16 it was 50)."""
    problem = FitProblem(integrator(0.8), (1.0, 100.0), order=3, rate_ratio=16, T=1e-3, hold_aware=True,
                         max_out_of_band_db=3.0)
    m0, n0, point = fastfit.neighbour(problem)
    assert (m0, n0, point["x"]) == (8, 3, 0.8)
    res = fastfit.fit_fast(integrator(0.8), (1.0, 100.0), order=3, rate_ratio=16, T=1e-3, hold_aware=True,
                           max_out_of_band_db=3.0)
    assert res.method == "neighbour" and res.filter.rate_ratio == 16
    assert res.filter.is_stable(res.pole_margin * (1 - 1e-4))  # within the margin circle (its poles may be on it)
    assert res.pole_margin == pytest.approx(5e-4, rel=1e-3)
    assert res.errors.J <= 1.1 * REFERENCES["r0.8 1-100 n3 m8"]["J"], res.errors.J


def test_the_polish_starts_where_it_is_told_with_many_poles_on_the_margin():
    """At rate ratio 11 the start from rate ratio 8 has most of its 33 poles on the margin circle: clipping every
    |k| to 1 - 1e-6 changes its J 30-fold (measured 5.8 to 170), so FitProblem.to_free clips only as far as J
    allows."""
    options = dict(order=3, T=1e-3, hold_aware=True, max_out_of_band_db=3.0)
    base = FitProblem(integrator(0.8), (1.0, 100.0), rate_ratio=8, **options)
    to = FitProblem(integrator(0.8), (1.0, 100.0), rate_ratio=11, **options)
    theta = starts.by_hold_zero(base, np.asarray(fastfit.warm_starts(base)[0][1]["theta"]), to)
    J = to(theta[None])[0]
    assert to(to.from_free(to.to_free(theta, 1e-6)[None]))[0] > 10 * J
    assert to(to.from_free(to.to_free(theta)[None]))[0] == pytest.approx(J, rel=1e-6)
    out, J_out, _ = fastfit.lm_polish(to, theta)
    assert J_out < J


BEYOND = ["r0.8 1-100 n1 m11", "r0.8 1-100 n1 m12", "r0.8 1-100 n1 m16", "r0.8 1-100 n2 m10",
          "r0.8 1-100 n2 m11", "r0.8 1-100 n3 m9"]


@pytest.mark.parametrize("name", BEYOND)
def test_beyond_rate_ratio_8_the_neighbour_route_is_as_good_as_the_stored_full_gspo(name):
    """From rate ratio 8 (by_hold_zero; embedded at 16). Measured, J against GSPO's: order 1 1.000-1.0005x,
    order 2 at 10 and 11 0.9998x and 1.041x, order 3 at 9 1.042x, each in 0.1-0.2 s against GSPO's 12-1326 s."""
    target, band, options = _reference(name)
    res = fastfit.fit_fast(target, band, **options)
    assert res.method == "neighbour" and res.filter.is_stable()
    assert res.errors.J <= 1.05 * REFERENCES[name]["J"], (res.errors.J, REFERENCES[name]["J"])


def test_a_higher_order_starts_from_the_lower_one_and_is_no_worse():
    """Order 4 at rate ratio 5 (no order-4 family there), r off the 0.05 grid: among the starts, the order-3
    family's filter with a cancelled pole-zero pair, polished (its J can only go down from the order-3
    filter's: the start has that J exactly)."""
    options = dict(rate_ratio=5, T=1e-3, hold_aware=True, max_out_of_band_db=3.0)
    n3 = fastfit.fit_fast(integrator(0.83), (1.0, 100.0), order=3, **options)
    n4 = fastfit.fit_fast(integrator(0.83), (1.0, 100.0), order=4, **options)
    assert (n3.method, n4.method) == ("warm-start", "neighbour")
    assert n4.filter.order == 4 and n4.filter.is_stable() and n4.errors.J <= n3.errors.J * (1 + 1e-6)


def test_order_4_above_rate_ratio_4_starts_from_4_from_2_and_from_order_3_and_keeps_the_best():
    """Order 4 at rate ratio 5, r = 0.8: from the order-4 family at rate ratio 4 (the nearest lower rate ratio
    with a family of the order), from the one at 2, and from order 3 at 5, the best kept, never worse than
    order 3. Measured: J = 0.193, 1.20x the stored full GSPO's (from rate ratio 2 alone before: 0.283, 1.76x);
    issue 13 stays open on order 4 above rate ratio 4."""
    target, band, options = _reference("r0.8 1-100 n4 m5")
    problem = FitProblem(target, band, **options)
    assert [(m0, n0) for m0, n0, _ in fastfit.neighbours(problem)] == [(4, 4), (2, 4), (5, 3)]
    res = fastfit.fit_fast(target, band, **options)
    n3 = fastfit.fit_fast(target, band, **{**options, "order": 3})
    assert res.method == "neighbour" and res.errors.J <= n3.errors.J * (1 + 1e-6)
    assert res.errors.J <= 1.25 * REFERENCES["r0.8 1-100 n4 m5"]["J"], res.errors.J


def test_where_no_family_serves_a_problem_no_warm_start_is_offered():
    """Order 4 in the FMUs' objective at rate ratio 2 on another band than the exact family's, order 5 off its
    family's points, order 6 (a raised order 3 reached 2.9x GSPO's J at order 4), a band 100x below every
    mapped one: route "gspo"; at a rate ratio beyond the map no warm start either. The order-4 family serves
    every r within 0.0125 of its points, the order-5 one its points only."""
    target, band, options = _reference("r0.8 1-100 n4 m2")
    for r in (0.8, 0.83, 1.13):
        near = fastfit.warm_starts(FitProblem(integrator(r), band, **options))
        assert near and all(abs(p["x"] - r) <= 0.0125 + 1e-9 for _, p in near)
    assert fastfit.warm_starts(FitProblem(integrator(0.825), band, **{**options, "order": 5})) != []
    for problem in (FitProblem(target, (1.0, 80.0), **options), FitProblem(target, band, **{**options, "order": 6}),
                    FitProblem(integrator(0.83), band, **{**options, "order": 5}),
                    FitProblem(target, (1e-3, 0.1), **{**options, "order": 3})):
        assert fastfit.warm_starts(problem) == [] and fastfit.neighbour(problem) is None
    assert fastfit.warm_starts(FitProblem(target, band, **{**options, "rate_ratio": 16})) == []


@pytest.mark.parametrize("m", [9, 12, 13])
def test_beyond_rate_ratio_8_a_fit_starts_from_rate_ratio_8_by_hold_zero(m):
    """Order 3, r = 0.8: the m = 8 family's poles moved with their hold zeros (starts.by_hold_zero). Measured:
    J = 5.25, 5.15, 5.26 in 0.2-0.4 s (from rate ratio 2, before: 5.3-11.6 in 12 s); 4.99 at 8 by GSPO."""
    problem = FitProblem(integrator(0.8), (1.0, 100.0), order=3, rate_ratio=m, T=1e-3, hold_aware=True,
                         max_out_of_band_db=3.0)
    m0, n0, point = fastfit.neighbour(problem)
    assert (m0, n0, point["x"]) == (8, 3, 0.8)
    res = fastfit.fit_fast(integrator(0.8), (1.0, 100.0), order=3, rate_ratio=m, T=1e-3, hold_aware=True,
                           max_out_of_band_db=3.0)
    assert res.method == "neighbour" and res.filter.rate_ratio == m
    assert res.filter.is_stable(res.pole_margin * (1 - 1e-4))  # within the margin circle (its poles may be on it)
    assert res.errors.J <= 1.1 * REFERENCES["r0.8 1-100 n3 m8"]["J"], res.errors.J


@pytest.mark.parametrize("m", [2, 5, 16])
def test_the_poles_found_by_newton_from_a_centre_are_the_eigenvalues(m):
    """The polish's finite-difference batches take their poles' angles by two Newton steps from the centre's
    poles (FitProblem.pole_angles): J as with an eigenvalue problem per row."""
    p = FitProblem(integrator(0.8), (1.0, 100.0), order=3, rate_ratio=m, T=1e-3, hold_aware=True,
                   max_out_of_band_db=3.0)
    rng = np.random.default_rng(m)
    theta = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-0.9, 0.9, 3 * m)])
    phi = p.to_free(theta)
    batch = p.from_free(np.vstack([phi, phi + np.diag(1e-7 * np.maximum(1.0, np.abs(phi)))]))
    angles = p.pole_angles(batch, p.poles(theta[None])[0])
    assert angles.shape == (p.dim + 1, 3 * m)
    np.testing.assert_allclose(p(batch, angles), p(batch), rtol=1e-10)
    np.testing.assert_allclose(p.residuals(batch, angles), p.residuals(batch), rtol=1e-8, atol=1e-10)
    assert FitProblem(integrator(0.8), (1.0, 100.0), order=3, rate_ratio=m, T=1e-3).pole_angles(batch, None) is None


def test_gspo_points_replaces_the_points_in_its_span_where_gspo_is_better():
    fam = {"kind": "integrator", "tau_norm": None, "band_norm": [1e-3, 0.1], "rate_ratio": 2, "order": 1,
           "hold_aware": True, "max_out_of_band_db": 3.0,
           "points": [{"x": x, "theta": [0.0, 0.1, 0.1], "J": None} for x in (0.5, 0.8)]}
    for p in fam["points"]:
        p["J"] = float(fastfit._family_problem(fam, p["x"])(np.array([p["theta"]]))[0])
    out = fastfit.gspo_points(fam, 0.7, 0.9, progress=False)
    assert out["points"][0] == fam["points"][0]  # outside the span: as it was
    gspo = fit_multirate(integrator(0.8), (1.0, 100.0), order=1, rate_ratio=2, T=1e-3, hold_aware=True,
                         max_out_of_band_db=3.0)
    assert out["points"][1]["J"] < fam["points"][1]["J"]
    assert out["points"][1]["J"] == pytest.approx(gspo.errors.J, rel=1e-6)
