"""GSPO (fractional/gspo.py) on functions whose minima are known analytically."""

import numpy as np
import pytest

from fracimp_fmu.fractional.gspo import gspo_minimize


def rosenbrock(X):
    return np.sum(100.0 * (X[:, 1:] - X[:, :-1] ** 2) ** 2 + (1.0 - X[:, :-1]) ** 2, axis=1)


def rastrigin(X):
    return 10.0 * X.shape[1] + np.sum(X**2 - 10.0 * np.cos(2 * np.pi * X), axis=1)


SHIFT = np.array([0.3, -1.2, 2.5, 0.7, -0.4])


def shifted_sphere(X):
    return np.sum((X - SHIFT) ** 2, axis=1)


def test_shifted_sphere_minimum_is_found():
    res = gspo_minimize(shifted_sphere, [(-3.0, 3.0)] * 5, seed=0)
    assert np.allclose(res.x, SHIFT, atol=1e-6) and res.fun < 1e-12


@pytest.mark.parametrize("seed", range(4))
def test_rosenbrock_valley_is_followed_to_its_minimum(seed):
    res = gspo_minimize(rosenbrock, [(-2.0, 2.0)] * 2, seed=seed)
    assert np.allclose(res.x, 1.0, atol=1e-5) and res.fun < 1e-10


def test_golden_section_beats_plain_pso_on_a_curved_valley():
    # Same seeds, same iterations: the golden section is what the "GS" in GSPO must buy.
    kw = dict(max_iter=500, patience=10**6, topology="global")
    gspo = [gspo_minimize(rosenbrock, [(-2.0, 2.0)] * 3, seed=s, **kw).fun for s in range(5)]
    pso = [gspo_minimize(rosenbrock, [(-2.0, 2.0)] * 3, seed=s, gs_evals=0, **kw).fun for s in range(5)]
    assert np.median(gspo) < np.median(pso) / 10


def test_multimodal_rastrigin_global_minimum_with_restarts():
    res = gspo_minimize(rastrigin, [(-5.12, 5.12)] * 2, seed=0, restarts=3)
    assert np.allclose(res.x, 0.0, atol=1e-6) and res.fun < 1e-9


def test_seeded_runs_are_bit_identical_and_seeds_matter():
    a, b = (gspo_minimize(rosenbrock, [(-2.0, 2.0)] * 3, seed=7, max_iter=80) for _ in range(2))
    assert np.array_equal(a.x, b.x) and a.fun == b.fun and np.array_equal(a.history, b.history)
    c = gspo_minimize(rosenbrock, [(-2.0, 2.0)] * 3, seed=8, max_iter=80)
    assert not np.array_equal(a.history, c.history)


def test_one_vectorised_call_per_iteration_inside_the_box():
    calls = []

    def fun(X):
        calls.append(X.copy())
        return shifted_sphere(X)

    lo, hi = np.full(5, -1.0), np.full(5, 1.0)  # SHIFT lies partly outside: the optimum is on the box
    res = gspo_minimize(fun, np.column_stack([lo, hi]), seed=1, max_iter=200, patience=10**6, swarm=30)
    assert len(calls) == res.nit + 1  # the first swarm, then one batch per iteration
    assert all(X.ndim == 2 and X.shape[1] == 5 and X.shape[0] >= 30 for X in calls)
    pts = np.vstack(calls)
    assert pts.shape[0] == res.nfev and np.all(pts >= lo) and np.all(pts <= hi)
    assert np.allclose(res.x, np.clip(SHIFT, lo, hi), atol=1e-6)


def test_history_is_monotone_and_ends_at_the_result():
    res = gspo_minimize(rosenbrock, [(-2.0, 2.0)] * 2, seed=3, max_iter=60, restarts=2, patience=10)
    assert res.history.size == res.nit + 1 and np.all(np.diff(res.history) <= 0)
    assert res.history[-1] == res.fun == res.run_fun.min()


def test_stall_rule_and_restarts():
    flat = lambda X: np.ones(X.shape[0])  # noqa: E731 - nothing ever improves
    res = gspo_minimize(flat, [(0.0, 1.0)] * 2, seed=0, patience=15, max_iter=1000)
    assert res.message == "stall" and res.nit == 15 and res.run_fun.size == 1
    res = gspo_minimize(flat, [(0.0, 1.0)] * 2, seed=0, patience=15, max_iter=1000, restarts=2)
    assert res.message == "stall" and res.nit == 45 and res.run_fun.size == 3
    res = gspo_minimize(flat, [(0.0, 1.0)] * 2, seed=0, patience=15, max_iter=20, restarts=5)
    assert res.message == "max_iter" and res.nit == 20


def test_callback_can_stop_and_progress_goes_to_stderr(capsys):
    seen = []
    res = gspo_minimize(shifted_sphere, [(-3.0, 3.0)] * 5, seed=0,
                        callback=lambda nit, nfev, f, x: seen.append((nit, f)) or nit == 5)
    assert res.message == "callback" and res.nit == 5 and [s[0] for s in seen] == [1, 2, 3, 4, 5]
    gspo_minimize(shifted_sphere, [(-3.0, 3.0)] * 5, seed=0, max_iter=10, progress=True)
    out, err = capsys.readouterr()
    assert out == "" and "GSPO" in err and err.endswith("\n")


def test_non_finite_values_are_treated_as_worst():
    # NaN where x_0 < 0.5: the minimum over the rest is on that edge, at (0.5, SHIFT[1:]).
    fun = lambda X: np.where(X[:, 0] < 0.5, np.nan, shifted_sphere(X))  # noqa: E731
    res = gspo_minimize(fun, [(-3.0, 3.0)] * 5, seed=0)
    assert np.isfinite(res.fun) and np.allclose(res.x, np.r_[0.5, SHIFT[1:]], atol=1e-4)


@pytest.mark.parametrize("kwargs, name", [
    (dict(bounds=[(1.0, 0.0)]), "bounds"),
    (dict(bounds=[(0.0, np.inf)]), "bounds"),
    (dict(swarm=2), "swarm"),
    (dict(gs_evals=1), "gs_evals"),
    (dict(max_iter=-1), "max_iter"),
    (dict(restarts=0.5), "restarts"),
    (dict(topology="star"), "topology"),
])
def test_bad_arguments_are_refused_by_name(kwargs, name):
    kwargs = {"bounds": [(0.0, 1.0)], **kwargs}
    with pytest.raises(ValueError, match=name):
        gspo_minimize(shifted_sphere, **kwargs)
