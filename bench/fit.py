"""Benchmark of the multirate fit (issues 2 and 13): our fast fit against differential evolution and a
multi-start, GSPO's full budget, and the FMU start-up with a fit outside the shipped table.

All in one process, one after the other (T = 1 ms, m = 2), for n = 1..4 on six problems:

- the paper's three bands (50-500 Hz, 1-50 Hz, 1-500 Hz) for ``1/s^0.5`` in the paper's objective
  (fast-rate, no out-of-band limit);
- three other problems in the FMUs' objective (hold-aware, gain at most 3 dB over the target's above the
  band): ``1/s^0.8`` on 1-100 Hz (the FMUs' band, an r not in the shipped table), ``1/s^0.37`` on 2-80 Hz
  and ``1/s^1.33`` on 0.5-150 Hz (neither r nor band on the map's grid).

Methods, each on the same objective and parametrisation:

- ``fast``: :func:`~fracimp_fmu.fractional.fastfit.fit_fast` (what the FMUs and the fit cache use); its
  route (``warm-start``, ``neighbour`` or ``gspo``) is recorded;
- ``de``: scipy ``differential_evolution`` (popsize 30 per dimension), polished;
- ``multistart``: 50 seeded L-BFGS-B starts, polished;
- ``gspo``: :func:`~fracimp_fmu.fractional.fit.fit_multirate`, the full budget of ``fracimp fit`` (on
  the three other problems only: on the paper's bands the map holds its result already).

Then the fast fit on the problems beyond the m = 2 map of ``tests/data/fit_references.json`` (other rate
ratios, order 4, ``T_in`` far from 1 ms, the DOB's Q part at m = 4), against their stored full GSPO fits
(made once by ``--references``), and the FMU start-up (a fresh process per start: load, instantiate,
initialise, one step) of FractionalImpedance with ``r = 0.8, f_high = 80 Hz`` (no shipped fit): cold
(empty fit cache), warm (the cache filled by the cold start), baked (``fracimp build --set``), and cold
with ``r = 0.8`` at ``rate_ratio`` 3, 4, 5, 8 and 16, at ``T_in`` = 5 ms and at order 4 (``rate_ratio`` 2
and 4), against the shipped defaults.

Prints a table with the ratios (J to the best of DE and multi-start, time to the faster of them; fast J
to GSPO's), the issue's criteria (printed, never asserted), and writes ``bench/results/fit.json``
(``--out``). ``--quick``: one band, n = 1, small budgets, no FMU (the smoke test).
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy

from fracimp_fmu.fractional import integrator, lowpass, published
from fracimp_fmu.fractional.cache import OUT_OF_BAND_DB
from fracimp_fmu.fractional.fastfit import fit_fast
from fracimp_fmu.fractional.fit import fit_multirate
from fracimp_fmu.fractional.fit_reference import fit_multirate_de, fit_multirate_multistart
from fracimp_fmu.progress import Progress

HERE = Path(__file__).parent
T, M = 1e-3, 2
PAPER = {f"paper {key}": (0.5, p.band, False, None) for key, p in published.FIG2.items()}
OTHER = {"r0.8 1-100": (0.8, (1.0, 100.0), True, OUT_OF_BAND_DB),
         "r0.37 2-80": (0.37, (2.0, 80.0), True, OUT_OF_BAND_DB),
         "r1.33 0.5-150": (1.33, (0.5, 150.0), True, OUT_OF_BAND_DB)}
STARTUP = {"r": 0.8, "f_high": 80.0}
# Cold start-ups beyond the m = 2 map's first families (FractionalImpedance, r = 0.8, order 3 unless said):
# other rate ratios (3-8 mapped, 16 beyond the map), another input period, order 4.
STARTUP_OFF_MAP = {**{f"cold rate_ratio {m}": {"r": 0.8, "rate_ratio": m} for m in (3, 4, 5, 8, 11, 16, 32)},
                   "cold T_in 5 ms": {"r": 0.8, "T_in": 5e-3, "f_d": 50.0}, "cold order 4": {"r": 0.8, "order": 4},
                   "cold order 4, rate_ratio 4": {"r": 0.8, "order": 4, "rate_ratio": 4},
                   "cold order 4, rate_ratio 5": {"r": 0.8, "order": 4, "rate_ratio": 5}}
REFERENCES_PATH = HERE.parent / "tests" / "data" / "fit_references.json"
J_TOLERANCE = 1.05  # the fast fit's J at most this times full GSPO's (issue 13)
STARTUP_FACTOR = 5.0  # a start-up with any admissible filter within this times the shipped default's
EQUAL = 1e-6  # J equal to this relative tolerance: the same optimum, polished by different local searches
# Problems beyond the m = 2 map that an FMU may meet (``--references``): the FMUs' objective (hold-aware; for
# 1/s^r the 3 dB out-of-band limit), other rate ratios, order 4, T_in far from 1 ms, the DOB's Q part.
# name -> (kind, r or q, tau [s] or None, band [Hz], n, m, T [s])
REFERENCES = {
    "r0.8 1-100 n3 m3": ("integrator", 0.8, None, (1.0, 100.0), 3, 3, 1e-3),
    "r0.37 2-80 n3 m3": ("integrator", 0.37, None, (2.0, 80.0), 3, 3, 1e-3),
    "r1.33 1-100 n3 m3": ("integrator", 1.33, None, (1.0, 100.0), 3, 3, 1e-3),
    "r0.8 1-100 n3 m4": ("integrator", 0.8, None, (1.0, 100.0), 3, 4, 1e-3),
    "r0.6 1-100 n3 m4": ("integrator", 0.6, None, (1.0, 100.0), 3, 4, 1e-3),
    "r0.8 1-100 n2 m4": ("integrator", 0.8, None, (1.0, 100.0), 2, 4, 1e-3),
    "r0.8 1-100 n2 m3": ("integrator", 0.8, None, (1.0, 100.0), 2, 3, 1e-3),
    "r0.8 1-100 n4 m2": ("integrator", 0.8, None, (1.0, 100.0), 4, 2, 1e-3),
    "r0.5 1-100 n4 m2": ("integrator", 0.5, None, (1.0, 100.0), 4, 2, 1e-3),
    "r1.3 1-100 n2 m5": ("integrator", 1.3, None, (1.0, 100.0), 2, 5, 1e-3),
    "r0.8 1-100 n3 m2 T0.1ms": ("integrator", 0.8, None, (1.0, 100.0), 3, 2, 1e-4),
    "r0.8 1-100 n3 m2 T5ms": ("integrator", 0.8, None, (1.0, 100.0), 3, 2, 5e-3),
    "q0.5 tau10ms 1-100 n3 m4": ("lowpass", 0.5, 1e-2, (1.0, 100.0), 3, 4, 1e-3),
    **{f"r0.8 1-100 n{n} m{m}": ("integrator", 0.8, None, (1.0, 100.0), n, m, 1e-3)
       for n, m in ((1, 3), (1, 5), (1, 7), (1, 8), (2, 6), (2, 8), (3, 5), (3, 6), (3, 7), (3, 8))},
    "r0.5 1-100 n3 m6": ("integrator", 0.5, None, (1.0, 100.0), 3, 6, 1e-3),
    # order 4 off the grid of its family's points, a wide band
    **{f"r{r} 1-100 n{n} m2": ("integrator", r, None, (1.0, 100.0), n, 2, 1e-3) for r in (0.62, 0.83, 1.13)
       for n in (4, 5)},
    "r0.8 1-100 n5 m2": ("integrator", 0.8, None, (1.0, 100.0), 5, 2, 1e-3),
    # order 4 above rate ratio 2 (from rate ratio 2 at order 4, or from order 3 at the rate ratio)
    **{f"r{r} 1-100 n4 m3": ("integrator", r, None, (1.0, 100.0), 4, 3, 1e-3) for r in (0.62, 0.83, 1.3)},
    **{f"r{r} 1-100 n4 m4": ("integrator", r, None, (1.0, 100.0), 4, 4, 1e-3) for r in (0.5, 0.62, 0.8, 0.83)},
    "r0.8 1-100 n4 m5": ("integrator", 0.8, None, (1.0, 100.0), 4, 5, 1e-3),
    **{f"r1.33 0.5-150 n{n} m2": ("integrator", 1.33, None, (0.5, 150.0), n, 2, 1e-3) for n in (2, 3, 4)},
    # order 4 at other input periods (off the 0.05 grid of its families there)
    **{f"r{r} 1-100 n4 m2 T{label}": ("integrator", r, None, (1.0, 100.0), 4, 2, T)
       for r, label, T in ((0.83, "5ms", 5e-3), (0.62, "2.5ms", 2.5e-3), (0.83, "0.1ms", 1e-4))},
    # beyond the map's rate ratios (from the rate-ratio-8 family)
    **{f"r0.8 1-100 n{n} m{m}": ("integrator", 0.8, None, (1.0, 100.0), n, m, 1e-3)
       for n, m in ((1, 11), (1, 12), (1, 16), (2, 10), (2, 11), (2, 16), (3, 9))},
}


def methods(quick):
    de = {"maxiter": 60} if quick else {}
    starts = 10 if quick else 50
    return {
        "fast": lambda target, band, **o: fit_fast(target, band, **o),
        "de": lambda target, band, **o: fit_multirate_de(target, band, **o, **de),
        "multistart": lambda target, band, **o: fit_multirate_multistart(target, band, starts=starts, **o),
        "gspo": lambda target, band, **o: fit_multirate(target, band, **o),
    }


def fits(quick, shown):
    problems = {"paper a": PAPER["paper a"]} if quick else {**PAPER, **OTHER}
    orders = (1,) if quick else (1, 2, 3, 4)
    rows = []
    for n in orders:
        for name, (r, band, hold, oob) in problems.items():
            options = dict(order=n, rate_ratio=M, T=T, seed=0, hold_aware=hold)
            if oob is not None:
                options["max_out_of_band_db"] = oob
            for method, fit in methods(quick).items():
                if method == "gspo" and name in PAPER and not quick:
                    continue
                t0 = time.perf_counter()
                res = fit(integrator(r), band, **options)
                wall = time.perf_counter() - t0
                rows.append({"problem": name, "r": r, "band_hz": list(band), "n": n, "method": method,
                             "route": res.method, "seconds": wall, "J": res.errors.J,
                             "stable": bool(res.filter.is_stable()), "fit": res.to_dict()})
                shown.advance(note=f"{name} n={n} {method}: J = {res.errors.J:.6g} in {wall:.2f} s")
    return rows


_CHILD = """
import json, sys, time
t0 = time.perf_counter()
from fracimp_fmu.check import host
a = json.loads(sys.argv[1])
md, unzipdir = host.load(a["fmu"])
log = host.Log()
inst = host.Instance(md, unzipdir, "bench", log)
status = inst.initialize(**a["params"])
filters = json.loads(inst.get("filter_coefficients")[0])
step = inst.step(0.0, 1e-3)
t1 = time.perf_counter()
print("RESULT " + json.dumps({"startup_s": t1 - t0, "status": status, "step": step,
                              "labels": [f["label"] for f in filters], "log": [m["message"] for m in log.take()]}))
"""


def _start(fmu, params, env):
    """One fresh process starting ``fmu``; its wall time from spawn to the first step, and what it says."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _CHILD, json.dumps({"fmu": str(fmu), "params": params})],
                          capture_output=True, text=True, env=env, timeout=600)
    wall = time.perf_counter() - t0
    line = next((s for s in proc.stdout.splitlines() if s.startswith("RESULT ")), None)
    if line is None:
        raise RuntimeError(f"FMU start failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return {"process_s": wall, **json.loads(line[len("RESULT "):])}


def startup(shown, repeats=3):
    """Start-up times of FractionalImpedance: shipped defaults, cold, warm, baked (best of ``repeats``
    where the start is repeatable)."""
    from fracimp_fmu.fmi.build import SCRIPTS_DIR, build_fmu

    with tempfile.TemporaryDirectory(prefix="fracimp_bench_fit_") as tmp:
        tmp = Path(tmp)
        env = {**os.environ, "FRACIMP_FMU_CACHE": str(tmp / "cache")}
        os.environ["FRACIMP_FMU_CACHE"] = str(tmp / "build-cache")  # the baked build fits for itself
        script = SCRIPTS_DIR / "FractionalImpedance.py"
        plain = build_fmu(script, tmp / "plain")
        baked = build_fmu(script, tmp / "baked", STARTUP)
        shown.advance(note="built the FMUs")
        out = {}
        cases = [("shipped defaults", plain, {}), ("cold", plain, STARTUP), ("warm cache", plain, STARTUP),
                 ("baked", baked, {})] + [(name, plain, params) for name, params in STARTUP_OFF_MAP.items()]
        for name, fmu, params in cases:
            runs = [_start(fmu, params, env) for _ in range(1 if name.startswith("cold") else repeats)]
            best = min(runs, key=lambda run: run["process_s"])
            out[name] = best
            shown.advance(note=f"start-up {name}: {best['process_s']:.2f} s")
    return out


def off_map(shown, path=REFERENCES_PATH):
    """The fast fit on every stored GSPO reference (``--references``): route, time, J against GSPO's."""
    rows = []
    for name, entry in json.loads(path.read_text())["problems"].items():
        target, band, options = reference_problem(entry)
        t0 = time.perf_counter()
        res = fit_fast(target, band, seed=0, **options)
        wall = time.perf_counter() - t0
        rows.append({"problem": name, "route": res.method, "seconds": wall, "J": res.errors.J,
                     "J_gspo": entry["J"], "gspo_seconds": entry["seconds"], "J_to_gspo": res.errors.J / entry["J"]})
        shown.advance(note=f"{name}: {res.method}, J = {res.errors.J:.6g} in {wall:.2f} s")
    return rows


def summarise(rows, starts, off=()):
    checks = []
    for n, name in sorted({(r["n"], r["problem"]) for r in rows}):
        case = {r["method"]: r for r in rows if (r["n"], r["problem"]) == (n, name)}
        refs = [case[m] for m in ("de", "multistart")]
        best_J, fastest = min(r["J"] for r in refs), min(r["seconds"] for r in refs)
        for r in case.values():
            r["J_ratio"] = r["J"] / best_J
            r["time_ratio"] = r["seconds"] / fastest
        fast = case["fast"]
        checks.append({"problem": name, "n": n, "name": "fast J <= best of DE and multi-start",
                       "ok": fast["J"] <= best_J * (1 + EQUAL), "value": fast["J_ratio"]})
        checks.append({"problem": name, "n": n, "name": "fast time < fastest of DE and multi-start",
                       "ok": fast["seconds"] < fastest, "value": fast["time_ratio"]})
        if "gspo" in case:
            ratio = fast["J"] / case["gspo"]["J"]
            fast["J_to_gspo"] = ratio
            checks.append({"problem": name, "n": n, "name": f"fast J <= {J_TOLERANCE} x full GSPO's",
                           "ok": ratio <= J_TOLERANCE, "value": ratio})
    if starts:
        ref = starts["shipped defaults"]["process_s"]
        for name, run in starts.items():
            run["ratio"] = run["process_s"] / ref
            if name != "shipped defaults":
                checks.append({"problem": "start-up", "n": None, "name": f"{name} <= {STARTUP_FACTOR:g} x shipped",
                               "ok": run["ratio"] <= STARTUP_FACTOR, "value": run["ratio"]})
    for r in off:
        checks.append({"problem": r["problem"], "n": None, "name": f"fast J <= {J_TOLERANCE} x full GSPO's (stored)",
                       "ok": r["J_to_gspo"] <= J_TOLERANCE, "value": r["J_to_gspo"]})
    return {"rows": rows, "startup": starts, "off_map": list(off), "checks": checks}


def table(result):
    lines = [f"{'problem':>14} {'n':>2} {'method':>10} {'route':>22} {'J':>12} {'J/ref':>9} {'time s':>8} "
             f"{'t/ref':>7}"]
    for r in result["rows"]:
        lines.append(f"{r['problem']:>14} {r['n']:>2} {r['method']:>10} {r['route']:>22} {r['J']:>12.6g} "
                     f"{r['J_ratio']:>9.5f} {r['seconds']:>8.2f} {r['time_ratio']:>7.3f}")
    lines.append("  (ref: the best J and the least time of DE and multi-start for the same problem and n)")
    if result.get("off_map"):
        lines.append("")
        lines.append("Fast fit beyond the m = 2 map's first families, against the stored full GSPO (--references):")
        for r in result["off_map"]:
            lines.append(f"  {r['problem']:>26}: {r['route']:>10} J = {r['J']:.6g} ({r['J_to_gspo']:.4f}x GSPO's) in "
                         f"{r['seconds']:.2f} s (GSPO: {r['gspo_seconds']:.1f} s)")
    if result["startup"]:
        lines.append("")
        lines.append("FMU start-up, FractionalImpedance, fresh process (spawn to first step):")
        for name, run in result["startup"].items():
            lines.append(f"  {name:>16}: {run['process_s']:.2f} s ({run['ratio']:.2f}x shipped)  "
                         f"{'; '.join(run['labels'])}")
    lines.append("")
    for c in result["checks"]:
        where = c["problem"] + (f" n={c['n']}" if c["n"] else "")
        lines.append(f"{'ok  ' if c['ok'] else 'FAIL'} {where}: {c['name']} ({c['value']:.4g})")
    return "\n".join(lines)


def reference_problem(entry):
    """``(target, band, options)`` of a reference entry (as :func:`references` writes them)."""
    target = integrator(entry["x"]) if entry["kind"] == "integrator" else lowpass(entry["x"], entry["tau"])
    return target, tuple(entry["band_hz"]), dict(order=entry["n"], rate_ratio=entry["m"], T=entry["T"],
                                                 hold_aware=True, max_out_of_band_db=entry["max_out_of_band_db"])


def references(path, names=None):
    """The full GSPO fit (``fracimp fit``'s budget, seed 0) of every problem in :data:`REFERENCES`, written
    to ``path`` as the test data of the fast fit off the m = 2 map (slow: minutes per problem)."""
    names = list(REFERENCES) if names is None else names
    out = json.loads(path.read_text())["problems"] if path.exists() else {}
    with Progress("GSPO references", len(names), unit="problems") as shown:
        for name in names:
            kind, x, tau, band, n, m, T_in = REFERENCES[name]
            entry = {"kind": kind, "x": x, "tau": tau, "band_hz": list(band), "n": n, "m": m, "T": T_in,
                     "max_out_of_band_db": OUT_OF_BAND_DB if kind == "integrator" else None}
            target, band, options = reference_problem(entry)
            res = fit_multirate(target, band, seed=0, **options)
            out[name] = {**entry, "J": res.errors.J, "seconds": res.seconds, "theta": res.theta.tolist()}
            about = ("full GSPO fits (fracimp_fmu.fractional.fit.fit_multirate, `fracimp fit`'s budget, seed 0, "
                     "hold-aware; 1/s^r with the FMUs' 3 dB out-of-band limit) of problems beyond the m = 2 map, "
                     f"made once by `nice -n 10 python bench/fit.py --references {path}`: the fast fit's test data")
            path.write_text(json.dumps({"about": about, "problems": out}, indent=1) + "\n")
            shown.advance(note=f"{name}: J = {res.errors.J:.6g} in {res.seconds:.1f} s")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one band, n = 1, small budgets, no FMU (smoke test)")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "fit.json", help="JSON result file")
    ap.add_argument("--summarise", action="store_true",
                    help="only recompute the ratios and checks of the rows already in --out (no new measurement)")
    ap.add_argument("--references", type=Path, metavar="FILE",
                    help="only compute the full GSPO fits of REFERENCES (the fast fit's test data) into FILE")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="with --references: these problems only")
    args = ap.parse_args(argv)
    if args.references:
        references(args.references, args.only)
        return 0
    if args.summarise:
        old = json.loads(args.out.read_text())
        result = {**summarise(old["rows"], old["startup"], old.get("off_map", ())), "meta": old["meta"]}
        print(table(result))
        args.out.write_text(json.dumps(result, indent=1) + "\n")
        return 0
    n_fits = 4 if args.quick else 4 * (4 * len(PAPER) + 4 * len(OTHER)) - 4 * len(PAPER)
    n_off = 0 if args.quick else len(json.loads(REFERENCES_PATH.read_text())["problems"])
    with Progress("bench/fit.py", n_fits + (0 if args.quick else 5 + len(STARTUP_OFF_MAP) + n_off),
                  unit="steps") as shown:
        rows = fits(args.quick, shown)
        off = () if args.quick else off_map(shown)
        starts = {} if args.quick else startup(shown)
    result = summarise(rows, starts, off)
    result["meta"] = {"quick": args.quick, "python": platform.python_version(), "numpy": np.__version__,
                      "scipy": scipy.__version__, "cpus": os.cpu_count(), "loadavg": os.getloadavg(),
                      "T": T, "rate_ratio": M}
    print(table(result))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
