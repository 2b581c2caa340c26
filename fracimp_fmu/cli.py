"""``fracimp`` command line: one sub-command per capability.

A sub-command is two small functions registered with :func:`command`: one adds its arguments, one runs
it. Bad input exits with status 2 and a one-line message naming the argument (no traceback).
"""

import argparse
import sys
from pathlib import Path

__all__ = ["main", "command"]

_COMMANDS = {}


class UsageError(ValueError):
    """A bad argument: reported on one line, exit status 2."""


def command(name, help, arguments):
    """Register the decorated ``run(args)`` as sub-command ``name``; ``arguments(parser)`` adds its options."""

    def register(run):
        _COMMANDS[name] = (run, help, arguments)
        return run

    return register


def _run_arguments(p):
    p.add_argument("system", type=Path, help="system file (TOML), see orchestration/")
    p.add_argument("--stop-time", type=float, help="override the system's stop time [s]")
    p.add_argument("--out", type=Path, help="write the recorded variables as CSV")
    p.add_argument("--plot", type=Path, help="plot the recorded variables into a PNG")
    p.add_argument("--log", type=Path, help="write FMU log messages to this file (default: terminal)")
    p.add_argument("--no-progress", action="store_true", help="do not show progress")


@command("run", "run a co-simulation system file with the multirate master", _run_arguments)
def _run(args):
    from .cosim import load_system, run_system

    if not args.system.is_file():
        raise UsageError(f"system file {str(args.system)!r} does not exist")
    system = load_system(args.system)
    log = open(args.log, "w") if args.log else sys.stderr
    try:
        result = run_system(system, stop_time=args.stop_time, progress=not args.no_progress, log=log)
    finally:
        if args.log:
            log.close()
    if args.out:
        result.to_csv(args.out)
        print(f"wrote {args.out}")
    if args.plot:
        result.plot(args.plot, title=args.system.name)
        print(f"wrote {args.plot}")
    t = result.timing
    print(f"{args.system.name}: {system.stop_time:g} s simulated in {t['stepping_s']:.2f} s "
          f"(+{t['setup_s']:.2f} s setup); recorded {', '.join(result.names)}")
    return 0



def _compare_arguments(p):
    p.add_argument("--out", type=Path, default=Path("out/compare"), help="output directory (default: out/compare)")


@command("compare", "regenerate the paper's comparison figures (Fig. 2-4, 7) and error table", _compare_arguments)
def _compare(args):
    from .fractional.compare import run

    result = run(args.out)
    print(f"wrote {', '.join(result['files'])} to {args.out}")
    return 0


def _build_arguments(p):
    from .fmi.build import add_arguments

    add_arguments(p)


@command("build", "build FractionalImpedance.fmu, DobPowerAssist.fmu and MotorPlant.fmu", _build_arguments)
def _build(args):
    from .fmi.build import run

    return run(args)


def _demo_arguments(p):
    p.add_argument("--out", type=Path, default=Path("demo"), help="output directory (default: demo)")


@command("demo", "run the paper's figures and experiments; write PNGs and summary.md", _demo_arguments)
def _demo(args):
    from .demo import run_demo

    print(f"wrote {run_demo(args.out)}")
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(prog="fracimp", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (_, help, arguments) in _COMMANDS.items():
        arguments(sub.add_parser(name, help=help, description=help))
    args = parser.parse_args(argv)
    run = _COMMANDS[args.command][0]
    from .cosim import CosimError

    try:
        return run(args) or 0
    except ValueError as e:  # bad input: validation errors name the parameter and its range
        print(f"fracimp {args.command}: error: {e}", file=sys.stderr)
        return 2
    except CosimError as e:  # an FMU failed: its own message, the instance and the time
        print(f"fracimp {args.command}: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
