"""The multirate fit (fractional/fit.py, fit_reference.py) and ``fracimp fit``, against independent truths:
``np.roots`` for stability, :func:`metrics.evaluate` for errors, the paper's Fig. 2 coefficients, and a
differential evolution over the raw coefficients that shares nothing with the fit's parametrisation."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import optimize

from fracimp_fmu.fractional import differentiator, evaluate, frequency_grid, integrator, lowpass, published
from fracimp_fmu.fractional import fastfit
from fracimp_fmu.fractional.fit import (FitProblem, default_pole_margin, fit_multirate, poly_from_reflection,
                                        reflection_from_poly)
from fracimp_fmu.fractional.fit_reference import fit_multirate_de
from fracimp_fmu.fractional.metrics import log_ratio_errors

ROOT = Path(__file__).resolve().parents[1]
BAND_A, BAND_B = published.FIG2["a"].band, published.FIG2["b"].band
JSON_KEYS = {"num", "den", "order", "rate_ratio", "T", "band_hz", "rms_gain_db", "rms_phase_deg", "max_gain_db",
             "max_phase_deg", "J", "stable", "seed", "objective", "target", "scale"}


@pytest.fixture(scope="module")
def fit_a():
    return fit_multirate(integrator(0.5), BAND_A, order=1, rate_ratio=2, T=1e-3, seed=0)


# -- the reflection-coefficient parametrisation -------------------------------------------------------------
def test_reflection_coefficients_in_the_open_disc_give_stable_polynomials_and_round_trip():
    k = np.random.default_rng(0).uniform(-1.0, 1.0, (200, 6))
    a = poly_from_reflection(k)
    assert a.shape == (200, 7) and np.all(a[:, 0] == 1.0)
    assert max(np.max(np.abs(np.roots(row))) for row in a) < 1.0
    assert np.allclose(np.array([reflection_from_poly(row) for row in a]), k, atol=1e-9)


def test_reflection_coefficients_of_a_known_polynomial():
    # (1 - 0.5 x)(1 + 0.3 x) = 1 - 0.2 x - 0.15 x^2: k_2 = a_2, k_1 = a_1 / (1 + a_2) (Levinson, by hand).
    assert np.allclose(reflection_from_poly([1.0, -0.2, -0.15]), [-0.2 / 0.85, -0.15])
    assert np.allclose(poly_from_reflection([-0.2 / 0.85, -0.15]), [1.0, -0.2, -0.15])


def test_a_reflection_coefficient_outside_the_disc_means_a_root_outside():
    k = np.array([0.3, -1.2, 0.5])
    assert np.max(np.abs(np.roots(poly_from_reflection(k)))) > 1.0
    with pytest.raises(ValueError, match="root on or outside"):
        reflection_from_poly(poly_from_reflection(k))
    with pytest.raises(ValueError, match="root on or outside"):
        reflection_from_poly(published.FIG2["b"].filter.den)  # the paper's set (b), |p| = 1.0147


@pytest.mark.parametrize("m", [2, 5, 8, 9, 16, 64])
def test_the_default_margin_keeps_rate_ratio_8s_slowest_pole_above_it(m):
    """1e-3 on the fast-rate poles up to rate ratio 8; above, the radius rho with rho^m = 0.999^8 (the slowest
    admissible continuous-time pole -m ln(rho) / T stays 8.0 rad/s at T = 1 ms)."""
    margin = default_pole_margin(m)
    if m <= 8:
        assert margin == 1e-3
    else:
        assert (1 - margin) ** m == pytest.approx(0.999**8, rel=1e-13)
    assert FitProblem(integrator(0.5), BAND_B, rate_ratio=m).pole_margin == margin
    assert FitProblem(integrator(0.5), BAND_B, rate_ratio=m, pole_margin=0.01).pole_margin == 0.01


def test_every_search_point_gives_poles_inside_the_margin():
    problem = FitProblem(integrator(0.5), BAND_B, order=2, pole_margin=1e-3)
    s = np.random.default_rng(1).uniform(-1.0, 1.0, (300, 4))
    s[:40] = np.sign(s[:40])  # the box corners: every |k| = 1, poles on the margin circle, some repeated
    radius = np.array([np.max(np.abs(problem.filter(theta).poles())) for theta in problem.theta_from_search(s)])
    assert np.all(radius[40:] <= 1.0 - 1e-3 + 1e-9)
    # Corners give multiple roots ((1 + x)^4 at worst), which np.roots finds only to ~eps^(1/4).
    assert np.all(radius[:40] <= 1.0 - 1e-3 + 5e-4)


# -- the objective ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("hold_aware", [False, True])
def test_vectorised_objective_equals_the_metrics_of_the_filter_it_builds(hold_aware):
    problem = FitProblem(integrator(0.5), BAND_A, order=2, hold_aware=hold_aware)
    theta = problem.theta_from_search(np.random.default_rng(2).uniform(-1.0, 1.0, (20, 4)))
    J = problem(theta)
    for th, j in zip(theta, J):
        filt = problem.filter(th)
        e = evaluate(lambda f: filt.response(f, hold_aware=hold_aware), integrator(0.5), BAND_A)
        assert e.J == pytest.approx(j, rel=1e-9)
        for gain in (0.99, 1.01, -1.0):  # the closed-form gain and sign are the best ones
            scaled = lambda f: gain * filt.response(f, hold_aware=hold_aware)  # noqa: E731
            assert evaluate(scaled, integrator(0.5), BAND_A).J >= e.J


def test_the_search_objective_is_the_objective_at_the_projected_numerator():
    problem = FitProblem(lowpass(0.5, 0.01), (1.0, 200.0), order=2)
    s = np.random.default_rng(3).uniform(-1.0, 1.0, (30, 4))
    assert np.allclose(problem.search(s), problem(problem.theta_from_search(s)), rtol=1e-12)


# -- fits against the paper and against other optimisers ------------------------------------------------------
def test_a_non_finite_candidate_costs_inf_and_leaves_the_rest_of_its_batch_as_alone():
    # LAPACK refuses a whole batch for one non-finite row (GSPO at n = 4, m = 4 stopped on
    # "SVD did not converge"); the row is J = inf, every other row as it is evaluated alone
    problem = FitProblem(integrator(0.15), (1.0, 100.0), order=4, rate_ratio=4, T=1e-3, hold_aware=True,
                         max_out_of_band_db=3.0)
    s = np.random.default_rng(0).uniform(-1, 1, (4, problem.search_bounds.shape[0]))
    s[0], s[1] = np.nan, 1.0  # not finite; at the box's corner
    with np.errstate(all="ignore"):
        J = problem.search(s)
        alone = [problem.search(row[None, :])[0] for row in s[1:]]
    # (to rounding: a batch's products round differently; the corner's system is near singular)
    assert J[0] == np.inf and np.allclose(J[2:], alone[1:], rtol=1e-9) and np.isclose(J[1], alone[0], rtol=1e-2)


def test_fit_of_band_a_is_stable_and_beats_the_published_set(fit_a):
    published_J = evaluate(published.FIG2["a"].filter.response, integrator(0.5), BAND_A).J
    assert published_J == pytest.approx(1.712, abs=1e-3)
    e = fit_a.errors
    assert fit_a.filter.is_stable(margin=0.0) and e.J <= published_J
    assert e.rms_gain_db < 0.45 and e.rms_phase_deg < 1.3  # the paper's set: 0.42 dB, 1.24 deg
    again = evaluate(fit_a.filter.response, integrator(0.5), BAND_A)  # independent of the fit's own J
    assert again.J == pytest.approx(e.J, rel=1e-12)
    assert fit_a.filter.scale == integrator(0.5).scale(1e-3) and fit_a.filter.den[0] == 1.0
    assert fit_a.objective == "fast-rate" and fit_a.method == "gspo" and fit_a.seed == 0


def _raw_de_optimum(band, seed=0):
    """Best J of (n0, n1, d1, d2) by DE directly on the coefficients, unstable sets penalised, polished."""
    f = frequency_grid(band)
    x = np.exp(-1j * np.pi * f * 1e-3)  # fast delay at T/m = 0.5 ms
    F = integrator(0.5).response(2 * np.pi * f) / integrator(0.5).scale(1e-3)

    def J(P):
        P = np.atleast_2d(P)
        h = (P[:, :1] + P[:, 1:2] * x**2) / (1.0 + P[:, 2:3] * x + P[:, 3:4] * x**2)
        e_g, e_p = log_ratio_errors(h, F)
        stable = (np.abs(P[:, 3]) < 1.0) & (np.abs(P[:, 2]) < 1.0 + P[:, 3])  # Jury test, 2nd order
        return np.where(stable, np.mean(e_g**2, axis=1) + np.mean(e_p**2, axis=1), 1e6)

    res = optimize.differential_evolution(lambda P: J(P.T), [(0, 2), (-2, 2), (-2, 2), (-1, 1)], seed=seed,
                                          vectorized=True, updating="deferred", popsize=40, maxiter=600,
                                          tol=1e-10, polish=False)
    nm = optimize.minimize(lambda p: J(p)[0], res.x, method="Nelder-Mead",
                           options={"xatol": 1e-12, "fatol": 1e-14, "maxiter": 20000})
    return min(res.fun, nm.fun)


def test_fit_of_band_a_is_as_good_as_an_independent_search_on_the_raw_coefficients(fit_a):
    assert fit_a.errors.J <= 1.01 * _raw_de_optimum(BAND_A)


def test_fit_of_band_b_is_within_one_percent_of_differential_evolution():
    ours = fit_multirate(integrator(0.5), BAND_B, order=1, seed=0)
    de = fit_multirate_de(integrator(0.5), BAND_B, order=1, seed=0)
    assert de.method == "differential_evolution" and de.filter.is_stable()
    assert ours.filter.is_stable() and ours.errors.J <= 1.01 * de.errors.J


def test_hold_aware_fit_is_better_in_the_hold_aware_view(fit_a):
    held = fit_multirate(integrator(0.5), BAND_A, order=1, seed=0, hold_aware=True)
    assert held.objective == "hold-aware" and held.errors == held.errors_by_objective["hold-aware"]
    view = lambda filt: evaluate(lambda f: filt.response(f, hold_aware=True), integrator(0.5), BAND_A).J  # noqa
    assert view(held.filter) == pytest.approx(held.errors.J, rel=1e-12)
    assert view(held.filter) < view(fit_a.filter)
    assert fit_a.errors_by_objective["hold-aware"].J == pytest.approx(view(fit_a.filter), rel=1e-12)


def test_seeded_fits_are_bit_identical(fit_a):
    again = fit_multirate(integrator(0.5), BAND_A, order=1, seed=0)
    a, b = fit_a.to_dict(), again.to_dict()
    a.pop("seconds"), b.pop("seconds")
    assert a == b


def test_differentiator_fit_reaches_sensible_errors():
    res = fit_multirate(differentiator(0.5), (10.0, 500.0), order=2, seed=0)
    e = res.errors
    assert res.filter.is_stable() and res.filter.scale == pytest.approx((2 / 1e-3) ** 0.5)
    assert e.rms_gain_db < 1.0 and e.rms_phase_deg < 3.0 and e.max_phase_deg < 6.0
    # Independently of the library: the DTFT of the coefficients at 100 Hz against sqrt(j w).
    x = np.exp(-1j * 2 * np.pi * 100.0 * 5e-4)
    h = res.filter.scale * np.polyval(res.filter.num[::-1], x**2) / np.polyval(res.filter.den[::-1], x)
    ratio = h / np.sqrt(1j * 2 * np.pi * 100.0)
    assert abs(20 * np.log10(abs(ratio))) < 1.5 and abs(np.degrees(np.angle(ratio))) < 6.0


def test_lowpass_fit_reaches_sensible_errors():
    res = fit_multirate(lowpass(0.5, 0.01), (1.0, 200.0), order=1, seed=0)
    assert res.filter.is_stable() and res.filter.scale == 1.0
    assert res.errors.rms_gain_db < 0.3 and res.errors.rms_phase_deg < 1.2
    assert res.filter.dc_gain() == pytest.approx(1.0, abs=0.05)  # (tau s + 1)^-q is 1 at DC


def test_out_of_band_limit_is_met_where_the_plain_fit_rings():
    """s^-0.25 on 1-100 Hz, n = 3, hold-aware: the plain fit peaks ~11 dB above the target near the fast
    Nyquist; with a 3 dB limit the gain stays within it on a fine grid (not the fit's own), in-band as good."""
    fine = np.linspace(100.0, 999.9, 6000)
    peak = lambda res: float(np.max(20 * np.log10(np.abs(  # noqa: E731
        res.filter.response(fine, hold_aware=True) / integrator(0.25).response(2 * np.pi * fine)))))
    options = dict(order=3, rate_ratio=2, T=1e-3, hold_aware=True, seed=0)
    plain = fit_multirate(integrator(0.25), (1.0, 100.0), **options)
    limited = fit_multirate(integrator(0.25), (1.0, 100.0), max_out_of_band_db=3.0, **options)
    assert plain.max_out_of_band_db is None and plain.out_of_band_db is None and peak(plain) > 8.0
    assert limited.max_out_of_band_db == 3.0 and peak(limited) < 3.0
    assert limited.out_of_band_db == pytest.approx(peak(limited), abs=0.3)  # the fit's coarser grid
    assert limited.errors.J < 1.5 * plain.errors.J and limited.filter.is_stable()
    assert limited.to_dict()["max_out_of_band_db"] == 3.0


def test_to_dict_is_json_with_the_documented_conventions(fit_a):
    d = json.loads(json.dumps(fit_a.to_dict()))
    assert JSON_KEYS <= set(d)
    assert d["num"] == fit_a.filter.num.tolist() and d["den"][0] == 1.0 and len(d["den"]) == 3
    assert d["band_hz"] == [50.0, 500.0] and d["stable"] is True and d["target"]["kind"] == "integrator"
    assert d["errors_by_objective"]["fast-rate"]["J"] == d["J"]


@pytest.mark.parametrize("args, name", [
    (dict(target=integrator(0.5), band=(500.0, 50.0)), "band"),
    (dict(target=integrator(0.5), band=(50.0, 50.0)), "band"),
    (dict(target=integrator(0.5), band=(50.0, 1500.0)), "band upper edge"),
    (dict(target=integrator(0.5), band=BAND_A, order=0), "order"),
    (dict(target=integrator(0.5), band=BAND_A, order=1.5), "order"),
    (dict(target=integrator(0.5), band=BAND_A, rate_ratio=1), "rate_ratio"),
    (dict(target=integrator(0.5), band=BAND_A, pole_margin=0.0), "pole_margin"),
    (dict(target=0.5, band=BAND_A), "target"),
    (dict(target=integrator(0.5), band=BAND_A, max_out_of_band_db=float("inf")), "max_out_of_band_db"),
])
def test_bad_input_is_refused_naming_the_argument(args, name):
    with pytest.raises(ValueError, match=name):
        fit_multirate(**args)


def test_bad_fractional_order_is_refused_by_the_target():
    for r in (0.0, 2.0, -0.5):
        with pytest.raises(ValueError, match="r = "):
            integrator(r)


# -- the command line and the benchmark ---------------------------------------------------------------------
def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "fracimp_fmu.cli", "fit", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=120)


def test_cli_fit_prints_the_fit_and_writes_its_json(tmp_path, fit_a):
    out = tmp_path / "sub" / "fit.json"
    proc = _cli("--order", "0.5", "--band", "50", "500", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    d = json.loads(out.read_text())
    assert JSON_KEYS <= set(d) and d["num"] == fit_a.filter.num.tolist()  # same seed, same fit
    assert "J = 1.6826" in proc.stdout and "fit s^-0.5" not in proc.stdout  # progress goes to stderr
    assert "fit s^-0.5" in proc.stderr


@pytest.mark.parametrize("args, option", [
    (["--order", "2.5", "--band", "1", "50"], "--order"),
    (["--order", "0.5", "--band", "50", "5"], "--band"),
    (["--order", "0.5", "--band", "1", "5000"], "--band"),
    (["--order", "0.5", "--band", "1", "50", "--n", "0"], "--n"),
    (["--order", "0.5", "--band", "1", "50", "--rate-ratio", "1"], "--rate-ratio"),
    (["--order", "0.5", "--band", "1", "50", "--kind", "lowpass"], "--tau"),
    (["--order", "x", "--band", "1", "50"], "--order"),
    (["--order", "0.5", "--band", "1", "50", "--max-out-of-band-db", "nan"], "--max-out-of-band-db"),
    (["--order", "0.5", "--band", "1", "50", "--n", "7"], "--n"),
    (["--order", "0.5", "--band", "1", "50", "--json", "/proc/none/fit.json"], "--json"),  # before the fit
])
def test_cli_bad_input_is_one_line_naming_the_option_with_status_2(args, option):
    proc = _cli(*args, "--no-progress")
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0] and "Traceback" not in proc.stderr


def test_cli_fit_method_fast_takes_the_fast_route_and_says_which():
    problem = ["--order", "0.83", "--band", "1", "100", "--hold-aware", "--max-out-of-band-db", "3", "--no-progress"]
    fast = _cli(*problem, "--method", "fast")
    assert fast.returncode == 0, fast.stderr
    assert "(warm-start, seed 0" in fast.stdout and "route:                     fast fit: a warm start" in fast.stdout
    expected = fastfit.fit_fast(integrator(0.83), (1.0, 100.0), hold_aware=True, max_out_of_band_db=3.0)
    assert f"J = {expected.errors.J:.6g}" in fast.stdout  # the library's fast fit, nothing else
    moved = _cli(*problem, "--rate-ratio", "3", "--method", "fast", "--band", "1", "400")  # from rate ratio 2
    assert moved.returncode == 0 and "(neighbour, seed 0" in moved.stdout and "nearest solved neighbour" in moved.stdout
    far = _cli(*problem, "--rate-ratio", "3", "--method", "fast", "--band", "0.001", "0.1")  # nothing near
    assert far.returncode == 0 and "(gspo, seed 0" in far.stdout and "GSPO (global search)" in far.stdout


def test_cli_help_gives_the_ranges_and_why_n_is_bounded():
    proc = _cli("--help")
    text = " ".join(proc.stdout.split())
    assert "0 < R < 2 for s^-R and s^R" in text and "filter order n, 1 to 6" in text and "(m n)^2" in text


def test_bench_quick_runs_and_writes_its_json(tmp_path):
    out = tmp_path / "fit.json"
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / "fit.py"), "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    assert {r["method"] for r in result["rows"]} == {"fast", "de", "multistart", "gspo"}
    assert all(c["ok"] for c in result["checks"] if "time" not in c["name"])
