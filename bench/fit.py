"""Benchmark of the multirate fit (issue 2): GSPO against differential evolution and a multi-start.

All in one process, one after the other, for ``1/s^0.5`` at T = 1 ms, m = 2, on the paper's three bands
(50-500 Hz, 1-50 Hz, 1-500 Hz) and filter orders n = 1 and 2:

- ``gspo``: :func:`fit_multirate` (seed 0), the library's fit;
- ``pso``: the same with the golden-section refinement off (ablation: what the golden section buys);
- ``de``: scipy ``differential_evolution`` on the same objective and parametrisation, same polish;
- ``multistart``: 50 seeded L-BFGS-B starts, same objective, parametrisation and polish.

For each: wall time, ``J`` (after polish) and ``J_search`` (best of the global phase, before polish),
the ratio to the best ``J`` of DE and multi-start and the time ratio to GSPO, plus the paper's published
coefficients (Fig. 2, n = 1 only). Prints a table, checks the issue's acceptance criteria (printed, never
asserted) and writes ``bench/results/fit.json`` (``--out``). ``--quick``: one band, n = 1, small budgets
(the smoke test).
"""

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import scipy

from fracimp_fmu.fractional import evaluate, integrator, published
from fracimp_fmu.fractional.fit import fit_multirate
from fracimp_fmu.fractional.fit_reference import fit_multirate_de, fit_multirate_multistart

HERE = Path(__file__).parent
R, T, M = 0.5, 1e-3, 2
BANDS = {key: p.band for key, p in published.FIG2.items()}
TIME_LIMIT = {1: 2.0, 2: 10.0}  # [s], the runtime criteria
J_TOLERANCE = {1: 1.01, 2: 1.05}  # GSPO within 1 % / 5 % of the best reference


def methods(quick):
    de_budget = {"maxiter": 60} if quick else {}
    starts = 10 if quick else 50
    return {
        "gspo": lambda band, n: fit_multirate(integrator(R), band, order=n, rate_ratio=M, T=T, seed=0),
        "pso": lambda band, n: fit_multirate(integrator(R), band, order=n, rate_ratio=M, T=T, seed=0,
                                             gs_evals=0),
        "de": lambda band, n: fit_multirate_de(integrator(R), band, order=n, rate_ratio=M, T=T, seed=0,
                                               **de_budget),
        "multistart": lambda band, n: fit_multirate_multistart(integrator(R), band, order=n, rate_ratio=M,
                                                               T=T, seed=0, starts=starts),
    }


def run(quick=False, progress=sys.stderr):
    cases = [("a", 1)] if quick else [(key, n) for n in (1, 2) for key in BANDS]
    rows = []
    for key, n in cases:
        band = BANDS[key]
        for name, fit in methods(quick).items():
            t0 = time.perf_counter()
            res = fit(band, n)
            wall = time.perf_counter() - t0
            rows.append({"band": key, "band_hz": list(band), "n": n, "method": name, "seconds": wall,
                         "J": res.errors.J, "J_search": res.J_search, "nfev": res.nfev,
                         "stable": bool(res.filter.is_stable()), "fit": res.to_dict()})
            if progress:
                print(f"  band ({key}) n={n} {name:>10}: J = {res.errors.J:.6g} in {wall:.2f} s",
                      file=progress, flush=True)
        if n == 1:
            p = published.FIG2[key]
            e = evaluate(p.filter.response, integrator(R), band)
            rows.append({"band": key, "band_hz": list(band), "n": 1, "method": "published", "seconds": None,
                         "J": e.J, "J_search": None, "nfev": None, "stable": bool(p.filter.is_stable()),
                         "fit": {"num": p.filter.num.tolist(), "den": p.filter.den.tolist()}})
    return summarise(rows)


def summarise(rows):
    """Add ratios (to the best reference J, to the GSPO time) and the acceptance checks."""
    checks = []
    for key, n in sorted({(r["band"], r["n"]) for r in rows}, key=lambda c: (c[1], c[0])):
        case = {r["method"]: r for r in rows if (r["band"], r["n"]) == (key, n)}
        ref = min(case[m]["J"] for m in ("de", "multistart"))
        for r in case.values():
            r["J_ratio"] = r["J"] / ref
            r["time_ratio"] = r["seconds"] / case["gspo"]["seconds"] if r["seconds"] else None
        g = case["gspo"]
        within = f"J within {J_TOLERANCE[n] - 1:.0%} of the best reference"
        checks.append({"band": key, "n": n, "name": within, "ok": g["J"] <= J_TOLERANCE[n] * ref})
        checks.append({"band": key, "n": n, "name": f"time <= {TIME_LIMIT[n]:g} s",
                       "ok": g["seconds"] <= TIME_LIMIT[n]})
        checks.append({"band": key, "n": n, "name": "stable", "ok": g["stable"]})
        if "published" in case:
            published_ok = g["J"] <= case["published"]["J"]
            checks.append({"band": key, "n": n, "name": "J <= published", "ok": published_ok})
    return {"rows": rows, "checks": checks}


def table(result):
    lines = [f"{'band':>4} {'n':>2} {'method':>10} {'J':>12} {'J/best':>9} {'J_search':>12} {'time s':>8} "
             f"{'t/gspo':>7}"]
    for r in result["rows"]:
        t = "" if r["seconds"] is None else f"{r['seconds']:.2f}"
        tr = "" if r["time_ratio"] is None else f"{r['time_ratio']:.2f}"
        js = "" if r["J_search"] is None else f"{r['J_search']:.6g}"
        lines.append(f"{r['band']:>4} {r['n']:>2} {r['method']:>10} {r['J']:>12.6g} {r['J_ratio']:>9.5f} "
                     f"{js:>12} {t:>8} {tr:>7}")
    lines.append("")
    for c in result["checks"]:
        lines.append(f"{'ok  ' if c['ok'] else 'FAIL'} band ({c['band']}) n={c['n']}: GSPO {c['name']}")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one band, n = 1, small budgets (smoke test)")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "fit.json", help="JSON result file")
    args = ap.parse_args(argv)
    result = run(quick=args.quick)
    result["meta"] = {"quick": args.quick, "python": platform.python_version(), "numpy": np.__version__,
                      "scipy": scipy.__version__, "cpus": os.cpu_count(), "loadavg": os.getloadavg(),
                      "r": R, "T": T, "rate_ratio": M}
    print(table(result))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
