"""Dynamic checks: the cases of :mod:`.cases` run on real instances, in child processes.

Parent side, :func:`run_group` starts ``python -m fracimp_fmu.check.dynamic`` with a group of cases on
stdin. The child (:func:`main`) runs them one after the other, each on fresh instances, and prints one
line tagged :data:`CASE_TAG` per case as soon as it is judged, flushed; then it leaves with
``os._exit`` (as :mod:`fracimp_fmu.cosim.sweep` does), so an exit-time abort of pythonfmu 0.7.0 after
correct output (DESIGN.md §7) is no failure. When the process dies (a crash of the FMU, a timeout), the
parent reports the case that was running as failed, with the signal and the FMI call that was active
(from :mod:`faulthandler`'s dump on stderr), and starts a new child for the cases left: the checker
survives every FMU. An FMI call that does not return within ``call_timeout`` seconds is caught in the
child itself (:class:`_Watch`): the case is reported failed, naming the call and its arguments, the child
ends and a new one goes on with the next case; so a hung call costs seconds, not the group's timeout.

The probes stay within the FMU's ``DefaultExperiment`` (from ``startTime``, in steps of ``stepSize``, to
``stopTime`` at most), and an FMU that ends itself legally (``fmi2DoStep`` returns fmi2Discard and
``fmi2GetBooleanStatus(fmi2Terminated)`` is true, FMI 2.0.4 §4.2.3) is not stepped again: the probes
compare what it gave until then.

Kinds of case (``case["kind"]``): ``exports`` (the functions the binary must export, ``host.FUNCTIONS``),
``sequence`` (instantiate, setup, init, steps, terminate, free), ``feedthrough`` (outputs declared without
a dependency on an input do not move when it is set), ``reset``, ``two-instances``, ``state`` and
``serialize`` (round trips of the FMU state), ``variable-step``, ``refuse`` (a bad input or a call out of
order must get an error status and a log message), ``tick-contract`` (DESIGN.md §5 for our FMUs) and
``simulate`` (the cross-check run, compared by the parent).
"""

import faulthandler
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager, nullcontext

__all__ = ["CASE_TAG", "run_group", "main"]

CASE_TAG = "FRACIMP-CHECK-CASE "
STDERR_TAIL = 3000
_REFUSED = ("Error", "Discard")
_N_STEPS = 100
_MIN_STEPS = 20  # fewer default steps than this in the default experiment: the probes step shorter
_HUNG_EXIT = 75  # exit status of a child that ended itself on a hung FMI call (its case is reported)


# ================================================================== parent side

def _fmi_call_of(stderr):
    """The FMI function active when the child died, from faulthandler's dump (innermost fmpy frame)."""
    for line in stderr.splitlines():
        m = re.search(r'File "[^"]*fmpy[/\\](fmi[23])\.py", line \d+ in (\w+)', line)
        if m and m.group(2) not in ("w", "_fmi2Function", "_fmi3Function"):
            api, name = m.groups()
            return name if name.startswith(api) else api + name[0].upper() + name[1:]
    return None


def _died(proc_rc, stderr, timed_out, timeout):
    if timed_out:
        return f"no result within {timeout:g} s (the FMU hangs); the process was killed"
    try:
        how = f"killed by {signal.Signals(-proc_rc).name}" if proc_rc < 0 else f"exit code {proc_rc}"
    except ValueError:
        how = f"exit code {proc_rc}"
    call = _fmi_call_of(stderr)
    where = f" in {call}" if call else ""
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    fatal = [ln for ln in lines if ln.startswith("Fatal Python error")]  # faulthandler's headline
    said = (fatal or [ln for ln in lines if not ln.startswith(("case ", "Extension modules"))] or [""])[-1]
    return f"the host process crashed{where} ({how}){': ' + said[:200] if said else ''}"


def run_group(fmu, unzipdir, cases, *, timeout=180.0, call_timeout=5.0, python=None, slots=None, probe=None):
    """Run ``cases`` on ``fmu`` in child processes; returns ``[(case, [finding dicts], seconds)]``.

    A child that dies is reported on the case it was running; the remaining cases go to a new child.
    ``timeout`` bounds one child process, ``call_timeout`` one FMI call. ``slots`` (a semaphore) limits
    how many children run at once. ``probe``: options of the child's :class:`_Probe` (``{"fmi": 3, ...}``
    for an FMI 3.0 FMU).
    """
    cmd = [python or sys.executable, "-m", "fracimp_fmu.check.dynamic"]
    results = {}
    start = 0
    while start < len(cases):
        spec = json.dumps({"fmu": str(fmu), "unzipdir": str(unzipdir), "cases": cases[start:],
                           "offset": start, "call_timeout": call_timeout, "probe": probe or {}}, allow_nan=True)
        t0 = time.perf_counter()
        if slots is not None:
            slots.acquire()
        try:
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True)
            timed_out = False
            try:
                out, err = proc.communicate(spec, timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, err = proc.communicate()
                timed_out = True
        finally:
            if slots is not None:
                slots.release()
        for line in out.splitlines():
            if line.startswith(CASE_TAG):
                try:
                    r = json.loads(line[len(CASE_TAG):])
                except json.JSONDecodeError:
                    continue
                results[r["index"]] = (r["findings"], r["seconds"])
        missing = [i for i in range(start, len(cases)) if i not in results]
        if not missing:
            break
        i = missing[0]
        if proc.returncode == _HUNG_EXIT and i - 1 in results:  # the hung case is reported: go on after it
            start = i
            continue
        results[i] = ([{"rule": cases[i]["rule"], "subject": cases[i]["subject"], "outcome": "fail",
                        "message": f"{_label(cases[i])}: {_died(proc.returncode, err, timed_out, timeout)}"}],
                      time.perf_counter() - t0)
        start = i + 1
    return [(c, *results[i]) for i, c in enumerate(cases)]


def _label(case):
    return case.get("label") or case["kind"]


# ================================================================== child side

def _finding(case, outcome, message, subject=None):
    return {"rule": case["rule"], "subject": subject or case["subject"], "outcome": outcome, "message": message,
            "section": case.get("section", "")}


def _fmi_name(method):
    return method if method.startswith("fmi") else "fmi2" + method[0].upper() + method[1:]


class _Watch:
    """The child's detector of hung FMI calls: an FMI call running longer than ``limit`` seconds fails the
    running case (one line naming the call and its arguments) and ends the process (:data:`_HUNG_EXIT`)."""

    def __init__(self, limit):
        self.limit = limit
        self.case = None  # (index, case) being run
        self.active = None  # (method, args, start) of the FMI call in progress
        threading.Thread(target=self._run, name="check-watch", daemon=True).start()

    @contextmanager
    def __call__(self, method, args):
        self.active = (method, args, time.perf_counter())
        try:
            yield
        finally:
            self.active = None

    def _run(self):
        while True:
            time.sleep(min(0.05, self.limit / 10))
            active, case = self.active, self.case
            if active is None or case is None or time.perf_counter() - active[2] <= self.limit:
                continue
            method, args, started = active
            index, c = case
            shown = ", ".join(repr(a) for a in args if isinstance(a, (int, float, str)))
            finding = _finding(c, "fail", f"{_label(c)}: {_fmi_name(method)}({shown}) did not return within "
                                          f"{self.limit:g} s (the FMU hangs); the probe process was ended "
                                          f"and the check went on")
            line = {"index": index, "findings": [finding], "seconds": time.perf_counter() - started}
            sys.stdout.write(CASE_TAG + json.dumps(line, allow_nan=True) + "\n")
            sys.stdout.flush()
            os._exit(_HUNG_EXIT)


class _Probe:
    """The FMU loaded in this child: instances, input signals, runs.

    ``fmi`` 3 drives an FMI 3.0 FMU through :mod:`.host3` (``event_mode``, ``clocks``: its
    :class:`~.host3.Instance` options); else FMI 2.0 through :mod:`.host`.
    """

    def __init__(self, fmu, unzipdir, watch=None, fmi=2, **options):
        if fmi == 3:
            from . import host3 as host
        else:
            from . import host

        self.host = host
        self.options = options
        self.watch = watch
        self.log = host.Log()
        self.md, self.unzipdir = host.load(fmu, unzipdir)
        self.vars = {v.name: v for v in self.md.modelVariables}
        de = self.md.defaultExperiment
        self.t0 = float(de.startTime) if de is not None and de.startTime is not None else 0.0
        stop = float(de.stopTime) if de is not None and de.stopTime is not None else None
        span = (stop if stop is not None else self.t0 + 1.0) - self.t0
        self.h = float(de.stepSize) if de is not None and de.stepSize is not None else max(span / 500, 1e-6)
        # the probes stay within the default experiment: at most n steps of h from t0
        self.n = _N_STEPS if stop is None else min(_N_STEPS, int(span / self.h + 1e-9))
        if self.n < _MIN_STEPS:
            self.n, self.h = _MIN_STEPS, span / _MIN_STEPS
        self.inputs = [v for v in self.md.modelVariables if v.causality == "input" and v.type in host.REAL]
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.flags = self.md.coSimulation
        self.count = 0

    def new(self, label="probe"):
        """A fresh instance (raises :class:`InstantiateError` with the FMU's log when it fails)."""
        self.count += 1
        inst = self.host.Instance(self.md, self.unzipdir, f"{label}_{self.count}", self.log, instantiate=False,
                                  watch=self.watch, **self.options)
        try:
            with self.watch(self.host.INSTANTIATE, ()) if self.watch else nullcontext():
                inst.instantiate()
        except Exception:
            said = "; ".join(m["message"] for m in self.log.take())
            raise InstantiateError(f"{self.host.INSTANTIATE} returned NULL" + (f" (the FMU logged: {said!r})" if said
                                                                                else " and logged nothing")) from None
        return inst

    def start(self, v):
        """The start value of a Real variable: a float (0.0 without one), a tuple for an FMI 3.0 array."""
        if getattr(v, "dimensions", None):
            return self.host.start_values(v)
        return float(v.start) if v.start is not None else 0.0

    def signal(self, t, phase=0.0):
        """Values of the Real inputs at time ``t``: start + smooth sines over the run (an array's elements
        each their own phase)."""
        span = _N_STEPS * self.h
        out = {}
        for j, v in enumerate(self.inputs):
            nominal = float(v.nominal) if getattr(v, "nominal", None) not in (None, "") else 0.0
            f = (j + 1.3) / span

            def wave(start, i):
                amp = 0.1 * abs(nominal) if nominal else (0.1 * abs(start) if start else 1e-3)
                return start + amp * math.sin(2 * math.pi * f * (t - self.t0) + j + 0.5 * i + phase)

            start = self.start(v)
            out[v.name] = (tuple(wave(x, i) for i, x in enumerate(start)) if isinstance(start, tuple)
                           else wave(start, 0))
        return out

    def init(self, inst, params=None):
        statuses = inst.initialize(start_time=self.t0, **(params or {}))
        bad = {k: self.host.STATUS[s] for k, s in statuses.items() if s}
        if bad:
            raise ProbeError(f"initialisation: {bad}; log: {self.messages()}")

    def messages(self):
        return "; ".join(f"[{m['status']}] {m['message']}" for m in self.log.take())[:600] or "nothing logged"

    def run(self, inst, k0, k1, h=None, phase=0.0):
        """Steps ``k0 .. k1 - 1`` of ``h`` with the input signal; returns the output rows (fewer when the
        FMU ends itself: ``inst.ended`` is then set, and it is not stepped again)."""
        h = self.h if h is None else h
        rows = []
        for k in range(k0, k1):
            if inst.ended is not None:
                break
            t = self.t0 + k * h
            status = inst.set(**self.signal(t, phase))
            if status:
                raise ProbeError(f"setting the inputs at t = {t!r} returned {self.host.STATUS[status]}; "
                                 f"log: {self.messages()}")
            status = inst.step(t, h)
            if inst.ended is not None:
                break
            if status:
                raise ProbeError(f"{self.host.API}DoStep(t = {t!r}, h = {h!r}) returned {self.host.STATUS[status]}; "
                                 f"log: {self.messages()}")
            rows.append(inst.get(*self.outputs))
        return rows


class ProbeError(RuntimeError):
    """A call of a probe did not return fmi2OK where it must."""


class InstantiateError(ProbeError):
    """fmi2Instantiate failed."""


def _elements(names, row):
    """``(label, value)`` of each value of a row of outputs; an FMI 3.0 array output gives one per element,
    labelled ``name[i]`` (from 1)."""
    for name, v in zip(names, row):
        if isinstance(v, tuple):
            yield from ((f"{name}[{i + 1}]", x) for i, x in enumerate(v))
        else:
            yield name, v


def _each(f, value):
    """``f`` of a value, or of each element of an array's tuple."""
    return tuple(map(f, value)) if isinstance(value, tuple) else f(value)


def _not_finite(names, rows):
    """The first ``(label, value)`` of ``rows`` that is a float and not finite, or None."""
    return next(((n, v) for row in rows for n, v in _elements(names, row)
                 if isinstance(v, float) and not math.isfinite(v)), None)


def _first_difference(a, b, names, k0=0):
    for k, (ra, rb) in enumerate(zip(a, b)):
        for (name, x), (_, y) in zip(_elements(names, ra), _elements(names, rb)):
            if not (x == y or (x != x and y != y)):
                return f"{name} at step {k0 + k}: {x!r} vs {y!r}"
    if len(a) != len(b):
        return f"{len(a)} rows vs {len(b)}"
    return None


def _exports(p, case):
    import ctypes

    functions = p.host.FUNCTIONS
    lib = ctypes.CDLL(str(p.host.library_path(p.md, p.unzipdir)))
    missing = [f for f in functions if not hasattr(lib, f)]
    if missing:
        return [_finding(case, "fail", f"the binary does not export {', '.join(missing)} ({p.host.STANDARD} requires "
                                       f"all {len(functions)} co-simulation functions)")]
    problem, said = p.host.identify(lib)
    if problem:
        return [_finding(case, "fail", problem)]
    return [_finding(case, "pass", f"all {len(functions)} {p.host.STANDARD} co-simulation functions exported; {said}")]


def _ended(p, inst):
    return "" if inst.ended is None else f"; the FMU ended itself in the step from t = {inst.ended!r} ({p.host.ENDED})"


def _sequence(p, case):
    inst = p.new("sequence")
    p.init(inst)
    initial = inst.get(*p.outputs)
    rows = p.run(inst, 0, p.n)
    bad = _not_finite(p.outputs, [initial, *rows])
    statuses = {"fmi2Terminate": inst.call("terminate")[0]}
    said = p.messages()
    inst.free()
    if statuses["fmi2Terminate"]:
        return [_finding(case, "fail", f"fmi2Terminate returned {p.host.STATUS[statuses['fmi2Terminate']]}; "
                                       f"log: {said}", "fmi2Terminate")]
    if bad:
        return [_finding(case, "fail", f"output {bad[0]} = {bad[1]!r} with finite inputs", bad[0])]
    return [_finding(case, "pass", f"instantiate, setup, initialisation, {len(rows)} steps of h = {p.h!r} s, "
                                   f"terminate, free: all fmi2OK, outputs finite{_ended(p, inst)}")]


def _feedthrough(p, case):
    md = p.md
    inputs = {v.name for v in p.inputs}
    checks = []
    for u in md.outputs:
        if u.dependencies is None or u.variable.type not in p.host.COMPARED:
            continue
        free = inputs - {d.name for d in u.dependencies}
        if free:
            checks.append((u.variable.name, sorted(free)))
    if not checks:
        return [_finding(case, "skip", "no output declares itself independent of a Real input")]
    inst = p.new("feedthrough")
    p.init(inst)
    p.run(inst, 0, 5)
    out = []
    for name, free in checks:
        before, = inst.get(name)
        for i in free:
            inst.set(**{i: _each(lambda s: s + 1.0 + abs(s), p.start(p.vars[i]))})
        after, = inst.get(name)
        if _first_difference([[after]], [[before]], [name]):
            out.append(_finding(case, "fail", f"{name} changed from {before!r} to {after!r} when "
                                              f"{', '.join(free)} were set without a step, but ModelStructure "
                                              f"declares no dependency on them (direct feedthrough)", name))
        else:
            out.append(_finding(case, "pass", f"{name} does not move when {', '.join(free)} are set "
                                              f"(no direct feedthrough, as declared)", name))
    inst.free()
    return out


def _reset(p, case):
    inst = p.new("reset")
    p.init(inst)
    n = min(40, p.n)
    first = p.run(inst, 0, n)
    status = inst.call("terminate")[0] or inst.call("reset")[0]
    if status:
        api = p.host.API
        return [_finding(case, "fail", f"{api}Terminate/{api}Reset returned {p.host.STATUS[status]}; log: "
                                       f"{p.messages()}")]
    inst.ended = None
    p.init(inst)
    again = p.run(inst, 0, n)
    inst.free()
    diff = _first_difference(again, first, p.outputs)
    if diff:
        return [_finding(case, "fail", f"after {p.host.API}Reset the same run gives other outputs: {diff}")]
    api = p.host.API
    return [_finding(case, "pass", f"after {api}Terminate and {api}Reset the same {len(first)} steps give identical "
                                   f"outputs{_ended(p, inst)}")]


def _two_instances(p, case):
    if p.flags.canBeInstantiatedOnlyOncePerProcess:
        return [_finding(case, "skip", "canBeInstantiatedOnlyOncePerProcess = true: one instance per process")]
    n = min(40, p.n)
    alone = []
    for phase in (0.0, 1.0):
        inst = p.new("alone")
        p.init(inst)
        alone.append(p.run(inst, 0, n, phase=phase))
        inst.free()
    a, b = p.new("side_a"), p.new("side_b")
    p.init(a)
    p.init(b)
    rows = ([], [])
    for k in range(n):
        rows[0].extend(p.run(a, k, k + 1, phase=0.0))
        rows[1].extend(p.run(b, k, k + 1, phase=1.0))
    a.free()
    b.free()
    for got, want, name in zip(rows, alone, ("first", "second")):
        diff = _first_difference(got, want, p.outputs)
        if diff:
            return [_finding(case, "fail", f"two instances stepped side by side interfere: the {name} gives "
                                           f"other outputs than alone: {diff}")]
    return [_finding(case, "pass", "two instances stepped interleaved with different inputs each give what "
                                   "they give alone, bit for bit")]


def _call_failed(p, case, call, status, what=None):
    """The finding of an FMI ``call`` that returned ``status`` (not OK), with the FMU's log."""
    call = p.host.fmi_name(call)
    return [_finding(case, "fail", f"{what or call} returned {p.host.STATUS[status]}; log: {p.messages()}", call)]


def _state(p, case, serialize):
    n = min(60, p.n)
    k = n // 2
    first = p.new("state")
    p.init(first)
    p.run(first, 0, k)
    if first.ended is not None:
        return [_finding(case, "skip", f"the FMU ended itself in the step from t = {first.ended!r}, before step "
                                       f"{k} where the state would be taken")]
    status, state = first.call("getFMUstate")
    if status:
        return _call_failed(p, case, "getFMUstate", status)
    reference = p.run(first, k, n)
    ended = _ended(p, first)
    if not serialize:
        status = first.call("setFMUstate", state)[0]
        if status:
            return _call_failed(p, case, "setFMUstate", status)
        first.ended = None
        again = p.run(first, k, n)
        what = "restored into the same instance"
    else:
        status, blob = first.call("serializeFMUstate", state)
        if status:
            return _call_failed(p, case, "serializeFMUstate", status)
        fresh = p.new("fresh")
        p.init(fresh)
        status, state2 = fresh.call("deSerializeFMUstate", blob)
        if not status:
            status = fresh.call("setFMUstate", state2)[0]
        if status:
            return _call_failed(p, case, "deSerializeFMUstate", status, f"{p.host.fmi_name('deSerializeFMUstate')}/"
                                f"{p.host.fmi_name('setFMUstate')}")
        again = p.run(fresh, k, n)
        fresh.call("freeFMUstate", state2)
        fresh.free()
        what = f"serialised ({len(blob)} bytes) and restored into a fresh instance"
    first.call("freeFMUstate", state)
    first.free()
    diff = _first_difference(again, reference, p.outputs, k)
    if diff:
        return [_finding(case, "fail", f"the FMU state does not hold the whole model: after the state of step {k} "
                                       f"was {what}, the same inputs give other outputs: {diff}")]
    return [_finding(case, "pass", f"the state of step {k} {what}: steps {k}..{k + len(reference) - 1} repeat "
                                   f"bit for bit{ended}")]


def _variable_step(p, case):
    inst = p.new("variable")
    p.init(inst)
    factors = (1.0, 0.5, 2.0, 0.7, 1.3, 0.25, 3.0)
    t = p.t0
    end = p.t0 + p.n * p.h * (1 + 1e-9)
    taken = cut = 0
    for i in range(3 * len(factors)):
        h = inst.until_tick(t, p.h * factors[i % len(factors)])
        cut += h < p.h * factors[i % len(factors)]
        if t + h > end:
            break
        inst.set(**p.signal(t))
        status = inst.step(t, h)
        if inst.ended is not None:
            break
        if status:
            return [_finding(case, "fail", f"{p.host.API}DoStep(t = {t!r}, h = {h!r}) returned {p.host.STATUS[status]} "
                                           f"although canHandleVariableCommunicationStepSize = true; log: "
                                           f"{p.messages()}", f"{p.host.API}DoStep")]
        bad = _not_finite(p.outputs, [inst.get(*p.outputs)])
        if bad:
            return [_finding(case, "fail", f"output {bad[0]} = {bad[1]!r} after a step of h = {h!r} s")]
        t += h
        taken += 1
    inst.free()
    cut = f" ({cut} of them ended at the next clock tick)" if cut else ""
    return [_finding(case, "pass", f"{taken} steps of {', '.join(f'{f:g}' for f in factors)} x the "
                                   f"default step{cut}: all {p.host.API}OK, outputs finite{_ended(p, inst)}")]


def _refuse(p, case):
    from .actions import run_actions

    inst = p.new("bad")
    acts = run_actions(inst, case["actions"], p.log)
    inst.free()
    i0 = case["offending"]
    before = [a for a in acts[:i0] if a["status"] != "OK"]
    label = case["label"]
    if before:
        return [_finding(case, "fail", f"{label}: the calls before the offending one failed: "
                                       f"{before[0]['op']} returned {before[0]['status']}; {before[0]['log'][:2]}")]
    if any(a["status"] in ("Fatal", "skipped after fatal") for a in acts[i0:]):
        logged = [m for a in acts[i0:] for m in a["log"]]
        call = next(a["op"] for a in acts[i0:] if a["status"] == "Fatal")
        api = p.host.API
        return [_finding(case, "fail", f"{label}: {call} returned {api}Fatal (the instance is lost; a bad input or "
                                       f"call order is an {api}Error); log: {_said(logged)}")]
    # judged: the offending call up to the first step (the calls after it are where the FMU may recover)
    end = next((j for j in range(i0, len(acts)) if acts[j]["op"] == "step"), len(acts) - 1)
    after = acts[i0:end + 1]
    logged = [m for a in after for m in a["log"]]
    refused = [a for a in after if a["status"] in _REFUSED]
    if refused and logged:
        return [_finding(case, "pass", f"{label}: {refused[0]['op']} returned {refused[0]['status']}; logged: "
                                       f"{_said(logged)}")]
    if refused and inst.ended is not None:
        return [_finding(case, "fail", f"{label}: not refused: the FMU ran the step to its own end of the simulation "
                                       f"from t = {inst.ended!r} ({p.host.ENDED}) and logged nothing")]
    if refused:
        return [_finding(case, "fail", f"{label}: {refused[0]['op']} returned {refused[0]['status']} but the FMU "
                                       f"logged no message saying why")]
    if logged:
        return [_finding(case, "fail", f"{label}: logged {_said(logged)} but every call returned {p.host.API}OK "
                                       f"(a master cannot see the error)")]
    return [_finding(case, "fail", f"{label}: silently accepted: every call returned {p.host.API}OK and nothing was "
                                   f"logged")]


def _said(messages):
    if not messages:
        return "nothing"
    first = messages[0]
    more = f" (+{len(messages) - 1} more)" if len(messages) > 1 else ""
    return f"[{first['status']}] {first['message'][:300]}{more}"


def _tick_contract(p, case):
    """DESIGN.md §5: for the same input samples the outputs at common points do not depend on the step.

    ``case["ticks"]``: the declared tick grid ``{"unit", "finest", "what"}`` [s] (the input period, the
    fastest tick), or None (no internal ticks: the outputs of exact integration agree to 1e-9)."""
    ticks = case["ticks"]
    if ticks:
        unit, finest = ticks["unit"], ticks["finest"]
        steps = [finest, unit, 5 * unit, 0.7 * unit]
        exact, what = True, ticks["what"]
    else:
        unit = p.h
        steps = [p.h, 5 * p.h, 10 * p.h, 7 * p.h]
        exact, what = False, "no internal ticks: exact integration, to 1e-9 relative"
    block = 70 * unit  # a whole number of every step size below
    levels = {v.name: [_each(lambda x: x * 3.0 + (j + 1) * 1e-3, p.signal(p.t0 + 0.37 * unit * (j + 3))[v.name])
                       for j in range(2)] for v in p.inputs}
    at_blocks = {}
    for h in steps:
        n = round(2 * block / h)
        inst = p.new("ticks")
        p.init(inst)
        rows = []
        for k in range(n):
            inst.set(**{name: lv[int((k * h) / block + 1e-9)] for name, lv in levels.items()})
            status = inst.step(p.t0 + k * h, h)
            if status:
                return [_finding(case, "fail", f"{p.host.API}DoStep(t = {p.t0 + k * h!r}, h = {h!r}) returned "
                                               f"{p.host.STATUS[status]}; log: {p.messages()}")]
            rows.append(inst.get(*p.outputs))
        inst.free()
        at_blocks[h] = [rows[round(j * block / h) - 1] for j in (1, 2)]
    ref_h = steps[0]
    ref = at_blocks[ref_h]
    if all(v == 0 for row in ref for _, v in _elements(p.outputs, row)):
        return [_finding(case, "warn", "every output is 0 at the common points: the scenario tests nothing")]
    scale = max(1.0, max(abs(v) for row in ref for _, v in _elements(p.outputs, row)))
    for h, got in at_blocks.items():
        for row, want in zip(got, ref):
            for (name, x), (_, y) in zip(_elements(p.outputs, row), _elements(p.outputs, want)):
                if (exact and x != y) or (not exact and abs(x - y) > 1e-9 * scale):
                    return [_finding(case, "fail", f"{name} at a common point is {x!r} when stepped at h = {h!r} s "
                                                   f"but {y!r} at h = {ref_h!r} s ({what})", name)]
    return [_finding(case, "pass", f"outputs at the common points are {'identical' if exact else 'equal'} for "
                                   f"steps {', '.join(f'{h:g}' for h in steps)} s ({what})")]


def _simulate(p, case):
    import numpy as np
    from fmpy import simulate_fmu

    signal = None
    if case.get("input"):
        names = case["input"]["names"]
        signal = np.array([tuple(r) for r in case["input"]["rows"]],
                          dtype=[("time", float)] + [(n, float) for n in names])
    r = simulate_fmu(p.unzipdir, validate=False, start_time=case["start_time"], stop_time=case["stop_time"],
                     output_interval=case["step_size"], input=signal, output=case["outputs"])
    return [{"rule": case["rule"], "subject": case["subject"], "outcome": "pass", "message": "simulated",
             "data": {name: r[name].tolist() for name in r.dtype.names}}]


_KINDS = {"exports": _exports, "sequence": _sequence, "feedthrough": _feedthrough, "reset": _reset,
          "two-instances": _two_instances, "state": lambda p, c: _state(p, c, False),
          "serialize": lambda p, c: _state(p, c, True), "variable-step": _variable_step, "refuse": _refuse,
          "tick-contract": _tick_contract, "simulate": _simulate}


def _run_case(p, case):
    try:
        return _KINDS[case["kind"]](p, case)
    except InstantiateError as e:
        return [_finding(case, "fail", f"{_label(case)}: {e}", p.host.INSTANTIATE)]
    except ProbeError as e:
        return [_finding(case, "fail", f"{_label(case)}: {e}")]
    except Exception as e:
        return [_finding(case, "fail", f"{_label(case)}: the probe failed on this FMU: {type(e).__name__}: {e}; "
                                       f"log: {p.messages()}")]


def main():
    """Child: run the cases of the JSON spec on stdin, one tagged line per case, then ``os._exit``."""
    faulthandler.enable()  # a crash of the FMU dumps the Python stack: the parent names the FMI call
    spec = json.loads(sys.stdin.read())
    watch = _Watch(spec.get("call_timeout", 5.0))
    try:
        p, failed = _Probe(spec["fmu"], spec["unzipdir"], watch, **spec.get("probe", {})), None
    except Exception as e:  # fmpy cannot read it, the binary does not load: every case says so
        p, failed = None, f"cannot load the FMU: {type(e).__name__}: {e}"
    for i, case in enumerate(spec["cases"]):
        t = time.perf_counter()
        print(f"case {spec['offset'] + i}: {_label(case)}", file=sys.stderr, flush=True)
        watch.case = (spec["offset"] + i, case)
        findings = [_finding(case, "fail", f"{_label(case)}: {failed}")] if failed else _run_case(p, case)
        watch.case = None
        line = {"index": spec["offset"] + i, "findings": findings, "seconds": time.perf_counter() - t}
        sys.stdout.write(CASE_TAG + json.dumps(line, allow_nan=True) + "\n")
        sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # no exit handlers: pythonfmu 0.7.0 can abort at exit after correct output (DESIGN.md §7)


if __name__ == "__main__":
    main()
