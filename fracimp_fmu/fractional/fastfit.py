"""Fast multirate fits: warm starts from a precomputed map, followed to the problem by a local polish.

A GSPO fit (:func:`~.fit.fit_multirate`) searches globally and takes seconds (n = 3: about 12 s). Most
problems a controller meets are close to one already solved, so :func:`fit_fast`

1. looks up the nearest solved problems in the shipped map ``data/warm_starts.json`` (families of equal
   target kind, order ``n``, rate ratio, objective and out-of-band limit; in a family, points over the
   target's order ``r`` on a dense grid, for a few bands in normalised frequency ``f T``);
2. follows each of them to the problem asked for by continuation: ``r`` and the band edges move in small
   steps, each polished by :func:`lm_polish` (Levenberg–Marquardt on :meth:`FitProblem.residuals`, numpy
   only, in the free space of the stability-by-construction parametrisation, so every iterate keeps its
   poles inside the margin circle);
3. keeps the best, unless it is poor (its J above :data:`POOR` times the mapped ones it came from): then it
   runs GSPO with the budget of :func:`~.fit.fit_multirate`, then the same polish (route ``"gspo"``).

Where no family of the problem's rate ratio and order is near, the problem's nearest solved neighbour
(:func:`neighbours`: a lower rate ratio at its order, else a lower order) is followed to its target and band,
then moved to its rate ratio and raised to its order by the starts of :mod:`.starts`, each polished
(route ``"neighbour"``). At rate ratio 2 a higher order is left to GSPO (a raised order 3 reached 2.9x
its J at order 4). Only where nothing is near (another target kind, a band more than :data:`NEAR_BAND`
times from every mapped one or a top edge more than :data:`NEAR_TOP` times above it) does it run GSPO.

``FitResult.method`` says which route was taken. Everything here needs numpy only: an FMU fits with it
where scipy is not installed, and every host gets the same filter for the same problem. Every route ends
with :func:`bfgs_polish` (numpy), which goes on where LM stalls. ``python -m fracimp_fmu.fractional.fastfit``
regenerates the map (slow: GSPO fits, or at other rate ratios the neighbour route, then continuation along
the ``r`` grid); ``--polish`` polishes the shipped one in place.
"""

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..progress import Progress
from .fit import GSPO_DEFAULTS, MARGIN_RATE_RATIO, FitProblem, default_pole_margin, fit_multirate, fit_result
from .gspo import gspo_minimize
from .metrics import K_DEFAULT
from .starts import by_hold_zero, embed_rate, order_starts, rate_starts
from .targets import integrator, lowpass

__all__ = ["MAP_PATH", "bfgs_polish", "fit_fast", "lm_polish", "neighbour", "warm_starts"]

MAP_PATH = Path(__file__).with_name("data") / "warm_starts.json"
# Continuation: steps of at most this much in r, and this factor on a band edge.
_R_STEP, _BAND_STEP = 0.05, 1.5
# A warm start is near when its band edges are within this factor of the problem's (else: route "gspo"),
# and the problem's top edge is at most NEAR_TOP times the mapped one's (in f T): towards the fast Nyquist
# the optimum changes its shape (measured, 1/s^r on 1-100 Hz, n = 3, T_in = 2 ms, i.e. the top edge 2x the
# map's: the continued fits had 1.14x and 3.4x GSPO's J; T_in = 5 ms: 15.8x).
NEAR_BAND, NEAR_TOP = 10.0, 1.5
_FIRST_POLISH = 30  # LM iterations for every warm start followed, before the best one is polished on
# A warm start is poor when the fit it leads to has a J above this many times that of the mapped solutions it
# came from (measured: continued across a band change, s^-1.33 on 0.5-150 Hz, n = 3, reached 15.8 from
# mapped J of 0.3, where GSPO finds 7.4): then the GSPO route runs.
POOR = 2.0
_map = None


def lm_polish(problem, theta, *, max_iter=200, ftol=1e-12, window=(10, 1e-4), h=1e-7):
    """Levenberg–Marquardt on ``problem.residuals`` from ``theta``; returns ``(theta, J, nfev)``.

    Works in the free space (``u = arctanh k``), so every iterate is stable by construction. The Jacobian
    is a forward difference (one vectorised batch of ``D + 1`` points); each iteration tries four damping
    values in one batch and keeps the best. It stops when an iteration improves ``J`` by less than
    ``ftol J``, when the last ``window[0]`` iterations together improved it by less than ``window[1] J``
    (measured: with an out-of-band limit the optimum often sits on the kink of the penalty, where LM
    crawls, 0.6 % in 190 iterations; ``None``: never), or when no damping improves it. Never returns a
    worse point than ``theta``. The Jacobian's batch finds its poles from the centre's by Newton
    (:meth:`~.fit.FitProblem.pole_angles`: one eigenvalue problem per iteration instead of ``D + 1``).
    """
    theta = np.asarray(theta, dtype=float)
    J0 = float(problem(theta[None, :])[0])
    phi = problem.to_free(theta)
    D = phi.size
    res = problem.residuals(problem.from_free(phi[None, :]))[0]
    J, nfev, lam = float(res @ res), 2, 1e-3
    if not math.isfinite(J):
        return theta, J0, nfev
    scales = np.array([0.1, 1.0, 10.0, 100.0])
    history = [J]
    with np.errstate(all="ignore"):
        for _ in range(max_iter):
            step = h * np.maximum(1.0, np.abs(phi))
            batch = problem.from_free(phi + np.diag(step))
            R = problem.residuals(batch, problem.pole_angles(batch, _centre(problem, phi)))
            nfev += D
            jac = (R - res) / step[:, None]  # (D, n_residuals)
            if not np.all(np.isfinite(jac)):
                break
            A, g = jac @ jac.T, jac @ res
            d = np.maximum(np.diag(A), 1e-12 * max(1.0, float(np.max(np.diag(A)))))
            lams = lam * scales
            systems = A[None, :, :] + lams[:, None, None] * np.diag(d)[None, :, :]
            try:
                delta = np.linalg.solve(systems, -np.broadcast_to(g, (lams.size, D))[:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:
                break
            cand = phi + delta
            Rc = problem.residuals(problem.from_free(cand))
            nfev += lams.size
            Jc = np.sum(Rc**2, axis=1)
            best = int(np.argmin(np.where(np.isfinite(Jc), Jc, np.inf)))
            if not Jc[best] < J:
                lam *= 1e3
                if lam > 1e12:
                    break
                continue
            gain = J - Jc[best]
            phi, res, J, lam = cand[best], Rc[best], float(Jc[best]), max(lams[best] * 0.3, 1e-12)
            history.append(J)
            if gain <= ftol * J or (window and len(history) > window[0]
                                    and history[-1 - window[0]] - J <= window[1] * J):
                break
    return (problem.from_free(phi), J, nfev) if J < J0 else (theta, J0, nfev)


def bfgs_polish(problem, theta, *, max_iter=500, gtol=1e-9, h=1e-7):
    """BFGS on ``problem`` from ``theta`` in the free space, numpy only; returns ``(theta, J, nfev)``.

    Where LM stalls, BFGS goes on (measured: s^-0.37 on 2-80 Hz, n = 3, the FMUs' objective: LM stopped at
    J = 0.01685, this reaches 0.01544 in 2300 evaluations, as scipy's BFGS does in 2500). The gradient is a
    central difference (one batch of ``2 D + 1`` points, as :func:`~.fit.polish`); the line search tries
    the step times 2^10 down to 2^-49 in one batch and takes the best (near an exact line search: the
    valleys here are steep and narrow); the inverse Hessian starts as the identity and is not rescaled
    (measured: rescaled by the first step's curvature it shrank every later step to nothing). Stops when
    the gradient is below ``gtol``, no step decreases ``J``, or after ``max_iter`` iterations. Never
    returns a worse point than ``theta``. The gradient's batch and the line search find their poles from
    the centre's by Newton (as in :func:`lm_polish`); the step the line search picks is checked with its own
    poles, and where that differs the line search is done again with them.
    """
    theta = np.asarray(theta, dtype=float)
    J0 = float(problem(theta[None, :])[0])
    phi = problem.to_free(theta)
    D = phi.size
    eye, ts = h * np.eye(D), 2.0 ** np.arange(10, -50, -1)
    def value_and_gradient(phi, centre):
        batch = problem.from_free(np.vstack([phi, phi + eye, phi - eye]))
        return problem(batch, problem.pole_angles(batch, centre))

    with np.errstate(all="ignore"):
        centre = _centre(problem, phi)
        f = value_and_gradient(phi, centre)
        nfev = f.size
        if not np.all(np.isfinite(f)):
            return theta, J0, nfev
        J, g, H = float(f[0]), (f[1 : D + 1] - f[D + 1 :]) / (2 * h), np.eye(D)
        for _ in range(max_iter):
            if not np.max(np.abs(g)) > gtol:
                break
            d = -H @ g
            if not g @ d < 0:
                H, d = np.eye(D), -g
            trials = problem.from_free(phi + ts[:, None] * d)
            Jt = problem(trials, problem.pole_angles(trials, centre))
            nfev += ts.size
            Jt = np.where(np.isfinite(Jt), Jt, np.inf)
            best = int(np.argmin(Jt))
            # Newton's poles hold for the short steps: the best step is checked with its own
            if problem.f_out.size and not abs(problem(trials[best : best + 1])[0] - Jt[best]) <= 1e-6 * J:
                Jt = problem(trials)
                nfev += ts.size
                Jt = np.where(np.isfinite(Jt), Jt, np.inf)
                best = int(np.argmin(Jt))
            if not Jt[best] < J:
                break
            step = ts[best] * d
            centre = _centre(problem, phi + step)
            f = value_and_gradient(phi + step, centre)
            nfev += f.size
            if not np.all(np.isfinite(f)):
                break
            g_new = (f[1 : D + 1] - f[D + 1 :]) / (2 * h)
            y, sy = g_new - g, float(step @ (g_new - g))
            phi, J, g = phi + step, float(f[0]), g_new
            if sy > 1e-300:
                rho = 1.0 / sy
                V = np.eye(D) - rho * np.outer(step, y)
                H = V @ H @ V.T + rho * np.outer(step, step)
    out = problem.from_free(phi)
    J = float(problem(out[None, :])[0])  # alone: a row's J in a batch differs in the last digits
    return (out, J, nfev + 1) if J < J0 else (theta, J0, nfev + 1)


def _centre(problem, phi):
    """The poles of the free point ``phi``, from which :meth:`~.fit.FitProblem.pole_angles` finds those of
    the points around it; None where ``J`` takes no gain at the poles."""
    return problem.poles(problem.from_free(phi[None, :]))[0] if problem.f_out.size else None


# -- the map of solved problems --------------------------------------------------------------------------
def _target(kind, x, tau_norm, T):
    return integrator(x) if kind == "integrator" else lowpass(x, tau_norm * T)


def _family_key(kind, n, m, hold_aware, max_out_of_band_db):
    oob = None if max_out_of_band_db is None else round(float(max_out_of_band_db), 6)
    return (kind, int(n), int(m), bool(hold_aware), oob)


def _load_map():
    global _map
    if _map is None:
        _map = {}
        if MAP_PATH.exists():
            for fam in json.loads(MAP_PATH.read_text())["families"]:
                key = _family_key(fam["kind"], fam["order"], fam["rate_ratio"], fam["hold_aware"],
                                  fam["max_out_of_band_db"])
                _map.setdefault(key, []).append(fam)
    return _map


# Read now: inside an FMU the unpacked directory may be gone by the time a later instance fits.
_load_map()


def _tau_norm(target, T):
    return None if target.kind == "integrator" else target.tau / T


def _distance(problem, fam):
    """``(band distance, tau distance)``: largest |log ratio| of the band edges (normalised by ``T``), and of
    the low-pass time constants ``tau / T`` (0 for an integrator)."""
    lo, hi = problem.band[0] * problem.T, problem.band[1] * problem.T
    b_lo, b_hi = fam["band_norm"]
    tau = _tau_norm(problem.target, problem.T)
    return (max(abs(math.log(lo / b_lo)), abs(math.log(hi / b_hi))),
            0.0 if tau is None else abs(math.log(tau / fam["tau_norm"])))


def warm_starts(problem, count=2, *, rate_ratio=None, order=None):
    """The nearest mapped solutions for ``problem``: a list of ``(distance, point)``, nearest first.

    ``point`` is a map entry (``x`` = the target's order, ``theta``, ``J``) with its family's
    ``band_norm``, ``tau_norm``, ``rate_ratio`` and ``order``; the distance counts continuation steps:
    ``|dx| / 0.05`` plus the band and ``tau`` distances (:func:`_distance`) over ``log 1.5``. Families whose
    band edges or ``tau`` are more than :data:`NEAR_BAND` times off are not near. ``count`` points per
    family. ``rate_ratio``, ``order``: of the families looked at (default: the problem's own). A family
    marked ``exact`` serves only the problems on its own band within ``exact`` of its points in ``r`` (see
    :data:`EXACT`).
    """
    t = problem.target
    if t.kind not in ("integrator", "lowpass"):
        return []
    m, n = problem.m if rate_ratio is None else rate_ratio, problem.n if order is None else order
    families = _load_map().get(_family_key(t.kind, n, m, problem.hold_aware, problem.max_out_of_band_db), [])
    found = []
    for fam in families:
        d_band, d_tau = _distance(problem, fam)
        if max(d_band, d_tau) > math.log(NEAR_BAND) or problem.band[1] * problem.T > NEAR_TOP * fam["band_norm"][1]:
            continue
        reach = fam.get("exact")
        if reach is not None and not d_band + d_tau < 1e-9:
            continue
        for p in sorted(fam["points"], key=lambda p: abs(p["x"] - t.order))[:count]:
            if reach is not None and not abs(p["x"] - t.order) < reach + 1e-9:
                continue
            dist = abs(p["x"] - t.order) / _R_STEP + (d_band + d_tau) / math.log(_BAND_STEP)
            found.append((dist, {**p, "band_norm": tuple(fam["band_norm"]), "tau_norm": fam["tau_norm"],
                                 "rate_ratio": fam["rate_ratio"], "order": fam["order"]}))
    return sorted(found, key=lambda item: item[0])


def neighbours(problem):
    """Where no family of ``problem``'s own is near, the solved neighbours to start from: a list of ``(rate
    ratio, order, point)``, each the nearest point of a near family.

    The first is that of the first near family among those at the problem's order and a lower rate ratio
    (the highest first; above 8 only 8, by :func:`~.starts.embed_rate` or :func:`~.starts.by_hold_zero`,
    and 2), at the problem's rate ratio and a lower order (highest first), at rate ratio 2 and a lower
    order. Up to rate ratio 8, where the first is at the problem's order and a rate ratio above 2, the
    nearest at rate ratio 2 and the order follows; where the first changes the rate ratio, the nearest at
    the problem's own rate ratio and a lower order. Each wins somewhere (measured, order 4, ``r`` = 0.8:
    at rate ratio 5, J = 0.193 from 4, 0.283 from 2; at 6, 0.228 from 4, 0.629 from 2; at 8, 1.67 from 4,
    1.55 from 2; at 4 before its family, 0.186 from 2, 0.411 from order 3, and with ``r`` = 0.5 0.269 from
    2, 0.135 from order 3). Empty at rate ratio 2 itself (there GSPO finds better than a raised order:
    s^-0.8, order 3 to 4, 2.9x its J).
    """
    if problem.m == 2:
        return []
    lower = range(problem.n - 1, 0, -1)
    # above 8 from 8 or 2 only (from order 4 at 3 to 16 by the hold zeros: J = 55, from 2: 1.67)
    rates = [MARGIN_RATE_RATIO, 2] if problem.m > MARGIN_RATE_RATIO else range(problem.m - 1, 1, -1)
    same_order = [(m0, problem.n) for m0 in rates]
    own_rate = [(problem.m, n0) for n0 in lower]
    first = _first_near(problem, same_order + own_rate + [(2, n0) for n0 in lower])
    if first is None:
        return []
    found = [first]
    if 2 < first[0] < problem.m <= MARGIN_RATE_RATIO and first[1] == problem.n:  # and from 2 at the order
        found.append(_first_near(problem, [(2, problem.n)]))
    if first[0] != problem.m:
        found.append(_first_near(problem, own_rate))
    return [near for near in found if near is not None]


def _first_near(problem, candidates):
    """``(rate ratio, order, point)`` of the nearest point of the first near family among ``candidates``
    (``(rate ratio, order)`` pairs), or None."""
    for m0, n0 in candidates:
        near = warm_starts(problem, 1, rate_ratio=m0, order=n0)
        if near:
            return m0, n0, near[0][1]
    return None


def neighbour(problem):
    """The first of :func:`neighbours`, or None."""
    found = neighbours(problem)
    return found[0] if found else None


def _follow(problem, point, nfev, window=(10, 1e-4), max_iter=200):
    """Continue a mapped solution (of ``problem``'s rate ratio and order) to ``problem``; returns ``(theta,
    J, nfev)`` (``window``, ``max_iter``: of the last polish, see :func:`lm_polish`)."""
    t = problem.target
    x0, (b_lo, b_hi), tau0 = point["x"], point["band_norm"], point.get("tau_norm")
    lo, hi = problem.band[0] * problem.T, problem.band[1] * problem.T
    tau = _tau_norm(t, problem.T)
    d_band, d_tau = _distance(problem, point)
    steps = max(1, math.ceil(max(abs(t.order - x0) / _R_STEP, max(d_band, d_tau) / math.log(_BAND_STEP))))
    theta = np.asarray(point["theta"], dtype=float)
    options = dict(order=problem.n, rate_ratio=problem.m, T=problem.T, hold_aware=problem.hold_aware,
                   K=problem.K, pole_margin=problem.pole_margin, max_out_of_band_db=problem.max_out_of_band_db)
    for i in range(1, steps):
        w = i / steps
        x = x0 + w * (t.order - x0)
        band = (b_lo ** (1 - w) * lo ** w / problem.T, b_hi ** (1 - w) * hi ** w / problem.T)
        if t.kind == "integrator" and abs(x - 1.0) < 1e-6:
            continue  # r = 1 is not a fractional target: step over it
        tau_w = None if tau is None else tau0 ** (1 - w) * tau ** w
        step = FitProblem(_target(t.kind, x, tau_w, problem.T), band, **options)
        theta, _, n = lm_polish(step, theta, max_iter=15, ftol=1e-6)
        nfev += n
    theta, J, n = lm_polish(problem, theta, window=window, max_iter=max_iter)
    return theta, J, nfev + n


def _finish(problem, theta):
    """LM to the end, then BFGS; returns ``(theta, J, nfev)``."""
    theta, _, n = lm_polish(problem, theta)
    theta, J, n2 = bfgs_polish(problem, theta)
    return theta, J, n + n2


def _best_of(problem, starts, shown):
    """Every start polished to the end (after a short polish J ranks them wrongly: measured, m = 4, n = 3:
    18.57 there led to 1.57, 7.34 to 3.52); returns the best ``(theta, J)`` and the evaluations."""
    best, nfev = None, 0
    for theta in starts:
        theta, J, n = _finish(problem, theta)
        nfev += n
        if best is None or J < best[1]:
            best = (theta, J)
        shown.advance(note=f"J = {best[1]:.6g}")
    return best, nfev


def fit_fast(target, band, *, order=1, rate_ratio=2, T=1e-3, seed=0, hold_aware=False, K=K_DEFAULT,
             pole_margin=None, max_out_of_band_db=None, starts=2, progress=False):
    """Fit like :func:`~.fit.fit_multirate`, from the map's warm starts where they are near (see module doc).

    Parameters are those of :func:`~.fit.fit_multirate`; ``starts`` is the number of nearest mapped
    solutions followed.
    ``progress`` shows the route and, on the GSPO route, its iterations.

    Returns
    -------
    FitResult
        ``method`` is ``"warm-start"`` (continued from the map's family at the problem's rate ratio and
        order, and polished), ``"neighbour"`` (no such family near: from the nearest solved neighbour at
        another rate ratio or a lower order, :func:`neighbours`, through the starts of :mod:`.starts`) or
        ``"gspo"`` (nothing near: GSPO, then polished).
    """
    started = time.perf_counter()
    problem = FitProblem(target, band, order=order, rate_ratio=rate_ratio, T=T, hold_aware=hold_aware, K=K,
                         pole_margin=pole_margin, max_out_of_band_db=max_out_of_band_db)
    near = warm_starts(problem)[:starts]
    label = f"fit {target.label()} n={problem.n} on {problem.band[0]:g}-{problem.band[1]:g} Hz"
    if not near:
        found = neighbours(problem)
        if not found:
            return _gspo_route(problem, seed, started, progress)
        best, nfev = None, 0
        for m0, n0, point in found:
            theta, J, n = _neighbour_route(problem, m0, n0, point, label, progress)
            nfev += n
            best = (theta, J) if best is None or J < best[1] else best
        return fit_result(problem, best[0], method="neighbour", seed=seed, nfev=nfev, started=started,
                          J_search=best[1])
    followed, nfev = [], 0
    with Progress(label, len(near), unit="warm starts", enabled=progress) as shown:
        for _, point in near:  # each followed and polished a little
            theta, J, nfev = _follow(problem, point, nfev, max_iter=_FIRST_POLISH)
            followed.append((J, theta))
            shown.advance(note=f"J = {min(J for J, _ in followed):.6g}")
    theta, J, n = _finish(problem, min(followed, key=lambda c: c[0])[1])
    nfev += n
    if J <= POOR * max(point["J"] for _, point in near):
        return fit_result(problem, theta, method="warm-start", seed=seed, nfev=nfev, started=started, J_search=J)
    return _gspo_route(problem, seed, started, progress, (theta, J))


def _neighbour_route(problem, m0, n0, point, label, progress):
    """From the solved ``point`` of the family at rate ratio ``m0`` and order ``n0``: followed to the problem's
    target and band there, moved to the problem's rate ratio (from rate ratio 2 :func:`~.starts.rate_starts`;
    from 3 or more :func:`~.starts.embed_rate` to a multiple, else :func:`~.starts.by_hold_zero`, and up to
    rate ratio 8 the rate_starts too; each polished, the best kept), then
    raised to its order (:func:`~.starts.order_starts`, the same); returns ``(theta, J, nfev)``. The point
    is followed inside the family's margin (the default at ``m0``) unless ``problem`` has its own."""
    options = dict(T=problem.T, hold_aware=problem.hold_aware, K=problem.K,
                   max_out_of_band_db=problem.max_out_of_band_db)
    own_margin = problem.pole_margin != default_pole_margin(problem.m)
    margin = problem.pole_margin if own_margin else default_pole_margin(m0)  # the user's, else the family's
    base = FitProblem(problem.target, problem.band, order=n0, rate_ratio=m0, pole_margin=margin, **options)
    theta, J, nfev = _follow(base, point, 0)
    with Progress(f"{label} from rate ratio {m0}, order {n0}", None, unit="starts", enabled=progress) as shown:
        if m0 != problem.m:
            moved = FitProblem(problem.target, problem.band, order=n0, rate_ratio=problem.m,
                               pole_margin=problem.pole_margin, **options)
            if m0 == 2:
                starts = rate_starts(base, theta, problem.m)
            else:  # from 8 to above it this start alone: each polish there moves 9 n coefficients or more
                starts = [(embed_rate if problem.m % m0 == 0 else by_hold_zero)(base, theta, moved)]
                starts += rate_starts(base, theta, problem.m) if problem.m <= MARGIN_RATE_RATIO else []
            (theta, J), n = _best_of(moved, starts, shown)
            nfev, base = nfev + n, moved
        if n0 != problem.n:
            (theta, J), n = _best_of(problem, order_starts(base, theta, problem.n), shown)
            nfev += n
    return theta, J, nfev


def _gspo_route(problem, seed, started, progress, warm=None):
    """GSPO with the budget of fit_multirate, each run's best polished (LM, then BFGS on the best); ``warm``
    (a followed warm start, ``(theta, J)``) is kept if it is better."""
    dim = problem.search_bounds.shape[0]
    options = {**GSPO_DEFAULTS, "swarm": 20 * dim, "max_iter": 150 * dim}
    label = f"fit {problem.target.label()} n={problem.n} (GSPO, no near warm start)"
    with Progress(label, options["max_iter"], unit="iterations", enabled=progress) as shown:
        res = gspo_minimize(problem.search, problem.search_bounds, seed=seed,
                            callback=lambda nit, nfev, fun, x: shown.update(nit, f"J = {fun:.6g}"), **options)
    nfev, best = res.nfev, warm
    for theta in problem.theta_from_search(res.run_x):
        theta, J, n = lm_polish(problem, theta)
        nfev += n
        if best is None or J < best[1]:
            best = (theta, J)
    theta, J, n = bfgs_polish(problem, best[0])
    best, nfev = (theta, J), nfev + n
    return fit_result(problem, best[0], method="gspo", seed=seed, nfev=nfev, started=started,
                      J_search=float(np.min(res.run_fun)))


# -- making the map (build time) -------------------------------------------------------------------------
# The FMUs' band 1-100 Hz at T_in = 0.1, 2.5 and 5 ms, and 0.5-150 Hz at 1 ms (in f T).
_OTHER_BANDS = ((1e-4, 1e-2), (2.5e-3, 0.25), (5e-3, 0.5), (5e-4, 0.15))
# The mapped families: (kind, tau_norm, band_norm, rate ratio, orders, objective, out-of-band limit).
# The FMUs' default band, objective and limit (fractional.cache; the DOB's Q filter: no limit, tau_q / T =
# 10), and the paper's three bands in the paper's objective (fast-rate, no limit).
FAMILIES = (
    ("integrator", None, (1e-3, 0.1), 2, (1, 2, 3), True, 3.0),
    ("integrator", None, (0.05, 0.5), 2, (1, 2, 3, 4), False, None),
    ("integrator", None, (1e-3, 0.05), 2, (1, 2, 3, 4), False, None),
    ("integrator", None, (1e-3, 0.5), 2, (1, 2, 3, 4), False, None),
    ("lowpass", 10.0, (1e-3, 0.1), 2, (3,), True, None),
    ("integrator", None, (1e-3, 0.1), 3, (3,), True, 3.0),  # rate_ratio 3, the FMUs' default order
    ("integrator", None, (1e-3, 0.1), 3, (4,), True, 3.0),  # and order 4 (EXACT), also at rate ratio 4
    ("integrator", None, (1e-3, 0.1), 4, (4,), True, 3.0),
    # The FMUs' objective at rate ratios 3-8, seeded by fit_fast's neighbour route from rate ratio 2
    ("integrator", None, (1e-3, 0.1), 3, (1, 2), True, 3.0),
    *(("integrator", None, (1e-3, 0.1), m, (1, 2, 3), True, 3.0) for m in range(4, 9)),
    # Orders 4 and 5, EXACT (made with bridging and BFGS alone, order 4 reached 1.26x GSPO's J at r = 0.8 when
    # continued, and J jumps 10-100x between neighbours over r = 1.55-1.9)
    ("integrator", None, (1e-3, 0.1), 2, (4, 5), True, 3.0),
    # The FMUs' objective for other input periods (T_in = 0.1, 2.5 and 5 ms on 1-100 Hz)
    *(("integrator", None, band_norm, 2, (1, 2, 3), True, 3.0) for band_norm in _OTHER_BANDS[:3]),
    # A wide band, 0.5-150 Hz at T_in = 1 ms (continued from 1-100 Hz, r = 1.33 landed at 2x GSPO's J)
    ("integrator", None, (5e-4, 0.15), 2, (1, 2, 3), True, 3.0),
    # Order 4 on those bands (EXACT)
    *(("integrator", None, band_norm, 2, (4,), True, 3.0) for band_norm in _OTHER_BANDS),
)


def _grid(kind, step=_R_STEP):
    """The map's grid of target orders: ``step`` (0.05) apart over (0, 2) without 1 (integrator), over (0, 1)
    (lowpass)."""
    top = round((2.0 if kind == "integrator" else 1.0) / step)
    return [round(step * i, 10) for i in range(1, top) if abs(step * i - 1.0) > 1e-9]


def regenerate_family(kind, tau_norm, band_norm, m, n, hold_aware, oob, *, progress=True):
    """One family of the map: GSPO at the grid's ends, next to 1 and at the multiples of 0.25, then a
    continuation sweep along the grid up and one down (each point keeps the best solution reached), then
    :func:`bridge_family`; in the spans of :data:`GSPO_EVERY_POINT`, :func:`gspo_points` and a bridge again.
    Returns the family dict.

    At a rate ratio other than 2 the seeds are :func:`fit_fast`'s (its neighbour route from rate ratio 2
    matched or beat the full GSPO at rate ratios 4-8, 20-40x faster), 0.15 apart (0.45 apart, the sweeps
    between them reached 1.23x GSPO's J at m = 6, r = 0.8), and the bridges reach 2 points."""
    T = 1e-3
    band = (band_norm[0] / T, band_norm[1] / T)
    exact = EXACT.get((tuple(band_norm), m, n))
    xs = _grid(kind) if exact is None else _grid(kind, exact[0])
    problems = [FitProblem(_target(kind, x, tau_norm, T), band, order=n, rate_ratio=m, T=T, hold_aware=hold_aware,
                           max_out_of_band_db=oob) for x in xs]
    best = [None] * len(xs)

    def offer(i, theta):
        theta, J, _ = lm_polish(problems[i], theta, window=None)
        if best[i] is None or J < best[i][1]:
            best[i] = (theta, J)
            return True
        return False

    label = f"map {kind} n={n} band {band_norm[0]:g}-{band_norm[1]:g}"
    step = 0.25 if m == 2 else 0.15
    seeds = [i for i, x in enumerate(xs) if i in (0, len(xs) - 1) or abs(x - 1.0) < 1.5 * _R_STEP
             or abs(x / step - round(x / step)) < 1e-9]
    with Progress(label, len(seeds) + 2 * len(xs), unit="steps", enabled=progress) as shown:
        for i in seeds:
            res = (fit_multirate if m == 2 else fit_fast)(problems[i].target, band, order=n, rate_ratio=m, T=T,
                                                          hold_aware=hold_aware, max_out_of_band_db=oob)
            offer(i, res.theta)
            shown.advance()
        for order in (range(len(xs)), range(len(xs) - 1, -1, -1)):
            prev = None
            for i in order:
                if prev is not None and best[prev] is not None and abs(xs[i] - xs[prev]) < 2 * _R_STEP:
                    point = {"x": xs[prev], "band_norm": band_norm, "tau_norm": tau_norm,
                             "theta": best[prev][0]}
                    theta, J, _ = _follow(problems[i], point, 0, window=None)
                    if best[i] is None or J < best[i][1]:
                        best[i] = (theta, J)
                prev = i
                shown.advance()
    fam = bridge_family({"kind": kind, "tau_norm": tau_norm, "band_norm": list(band_norm), "rate_ratio": m,
                         "order": n, "hold_aware": hold_aware, "max_out_of_band_db": oob,
                         "points": [{"x": x, "theta": b[0].tolist(), "J": b[1]} for x, b in zip(xs, best)]},
                        reach=5 if m == 2 else 2, progress=progress)
    spans = GSPO_EVERY_POINT.get((tuple(band_norm), m, n), ())
    for lo, hi, seeds in spans:
        fam = gspo_points(fam, lo, hi, seeds=seeds, progress=progress)
    if spans:  # and GSPO's points continued to their neighbours (order 4 at rate ratio 4: 10 of 38 better, to 1.3 %)
        fam = bridge_family(fam, reach=5 if m == 2 else 2, progress=progress)
    return fam if exact is None else {**fam, "exact": exact[1]}


# Families whose points serve only the problems on their own band within ``reach`` of them in r (``exact``),
# on a grid of ``step`` in r: order 4 in the FMUs' objective, made by GSPO at every grid point, where
# continuation lands in poorer basins (measured, against GSPO, from the 0.05 grid: 1.006x at r = 0.62, 1.04x
# at 0.83, 1.08x at 1.13; from the 0.025 grid within 0.0125: 1.002x, 1.002x, 1.07x; across a band, r = 0.37
# on 2-80 Hz: 1.43x DE's J); order 5 only at its points (within 0.0125: 1.045x at 0.62, 1.11x at 0.83, 1.06x at
# 1.13); order 4 at rate ratio 3 within 0.025 (0.983x at 0.62, 1.069x at 0.83; from order 3 or rate ratio 2,
# 12.7x at 1.3), and at 4 (1.020x at 0.62, 1.065x at 0.83; from the neighbours, 1.44x at 0.8; continued along
# r, J 30 at 1.95 where GSPO finds 0.86); order 4 at T_in = 0.1, 2.5, 5 ms and on 0.5-150 Hz within 0.025 (0.993x,
# 0.574x, 0.990x off the grid; bridging lowered GSPO's points by up to 2.8x). {(band_norm, rate ratio, order):
# (step, reach)}
EXACT = {((1e-3, 0.1), 2, 4): (0.025, 0.0125), ((1e-3, 0.1), 2, 5): (0.025, 0.0),
         ((1e-3, 0.1), 3, 4): (0.05, 0.025), ((1e-3, 0.1), 4, 4): (0.05, 0.025),
         **{(band_norm, 2, 4): (0.05, 0.025) for band_norm in _OTHER_BANDS}}
# Families where GSPO at every grid point in (lo, hi), with each of the seeds, found what the seeds and sweeps
# did not (measured: T_in = 0.1 ms, r = 0.8, J 1.12x GSPO's, 1.000x after; rate ratio 3, r = 1.35: 2.88 to
# 2.12; order 4, seeds 1 and 2 against 0 alone: r = 1.2 0.053 to 0.049, 1.225 0.068 to 0.057).
# {(band_norm, rate ratio, order): ((lo, hi, seeds), ...)}
GSPO_EVERY_POINT = {((1e-4, 1e-2), 2, 3): ((0.0, 2.0, (0,)),), ((1e-3, 0.1), 3, 3): ((1.12, 1.57, (0,)),),
                    ((1e-3, 0.1), 2, 4): ((0.0, 2.0, (0,)), (1.0, 1.4, (1, 2))),
                    ((1e-3, 0.1), 2, 5): ((0.0, 2.0, (0,)),), ((5e-4, 0.15), 2, 3): ((0.0, 2.0, (0,)),),
                    ((1e-3, 0.1), 3, 4): ((0.0, 2.0, (0,)),), ((1e-3, 0.1), 4, 4): ((0.0, 2.0, (0,)),),
                    **{(band_norm, 2, 4): ((0.0, 2.0, (0,)),) for band_norm in _OTHER_BANDS}}


def gspo_points(fam, lo, hi, seeds=(0,), progress=True):
    """A family with every point whose ``r`` lies in ``(lo, hi)`` replaced by a GSPO fit where that is better
    (:func:`~.fit.fit_multirate`, its full budget, each of ``seeds``). Returns a new dict."""
    pts = [dict(p) for p in fam["points"]]
    chosen = [p for p in pts if lo < p["x"] < hi]
    with Progress(f"GSPO on the points of {fam['kind']} n={fam['order']} m={fam['rate_ratio']}", len(chosen),
                  unit="points", enabled=progress) as shown:
        for p in chosen:
            problem = _family_problem(fam, p["x"])
            for seed in seeds:
                res = fit_multirate(problem.target, problem.band, order=problem.n, rate_ratio=problem.m,
                                    T=problem.T, seed=seed, hold_aware=problem.hold_aware,
                                    max_out_of_band_db=problem.max_out_of_band_db)
                J = float(problem(res.theta[None, :])[0])
                if J < p["J"]:
                    p.update(theta=res.theta.tolist(), J=J)
            shown.advance(note=f"r = {p['x']:g}: J = {p['J']:.4g}")
    return {**fam, "points": pts}


def bridge_family(fam, reach=5, progress=True):
    """Improve a family of the map: every point is also continued from the points up to ``reach`` grid
    steps away (adjacent sweeps miss a better basin that a neighbour two or more steps off sits in; measured
    on n = 4, r = 1.3: J 0.87 from the sweeps, the neighbours at 1.2 and 1.25 had 0.10 and 0.07), then
    polished (:func:`polish_family`). Returns the family with each point the best reached (a new dict)."""
    T = 1e-3
    pts = [dict(p) for p in fam["points"]]
    label = f"bridge {fam['kind']} n={fam['order']} band {fam['band_norm'][0]:g}-{fam['band_norm'][1]:g}"
    with Progress(label, len(pts), unit="points", enabled=progress) as shown:
        for i, p in enumerate(pts):
            problem = _family_problem(fam, p["x"], T)
            for j in range(max(0, i - reach), min(len(pts), i + reach + 1)):
                if abs(j - i) < 2:
                    continue
                point = {**fam["points"][j], "band_norm": fam["band_norm"], "tau_norm": fam["tau_norm"]}
                theta, J, _ = _follow(problem, point, 0, window=None)
                if J < p["J"]:
                    p.update(theta=theta.tolist(), J=J)
            shown.advance(note=f"r = {p['x']:g}: J = {p['J']:.4g}")
    return polish_family({**fam, "points": pts}, progress=progress)


def _family_problem(fam, x, T=1e-3):
    return FitProblem(_target(fam["kind"], x, fam["tau_norm"], T), (fam["band_norm"][0] / T, fam["band_norm"][1] / T),
                      order=fam["order"], rate_ratio=fam["rate_ratio"], T=T, hold_aware=fam["hold_aware"],
                      max_out_of_band_db=fam["max_out_of_band_db"])


def polish_family(fam, progress=True):
    """Every point of a family of the map polished by :func:`bfgs_polish` (measured on the m = 3 family:
    r = 0.15 from J = 0.345 to 0.193). Returns a new dict."""
    pts = [dict(p) for p in fam["points"]]
    lo, hi = fam["band_norm"]
    label = f"polish {fam['kind']} n={fam['order']} m={fam['rate_ratio']} band {lo:g}-{hi:g}"
    with Progress(label, len(pts), unit="points", enabled=progress) as shown:
        for p in pts:
            theta, J, _ = bfgs_polish(_family_problem(fam, p["x"]), p["theta"])
            p.update(theta=np.asarray(theta).tolist(), J=float(J))
            shown.advance(note=f"r = {p['x']:g}: J = {p['J']:.4g}")
    return {**fam, "points": pts}


def regenerate_map(path=MAP_PATH, families=FAMILIES, progress=True):
    """Make every family of ``families`` (all orders) and write the map to ``path``; returns it."""
    out = []
    for kind, tau_norm, band_norm, m, orders, hold, oob in families:
        for n in orders:
            out.append(regenerate_family(kind, tau_norm, band_norm, m, n, hold, oob, progress=progress))
    write_map(out, path)
    return out


def write_map(families, path=MAP_PATH):
    """Write ``families`` as the map file (and forget the loaded map)."""
    global _map
    doc = {"about": "warm starts of fracimp_fmu.fractional.fastfit: best solutions found by GSPO and continuation "
                    "along r (regenerate with `python -m fracimp_fmu.fractional.fastfit`)",
           "families": families}
    Path(path).write_text(json.dumps(doc) + "\n")
    _map = None


if __name__ == "__main__":
    if sys.argv[1:] == ["--polish"]:  # polish every family of the shipped map in place
        write_map([polish_family(fam) for fams in _load_map().values() for fam in fams])
    elif len(sys.argv) == 2:  # bridge one family given as a JSON file, to stdout (families made before bridging)
        print(json.dumps(bridge_family(json.loads(Path(sys.argv[1]).read_text()))))
    elif len(sys.argv) == 3:  # one family of FAMILIES and one order, as JSON, to stdout: for parallel runs
        fam = FAMILIES[int(sys.argv[1])]
        print(json.dumps(regenerate_family(*fam[:4], int(sys.argv[2]), *fam[5:])))
    else:
        regenerate_map()
