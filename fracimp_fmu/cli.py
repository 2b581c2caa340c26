"""``fracimp`` command line: one sub-command per capability.

A sub-command is two small functions registered with :func:`command`: one adds its arguments, one runs
it. Bad input exits with status 2 and a one-line message naming the argument (no traceback).
"""

import argparse
import json
import math
import os
import re
import signal
import sys
import tempfile
from pathlib import Path

from . import __version__
from .errors import UsageError

__all__ = ["main", "command"]

_COMMANDS = {}
# The order ``fracimp --help`` lists the sub-commands in: the README's.
_ORDER = ("fit", "compare", "build", "check", "run", "demo")
_DESCRIPTION = "fracimp: fractional-order impedance FMUs, from the filter fit to the co-simulation."


class _Parser(argparse.ArgumentParser):
    """argparse, but its errors are one line (``prog: error: message``, no usage block), exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def command(name, help, arguments):
    """Register the decorated ``run(args)`` as sub-command ``name``; ``arguments(parser)`` adds its options."""

    def register(run):
        _COMMANDS[name] = (run, help, arguments)
        return run

    return register


def _seconds(text):
    """A positive, finite number of seconds (argparse type)."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number of seconds > 0")
    return x


def _run_arguments(p):
    p.add_argument("system", type=Path, metavar="SYSTEM", help="system file (TOML), see orchestration/ and the README")
    p.add_argument("--stop-time", type=_seconds, metavar="S", help="override the system's stop time [s]")
    p.add_argument("--output-interval", type=_seconds, metavar="S",
                   help="record on this grid [s] (a multiple of the common step) instead of after every step")
    p.add_argument("--out", type=Path, metavar="FILE",
                   help="write the recorded variables: FILE.csv (text) or FILE.npy (numpy.load gives the array)")
    p.add_argument("--plot", type=Path, metavar="FILE",
                   help="plot the recorded variables into FILE (.png if it has no suffix; .pdf, .svg too)")
    p.add_argument("--log", type=Path, metavar="FILE", help="write FMU log messages to FILE (default: terminal)")
    p.add_argument("--no-progress", action="store_true", help="do not show progress")


def _writable(path, option):
    """Refuse, before any work, an output path that cannot be written (a folder, a missing folder,
    no permission, /proc); a file that did not exist is not left behind."""
    if path.is_dir():
        raise UsageError(f"argument {option}: {str(path)!r} is a folder; give a file name")
    if not path.parent.is_dir():
        raise UsageError(f"argument {option}: folder {str(path.parent)!r} does not exist")
    existed = path.exists()
    try:
        with open(path, "ab"):
            pass
    except OSError as e:
        raise UsageError(f"argument {option}: cannot write {str(path)!r}: {e.strerror or e}") from None
    if not existed:
        path.unlink()


def _plot_path(path):
    """``--plot p`` is ``p.png``; a suffix names the image format."""
    from matplotlib.figure import Figure

    formats = Figure().canvas.get_supported_filetypes()
    if not path.suffix:
        return path.with_name(path.name + ".png")
    if path.suffix[1:].lower() not in formats:
        raise UsageError(f"argument --plot: {str(path)!r}: unknown image format {path.suffix!r}; "
                         f"use one of {', '.join('.' + f for f in sorted(formats))}")
    return path


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"fracimp run: warning: {message}", file=sys.stderr)


@command("run", "run a co-simulation system file with the multirate master", _run_arguments)
def _run(args):
    import warnings

    from .cosim import Result, load_system, run_system

    system = load_system(args.system)
    if args.plot is not None and system.record == []:
        raise UsageError("argument --plot: the system records no variables ([record] variables = [])")
    plot = _plot_path(args.plot) if args.plot is not None else None
    for path, option in ((args.out, "--out"), (plot, "--plot"), (args.log, "--log")):
        if path is not None:
            _writable(path, option)
    if args.out is not None and args.out.suffix.lower() not in Result.FORMATS:
        raise UsageError(f"argument --out: {str(args.out)!r} must end in {' or '.join(Result.FORMATS)}")
    log = open(args.log, "w") if args.log else sys.stderr
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            result = run_system(system, stop_time=args.stop_time, output_interval=args.output_interval,
                                progress=not args.no_progress, log=log,
                                logging_on=True)  # the FMUs' infos too, e.g. a fit at start-up and its time
    finally:
        if args.log:
            log.close()
    partial = f" ({result.status})" if result.partial else ""
    if args.out:
        result.save(args.out)
        print(f"wrote {args.out}{partial}")
    if plot:
        result.plot(plot)
        print(f"wrote {plot}{partial}")
    t = result.timing
    span = f"{result.reached - system.start_time:g} s of {system.stop_time - system.start_time:g} s" \
        if result.partial else f"{system.stop_time - system.start_time:g} s"
    print(f"{args.system.name}: {span} simulated in {t['stepping_s']:.2f} s "
          f"(+{t['setup_s']:.2f} s setup); recorded {', '.join(result.names)}")
    return 128 + signal.Signals[result.signal] if result.partial else 0


def output_folder(path, option="--out"):
    """Make the folder ``path`` for a command's output, before its work starts.

    Raises :class:`UsageError` naming ``option`` when ``path`` is a file, cannot be made (``/proc/x``) or
    cannot be written to; returns ``path``.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"argument {option}: {str(path)!r} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError as err:
        raise UsageError(f"argument {option}: cannot write to the folder {str(path)!r}: "
                         f"{err.strerror or err}") from None
    return path


def _compare_arguments(p):
    p.add_argument("--out", type=Path, default=Path("out/compare"), metavar="DIR",
                   help="folder for the figures, their JSON and table.md (default: out/compare)")


@command("compare", "regenerate the paper's comparison figures (Fig. 2-4, 7) and error table", _compare_arguments)
def _compare(args):
    from .fractional.compare import run

    result = run(output_folder(args.out))
    print(f"wrote {', '.join(result['files'])} to {args.out}")
    return 0


def _build_arguments(p):
    from .fmi.build import add_arguments

    add_arguments(p)


@command("build", "build FractionalImpedance.fmu, DobPowerAssist.fmu and MotorPlant.fmu", _build_arguments)
def _build(args):
    from .fmi.build import run

    output_folder(args.out)
    return run(args)


def _demo_arguments(p):
    p.add_argument("--out", type=Path, default=Path("out/demo"), metavar="DIR",
                   help="folder for the figures and summary.md (default: out/demo); refused if it holds "
                        "anything, unless --force")
    p.add_argument("--force", action="store_true",
                   help="write into a folder that is not empty (the demo's own files are replaced, "
                        "nothing else is touched)")


@command("demo", "run the paper's figures and experiments; write PNGs and summary.md", _demo_arguments)
def _demo(args):
    from .demo import run_demo

    if not args.force and args.out.is_dir() and any(args.out.iterdir()):
        raise UsageError(f"argument --out: the folder {str(args.out)!r} is not empty (--force writes "
                         f"into it anyway)")
    run_demo(output_folder(args.out))
    return 0


def _check_arguments(p):
    from .check.command import add_arguments

    add_arguments(p)


@command("check", "compliance checks of FMI 2.0 and 3.0 co-simulation FMUs; exit status 1 if any check failed",
         _check_arguments)
def _check(args):
    from .check.command import run

    return run(args)


# Library messages start with the Python name of the bad value ("r = 2.5 ..."); name the CLI option instead.
_FIT_OPTIONS = {"r": "--order", "q": "--order", "tau": "--tau", "order": "--n", "rate_ratio": "--rate-ratio",
                "T": "--T", "band": "--band", "max_out_of_band_db": "--max-out-of-band-db"}


def _usage_error(err, options):
    """A library ValueError as a UsageError naming the command-line option it came from."""
    name = re.match(r"\s*(\w+)", str(err))
    option = options.get(name.group(1)) if name else None
    return UsageError(f"argument {option}: {err}" if option else str(err))


def _fit_arguments(p):
    from .control.core import FIT_ORDER_MAX  # the order the cores' fitted filters admit, too

    p.add_argument("--kind", choices=("integrator", "differentiator", "lowpass"), default="integrator",
                   help="target: s^-R (default), s^R, or (TAU s + 1)^-R")
    p.add_argument("--order", type=float, required=True, metavar="R",
                   help="fractional order of the target: 0 < R < 2 for s^-R and s^R, R > 0 for the low-pass")
    p.add_argument("--tau", type=float, metavar="TAU", help="time constant [s] of the low-pass (--kind lowpass)")
    p.add_argument("--band", type=float, nargs=2, required=True, metavar=("F_LO", "F_HI"), help="fit band [Hz]")
    p.add_argument("--n", type=int, default=1, choices=range(1, FIT_ORDER_MAX + 1), metavar="N",
                   help=f"filter order n, 1 to {FIT_ORDER_MAX} (default 1). Bounded because the search has m n "
                        f"poles and its budget grows as (m n)^2 (at m = 2: n = 4 about a minute, n = 8 about "
                        f"90 s on 2 cores) and high orders lose precision in double arithmetic (NaN "
                        f"warnings at n = 99)")
    p.add_argument("--rate-ratio", type=int, default=2, metavar="M", help="output/input rate ratio m >= 2 (default 2)")
    p.add_argument("--T", type=float, default=1e-3, help="slow (input) period [s] (default 1e-3)")
    p.add_argument("--seed", type=int, default=0, help="GSPO seed (default 0); equal seeds, equal results")
    p.add_argument("--hold-aware", action="store_true",
                   help="fit hold + filter (what the multirate system does) instead of the fast-rate filter")
    p.add_argument("--max-out-of-band-db", type=float, metavar="DB",
                   help="keep the gain within DB of the target's from F_HI to the fast Nyquist (default: none)")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the fit (coefficients, errors, provenance) as JSON")
    p.add_argument("--method", choices=("gspo", "fast"), default="gspo",
                   help="gspo (default): the full global search (GSPO, then a polish), what the shipped tables "
                        "and the fast fit's map are made with; fast: the fit an FMU does at start-up "
                        "(fracimp_fmu.fractional.fastfit: a warm start from the precomputed map, continued and "
                        "polished, in about a second near the map; else from the nearest solved neighbour at "
                        "another rate ratio or a lower order; GSPO where nothing is near). The route taken is "
                        "shown")
    p.add_argument("--no-progress", action="store_true", help="do not show progress")


_ROUTES = {"gspo": "GSPO (global search), then a polish", "pso": "PSO (global search), then a polish",
           "warm-start": "fast fit: a warm start from the precomputed map, continued and polished",
           "neighbour": "fast fit: from the map's nearest solved neighbour (another rate ratio or a lower order), "
                        "its poles moved, polished"}


def _fit_report(res):
    import numpy as np

    f, e = res.filter, res.errors
    nums = "  ".join(f"{v:.10g}" for v in f.num)
    dens = "  ".join(f"{v:.10g}" for v in f.den)
    other = "hold-aware" if res.objective == "fast-rate" else "fast-rate"
    return "\n".join([
        f"{res.target.label()} on {res.band[0]:g}-{res.band[1]:g} Hz: multirate filter n = {f.order}, "
        f"m = {f.rate_ratio}, T = {f.T:g} s ({res.method}, seed {res.seed}, {res.objective} objective)",
        f"  route:                     {_ROUTES.get(res.method, res.method)}",
        f"  num, powers of z^-1:       {nums}",
        f"  den, powers of z^-1/{f.rate_ratio}:     {dens}",
        f"  scale:                     {f.scale:.10g}  (the physical filter is scale * num / den)",
        f"  errors:                    RMS {e.rms_gain_db:.4g} dB, {e.rms_phase_deg:.4g} deg; "
        f"max {e.max_gain_db:.4g} dB, {e.max_phase_deg:.4g} deg; J = {e.J:.6g}",
        f"  {other} view:           J = {res.errors_by_objective[other].J:.6g}",
        f"  poles:                     max |p| = {np.max(np.abs(f.poles())):.6f} "
        f"({'stable' if f.is_stable() else 'UNSTABLE'}, margin {res.pole_margin:g})",
        f"  fitted in {res.seconds:.2f} s, {res.nfev} evaluations",
    ] + ([f"  out of band:               gain at most {res.out_of_band_db:+.2f} dB over the target's "
          f"(limit {res.max_out_of_band_db:g} dB)"] if res.max_out_of_band_db is not None else []))


@command("fit", "fit a multirate filter to s^-r, s^r or (tau s + 1)^-q with GSPO (paper §II-B)", _fit_arguments)
def _fit(args):
    from .fractional import differentiator, integrator, lowpass
    from .fractional.fastfit import fit_fast
    from .fractional.fit import FitProblem, fit_multirate

    if (args.kind == "lowpass") != (args.tau is not None):
        raise UsageError("argument --tau: required with --kind lowpass, and only then")
    try:
        target = (lowpass(args.order, args.tau) if args.kind == "lowpass"
                  else {"integrator": integrator, "differentiator": differentiator}[args.kind](args.order))
        options = dict(order=args.n, rate_ratio=args.rate_ratio, T=args.T, hold_aware=args.hold_aware,
                       max_out_of_band_db=args.max_out_of_band_db)
        FitProblem(target, args.band, **options)  # every check, before the slow part
    except ValueError as err:
        raise _usage_error(err, _FIT_OPTIONS) from None
    try:
        if args.json:  # fail before the fit, not after it
            if args.json.is_dir():
                raise IsADirectoryError(21, "it is a directory")
            args.json.parent.mkdir(parents=True, exist_ok=True)
            existed = args.json.exists()
            args.json.open("a").close()
            if not existed:
                args.json.unlink()
    except OSError as err:
        raise UsageError(f"argument --json: cannot write {str(args.json)!r}: {err.strerror}") from None
    fit = fit_fast if args.method == "fast" else fit_multirate
    res = fit(target, args.band, seed=args.seed, progress=not args.no_progress, **options)
    print(_fit_report(res))
    if args.json:
        args.json.write_text(json.dumps(res.to_dict(), indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


def _one_blas_thread():
    """One BLAS thread for this process and its children (before numpy loads; a user's setting wins).

    The package's matrices are small (a few dozen rows at most): BLAS threads bring nothing there but
    contention. On 2 busy cores the demo's trade-off analysis took 3.3x the CPU time with OpenBLAS's
    default threads (3.7 s against 1.1 s).
    """
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")


def main(argv=None):
    _one_blas_thread()
    parser = _Parser(prog="fracimp", description=_DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"fracimp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in sorted(_COMMANDS, key=lambda n: _ORDER.index(n) if n in _ORDER else len(_ORDER)):
        _, help, arguments = _COMMANDS[name]
        arguments(sub.add_parser(name, help=help, description=help))
    args = parser.parse_args(argv)
    run = _COMMANDS[args.command][0]
    from .errors import RunError

    try:
        return run(args) or 0
    except ValueError as e:  # bad input: validation errors name the parameter and its range
        print(f"fracimp {args.command}: error: {e}", file=sys.stderr)
        return 2
    except RunError as e:  # an FMU failed (its own message, the instance and the time), or a value did not fit
        print(f"fracimp {args.command}: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # Ctrl-C outside a run's stepping (a run stops itself, see run_system)
        print(f"fracimp {args.command}: interrupted", file=sys.stderr)
        return 128 + signal.SIGINT


if __name__ == "__main__":
    sys.exit(main())
