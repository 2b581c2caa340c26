"""``fracimp demo``: the paper's figures and experiments in a few minutes, PNGs plus a summary.

1. §II: the fractional-integrator comparisons (Fig. 2, 3, 4, 7 and the error table).
2. §IV: the robustness / assistance trade-off (Fig. 10, Eq. 10).
3. The FMUs are built, then run by the master as users run them (scripts and system files of
   ``orchestration/``, each in its own process: pythonfmu can abort a process at exit):
   Fig. 7 step responses, the felt impedance for r = 0, 0.5, 1 (Eq. 9), the force-sensor-less power
   assist (Eq. 12) and the robustness sweep (Fig. 10, Eq. 10).
4. ``summary.md`` with the numbers.
"""

import json
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["run_demo"]

ORCHESTRATION = Path(__file__).resolve().parents[1] / "orchestration"
# The experiment scripts of orchestration/ (name, extra arguments), each run in its own process.
EXPERIMENTS = (("step_responses", ()), ("felt_impedance", ()), ("power_assist", ()), ("robustness", ("--quick",)))


def _say(text):
    print(f"[demo] {text}", file=sys.stderr, flush=True)


def _child(args, what):
    """Run a child process; its output files are the result (its exit status may be pythonfmu's abort)."""
    proc = subprocess.run([sys.executable, *args], capture_output=True, text=True)
    if proc.returncode != 0:
        _say(f"{what}: exit status {proc.returncode}; last output:\n{proc.stderr[-1500:]}")
    return proc.stdout


def run_demo(out_dir="demo"):
    """Write every figure and ``summary.md`` to ``out_dir``; returns the summary's path."""
    from .analysis.tradeoff import write_tradeoff
    from .fmi.build import build_fmus
    from .fractional.compare import run as compare

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    _say("1/4 fractional integrators: Fig. 2, 3, 4, 7 and the error table")
    compare(out / "compare")
    _say("2/4 assistance vs robustness: Fig. 10")
    write_tradeoff(out / "tradeoff")
    _say("3/4 building the FMUs")
    fmus = out / "fmus"
    build_fmus(fmus, progress=_say)
    _say("4/4 co-simulations through the FMUs")
    logs = {}
    for name, extra in EXPERIMENTS:
        _say(f"    {name}")
        logs[name] = _child([str(ORCHESTRATION / f"{name}.py"), "--out", str(out / name), "--fmus", str(fmus),
                             *extra], name)
    summary = out / "summary.md"
    summary.write_text(_summary(out, logs, time.perf_counter() - t0))
    _say(f"wrote {summary} ({time.perf_counter() - t0:.0f} s)")
    return summary


def _summary(out, logs, seconds):
    fig2 = json.loads((out / "compare" / "fig2.json").read_text())
    lines = ["# fracimp-fmu demo", "",
             f"Made by `fracimp demo` in {seconds:.0f} s. Figures are beside this file.", "",
             "## Fractional integrators (paper §II)", "",
             "`compare/fig2.png`: first-order multirate approximations of 1/s^0.5 (T = 1 ms, m = 2), the "
             "paper's published coefficients against our GSPO fit on each band:", "",
             "| band | published RMS gain / phase | J | stable | GSPO fit RMS gain / phase | J |",
             "|---|---|---|---|---|---|"]
    for band in ("a", "b", "c"):
        p, g = fig2[band]["published"], fig2[band]["gspo"]
        lo, hi = fig2[band]["band_hz"]
        stable = "yes" if p["stable"] else f"no, pole radius {p['pole_radius']:.4f}"
        lines.append(f"| ({band}) {lo:g}-{hi:g} Hz | {p['errors']['rms_gain_db']:.2f} dB / "
                     f"{p['errors']['rms_phase_deg']:.2f} deg | {p['errors']['J']:.3g} | {stable} | "
                     f"{g['errors']['rms_gain_db']:.2f} dB / {g['errors']['rms_phase_deg']:.2f} deg | "
                     f"{g['errors']['J']:.3g} |")
    lines += ["", "`compare/table.md`: every method's errors on the three bands. `compare/fig3.png` (CFE), "
              "`compare/fig4.png` (CRONE), `compare/fig7.png` (step responses from the filters).", "",
              "## Robustness against assistance (paper §IV, Fig. 10)", "",
              "`tradeoff/tradeoff.png`: more assistance, less tolerated model error; the Q-filter order moves "
              "the heavy-plant side only.", ""]
    sections = {
        "step_responses": ("Fig. 7 through the FMUs", "`step_responses/step_responses.png`: integrator, "
                           "low-pass and fractional integrator realised by the FMUs, against the library."),
        "felt_impedance": ("Felt impedance through the FMUs (Eq. 9)", "`felt_impedance/felt_impedance.png`: "
                           "F_h / v measured in co-simulation (plant 0.1 ms, controller 0.5 ms) for r = 0 "
                           "(damper), 0.5 and 1 (spring)."),
        "power_assist": ("Force-sensor-less power assist (Eq. 12)", "`power_assist/power_assist.png`: the "
                         "disturbance observer's estimate of the human force against the true one, assisted "
                         "against unassisted motion, Q-filter order 1 against 1.5."),
        "robustness": ("Robustness to model error through the FMUs (Fig. 10, Eq. 10)", "`robustness/robustness.png`: "
                       "the stability boundary along the true/nominal mass axis found by co-simulating the FMUs "
                       "(a sweep of runs judged from their traces, then bisection), over the small-gain bound "
                       "of Eq. 10, the continuous boundary and the exact boundary of the sampled loop. Quick "
                       "mode (a = 5, 10); `python orchestration/robustness.py` runs all four assistance "
                       "levels and both axes, `--scheduler tcp://HOST:PORT` on a Dask cluster."),
    }
    for name, log in logs.items():
        title, text = sections[name]
        lines += [f"## {title}", "", text, "", "```", log.strip() or "(no output: see the demo's log)", "```", ""]
    return "\n".join(lines)
