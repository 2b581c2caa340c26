"""GSPO: particle swarm optimisation improved by golden-section search (the paper's ref. [10], §II-B).

The paper fits its multirate filters with "GSPO, an improved version of PSO". This module is our reading
of that idea: a constriction-factor particle swarm explores the box, and every iteration a golden-section
line search refines the global best, which is what keeps the swarm from stalling a little short of the
bottom of a narrow valley (plain PSO does on the fit problem).

Algorithm (``D`` dimensions, ``P`` particles, box ``[lo, hi]``)
----------------------------------------------------------------
1. *Initialise* positions uniformly in the box (or from ``init``) and velocities uniformly in
   ``±(hi - lo)/2`` from one seeded :class:`numpy.random.Generator`; evaluate the whole swarm in one call
   ``fun(X) -> (P,)``.
2. *Swarm step* (Clerc–Kennedy constriction, the standard stable parameter set)::

       v <- chi (v + c1 r1 (p_i - x) + c2 r2 (l_i - x)),   chi = 0.7298, c1 = c2 = 2.05
       x <- x + v

   ``r1, r2`` uniform per particle and coordinate, ``|v|`` clamped to ``vmax_frac (hi - lo)``, positions
   clipped to the box with the clipped velocity component zeroed. ``p_i`` is a particle's best point,
   ``l_i`` the best of its neighbourhood: the whole swarm (``topology='global'``) or the particle and its
   two ring neighbours (``'ring'``: slower to converge, much less likely to settle in the wrong basin).
3. *Golden-section refinement* every ``gs_every`` iterations, from the global best ``g``, along ``D + 1``
   lines searched in parallel (one batched call of ``fun`` per step): the *pattern* direction ``g - g_prev``
   (how ``g`` moved since the previous refinement, or ``g - mean(p_i)`` when it did not move) and the
   ``D`` coordinate axes scaled by the spread ``std(p_i)`` of the personal bests. On each line
   ``t in [-2, 2]`` (cut to the box) gets ``gs_evals`` golden-section evaluations, shrinking the bracket
   by 0.618 each; the best point found, if better, replaces ``g`` (and the personal best holding it), so
   the swarm is pulled to it.
4. *Stall*: a run has stalled when its best value improved by less than ``tol * max(|f_best|, 1e-300)``
   over its last ``patience`` iterations. With ``restarts > 0`` a stalled run is put aside and a fresh
   random swarm starts (up to ``restarts`` times): independent runs are the cheapest cure for a swarm
   that settled in the wrong basin, and the caller may polish every run's best.
5. *Stop* when the last allowed run stalls or after ``max_iter`` iterations in total; return the best.

Non-finite objective values count as ``+inf``. All random numbers come from the one Generator in a fixed
order, so a seeded run is reproducible bit for bit (given a deterministic ``fun``).
"""

import sys
import time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["GSPOResult", "gspo_minimize", "ProgressLine"]

_PATTERN_REACH = (-2.0, 2.0)
_AXES = True
_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0  # 0.618...: a golden-section bracket shrinks by this per evaluation


@dataclass(frozen=True)
class GSPOResult:
    """Outcome of :func:`gspo_minimize`.

    Attributes
    ----------
    x : ndarray, shape (D,)
        Best point found.
    fun : float
        Objective at ``x``.
    nit : int
        Swarm iterations run.
    nfev : int
        Objective evaluations (points, not calls).
    history : ndarray, shape (nit + 1,)
        Best value after initialisation and after each iteration.
    message : str
        Why it stopped: ``'max_iter'``, ``'stall'`` (the last allowed run stalled) or ``'callback'``.
    run_x, run_fun : ndarray, shapes (R, D) and (R,)
        Best point and value of each swarm run (``R = 1 +`` restarts used), in run order.
    """

    x: np.ndarray
    fun: float
    nit: int
    nfev: int
    history: np.ndarray = field(repr=False)
    message: str = ""
    run_x: np.ndarray = field(default=None, repr=False)
    run_fun: np.ndarray = field(default=None, repr=False)


class ProgressLine:
    """One updating line on ``stream`` (default stderr), redrawn at most every ``interval`` seconds.

    Usable as a :func:`gspo_minimize` callback; :meth:`close` ends the line.
    """

    def __init__(self, label="GSPO", stream=None, interval=0.1):
        self.label, self.stream, self.interval = label, stream or sys.stderr, interval
        self._last, self._width = -np.inf, 0

    def __call__(self, nit, nfev, fun, x=None):
        now = time.monotonic()
        if now - self._last >= self.interval:
            self._last = now
            self._write(f"{self.label}: iteration {nit}, {nfev} evaluations, best J = {fun:.6g}")

    def _write(self, text):
        self.stream.write("\r" + text.ljust(self._width))
        self.stream.flush()
        self._width = len(text)

    def close(self, text=None):
        """Finish the line, optionally replacing it by ``text``."""
        if text is not None:
            self._write(text)
        if self._width:
            self.stream.write("\n")
            self.stream.flush()
        self._width = 0


def _check_bounds(bounds):
    b = np.asarray(bounds, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] < 1:
        raise ValueError(f"bounds must be a sequence of (low, high) pairs, got shape {b.shape}")
    if not (np.all(np.isfinite(b)) and np.all(b[:, 0] < b[:, 1])):
        raise ValueError("bounds must be finite with low < high in every dimension")
    return b[:, 0].copy(), b[:, 1].copy()


def _ray_limits(g, dirs, lo, hi, t_lo, t_hi):
    """Per line, cut ``[t_lo, t_hi]`` so that ``g + t dirs[l]`` stays in the box (``g`` is inside)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - g) / dirs, (hi - g) / dirs
    moving = dirs != 0
    low = np.max(np.where(moving, np.minimum(t1, t2), -np.inf), axis=1)
    high = np.min(np.where(moving, np.maximum(t1, t2), np.inf), axis=1)
    return np.maximum(low, t_lo), np.minimum(high, t_hi)


def _golden_section(evaluate, g, dirs, a, b, evals):
    """Golden-section search on every line ``g + t dirs[l]``, ``t in [a_l, b_l]``, in parallel.

    Each step evaluates one new point per line in one call; returns the best ``(t, f)`` of each line.
    """
    c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    f = evaluate(g + np.concatenate([c, d])[:, None] * np.concatenate([dirs, dirs]))
    fc, fd = f[: c.size], f[c.size :]
    best_t, best_f = np.where(fc <= fd, c, d), np.minimum(fc, fd)
    for _ in range(evals - 2):
        left = fc <= fd  # for a unimodal line the minimum lies in [a, d], else in [c, b]
        a, b = np.where(left, a, c), np.where(left, d, b)
        c, d = np.where(left, b - _GOLDEN * (b - a), d), np.where(left, c, a + _GOLDEN * (b - a))
        t = np.where(left, c, d)
        ft = evaluate(g + t[:, None] * dirs)
        fc, fd = np.where(left, ft, fd), np.where(left, fc, ft)
        improved = ft < best_f
        best_t, best_f = np.where(improved, t, best_t), np.where(improved, ft, best_f)
    return best_t, best_f


def gspo_minimize(fun, bounds, *, seed=0, swarm=None, max_iter=400, tol=1e-10, patience=40,
                  restarts=0, topology="ring", gs_every=1, gs_evals=12, chi=0.7298, c1=2.05, c2=2.05, vmax_frac=0.5,
                  init=None, callback=None, progress=False):
    """Minimise ``fun`` over a box with GSPO (algorithm in the module docstring).

    Parameters
    ----------
    fun : callable
        Vectorised objective: ``fun(X)`` with ``X`` of shape ``(P, D)`` returns ``P`` values.
    bounds : sequence of (low, high)
        The box, one pair per dimension.
    seed : int or numpy.random.Generator
        The only random source.
    swarm : int, optional
        Number of particles; default ``max(20, 10 D)``.
    max_iter : int
        Iteration limit.
    tol, patience : float, int
        Stall rule: stop when the best value improved by less than ``tol * |f_best|`` over the last
        ``patience`` iterations.
    restarts : int
        Fresh random swarms started when a run stalls (within ``max_iter`` in total); the best of all
        runs is returned, and every run's best in ``run_x``, ``run_fun``.
    topology : {'ring', 'global'}
        Neighbourhood that attracts each particle.
    gs_every, gs_evals : int
        Golden-section refinement every ``gs_every`` iterations with ``gs_evals`` evaluations per line
        (``gs_evals = 0``: plain PSO).
    chi, c1, c2, vmax_frac : float
        Constriction factor, acceleration coefficients, velocity clamp as a fraction of the box width.
    init : array_like, shape (P0, D), optional
        Starting positions for the first ``P0`` particles (clipped to the box); the rest are random.
    callback : callable, optional
        ``callback(nit, nfev, fun, x)`` after every iteration; returning True stops the run.
    progress : bool
        Show one updating line on stderr.

    Returns
    -------
    GSPOResult

    Examples
    --------
    >>> res = gspo_minimize(lambda X: ((X - 0.3) ** 2).sum(axis=1), [(-1, 1)] * 3, seed=1)
    >>> bool(np.allclose(res.x, 0.3, atol=1e-6))
    True
    """
    lo, hi = _check_bounds(bounds)
    dim, width = lo.size, hi - lo
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    n_part = max(20, 10 * dim) if swarm is None else int(swarm)
    if n_part < 3:
        raise ValueError(f"swarm = {swarm!r} must be >= 3 particles")
    if int(max_iter) != max_iter or max_iter < 0:
        raise ValueError(f"max_iter = {max_iter!r} must be an integer >= 0")
    if int(restarts) != restarts or restarts < 0:
        raise ValueError(f"restarts = {restarts!r} must be an integer >= 0")
    if topology not in ("ring", "global"):
        raise ValueError(f"topology = {topology!r} must be 'ring' or 'global'")
    if gs_evals and gs_evals < 2:
        raise ValueError(f"gs_evals = {gs_evals!r} must be 0 (off) or >= 2")
    vmax = vmax_frac * width
    nfev = 0

    def evaluate(X):
        nonlocal nfev
        nfev += X.shape[0]
        f = np.asarray(fun(X), dtype=float).reshape(X.shape[0])
        return np.where(np.isfinite(f), f, np.inf)

    def new_swarm(start):
        x = lo + rng.random((n_part, dim)) * width
        if start is not None:
            start = np.atleast_2d(np.asarray(start, dtype=float))[:n_part]
            x[: start.shape[0]] = np.clip(start, lo, hi)
        v = (rng.random((n_part, dim)) - 0.5) * width
        return x, v, x.copy(), evaluate(x)

    x, v, p, fp = new_swarm(init)
    ib = int(np.argmin(fp))
    g_prev, run_history, history = p[ib].copy(), [fp[ib]], [fp[ib]]
    runs = []  # (best x, best f) of every finished swarm run
    line = ProgressLine() if progress else None
    message, nit = "max_iter", 0
    ring = (np.arange(n_part)[:, None] + np.arange(-1, 2)) % n_part  # each particle and its 2 neighbours

    for nit in range(1, int(max_iter) + 1):
        if topology == "ring":
            attract = p[ring[np.arange(n_part), np.argmin(fp[ring], axis=1)]]
        else:
            attract = p[ib]
        r1, r2 = rng.random((n_part, dim)), rng.random((n_part, dim))
        v = np.clip(chi * (v + c1 * r1 * (p - x) + c2 * r2 * (attract - x)), -vmax, vmax)
        x = x + v
        outside = (x < lo) | (x > hi)
        x = np.clip(x, lo, hi)
        v[outside] = 0.0
        fx = evaluate(x)
        better = fx < fp
        p[better], fp[better] = x[better], fx[better]
        ib = int(np.argmin(fp))

        if gs_evals and nit % gs_every == 0:
            g = p[ib].copy()
            pattern = g - g_prev if np.any(g != g_prev) else g - p.mean(axis=0)
            spread = np.maximum(p.std(axis=0), 1e-12 * width)
            dirs = np.vstack([pattern, np.diag(spread)])
            dirs = dirs[np.any(dirs != 0, axis=1)]
            reach_lo = np.full(dirs.shape[0], -2.0); reach_hi = np.full(dirs.shape[0], 2.0)
            reach_lo[0], reach_hi[0] = _PATTERN_REACH
            if not _AXES: dirs, reach_lo, reach_hi = dirs[:1], reach_lo[:1], reach_hi[:1]
            t_lo, t_hi = _ray_limits(g, dirs, lo, hi, reach_lo, reach_hi)
            ok = t_hi > t_lo
            if np.any(ok):
                t, ft = _golden_section(evaluate, g, dirs[ok], t_lo[ok], t_hi[ok], gs_evals)
                j = int(np.argmin(ft))
                if ft[j] < fp[ib]:
                    p[ib], fp[ib] = np.clip(g + t[j] * dirs[ok][j], lo, hi), ft[j]
            g_prev = p[ib].copy()

        run_history.append(fp[ib])
        history.append(min(fp[ib], history[-1]))
        if line is not None:
            line(nit, nfev, history[-1])
        if callback is not None and callback(nit, nfev, history[-1], p[ib].copy()):
            message = "callback"
            break
        old, new = run_history[max(0, len(run_history) - 1 - patience)], run_history[-1]
        if len(run_history) > patience and old - new <= tol * max(abs(new), 1e-300):
            runs.append((p[ib].copy(), fp[ib]))
            if len(runs) > restarts:
                message = "stall"
                break
            x, v, p, fp = new_swarm(None)  # restart: a fresh swarm, the finished run's best kept aside
            ib = int(np.argmin(fp))
            g_prev, run_history = p[ib].copy(), [fp[ib]]

    if message != "stall":
        runs.append((p[ib].copy(), fp[ib]))
    run_x, run_fun = np.array([r[0] for r in runs]), np.array([r[1] for r in runs])
    best = int(np.argmin(run_fun))
    if line is not None:
        line.close(f"GSPO: {message} after {nit} iterations, {len(runs)} run(s), {nfev} evaluations, "
                   f"best J = {run_fun[best]:.6g}")
    return GSPOResult(x=run_x[best], fun=float(run_fun[best]), nit=nit, nfev=nfev,
                      history=np.asarray(history), message=message, run_x=run_x, run_fun=run_fun)
