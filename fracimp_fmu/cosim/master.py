"""The multirate master: runs any FMI 2.0 and FMI 3.0 co-simulation FMUs on an integer-tick clock (DESIGN.md §6).

Jacobi transfer with zero-order hold by default: at a clock time, every instance due to step reads the
latest outputs of its sources (those after the sources' last completed steps), then all due instances
step; the result does not depend on the order instances are listed. A step is completed at its end time:
a controller stepping every 0.5 ms publishes its outputs 0.5 ms after the point it read its inputs, even
to a plant stepping every 0.1 ms (as libcosim does). ``gauss-seidel`` steps the due instances one after
another in ``system.order``, each reading the freshest outputs at once.

Time is ``ticks / ticks_per_second`` with integer ticks (1 ns by default) and a step is the difference of
its two end times, the arithmetic libcosim uses, so the two masters hand FMUs bit-identical times. A step
that does not divide the run makes the instance's last step shorter, ending at the stop time (refused
at validation for an FMU that does not declare canHandleVariableCommunicationStepSize).
"""

import atexit
import ctypes
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time as _time
import warnings
from ctypes import POINTER, c_double, c_int, c_uint, c_void_p
from pathlib import Path

import numpy as np
from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

from ..archive import extract_fmu
from ..errors import RunError
from ..progress import Progress
from . import fmi3, native
from .result import Result
from .schema import SchemaError
from .validate import clock_ticks, validate_system

__all__ = ["CosimError", "RecordingTooLarge", "UndrivenInputWarning", "run_system"]

STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]


class CosimError(RunError):
    """An FMU failed: names the instance, the FMI call, the time and the FMU's own log messages."""

    def __init__(self, instance, call, time, status, messages):
        self.instance, self.call, self.time, self.status, self.messages = instance, call, time, status, messages
        label = STATUS[status] if 0 <= status < len(STATUS) else f"status {status}"
        text = f"instance {instance!r}: {call} returned {label} at t = {time!r} s"
        if messages:
            text += "; FMU log: " + " | ".join(messages[-5:])
        super().__init__(text)


def _unescape_percent(text):
    """An FMI 2.0 log message is a printf format: ``%%`` is a ``%`` (our FMUs and other compliant ones
    double every ``%`` of plain text). A message with any other conversion stays as it is: its arguments
    are C varargs, out of reach of a ctypes callback, and formatting it with them would trust the FMU
    with the host's memory (a ``%s`` of a raw text reads a pointer that is not there)."""
    if "%" not in text or re.search(r"%[^%]", text.replace("%%", "")):
        return text
    return text.replace("%%", "%")


class _Log:
    """Collects FMU log messages per instance (FMI 2.0: ``%%`` unescaped, see :func:`_unescape_percent`)."""

    def __init__(self, sink):
        self.sink = sink
        self.messages = {}
        self.callback = fmi2CallbackLoggerTYPE(self._log)

    def _log(self, env, instance, status, category, message):
        name = (instance or b"?").decode("utf-8", "replace")
        text = _unescape_percent((message or b"").decode("utf-8", "replace"))
        self.messages.setdefault(name, []).append(text)
        if self.sink is not None:
            label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
            self.sink.write(f"[{label}] {name}: {text}\n")


class _Slave:
    """One running instance: the fmpy object plus the raw C entry points used in the stepping loop."""

    def __init__(self, inst, md, unzipdir, callbacks, logging_on):
        self.name = inst.name
        self.md = md
        self.vars = {v.name: v for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=inst.name)
        self.fmu.instantiate(callbacks=callbacks, loggingOn=logging_on)
        self.c = self.fmu.component
        dll = self.fmu.dll
        self.do_step = dll.fmi2DoStep
        self.do_step.argtypes = [c_void_p, c_double, c_double, c_int]
        self.do_step.restype = c_int
        self._fn = {}
        for t, ctype in _TYPES2.items():
            for op in ("Get", "Set"):
                f = getattr(dll, f"fmi2{op}{t}")
                f.argtypes = [c_void_p, POINTER(c_uint), ctypes.c_size_t, POINTER(ctype)]
                f.restype = c_int
                self._fn[op, t] = f
        self.get_real, self.set_real = self._fn["Get", "Real"], self._fn["Set", "Real"]  # the native kernel's
        self.fatal = False
        self.initialized = False

    def vr_array(self, names):
        return _Group2(self, names)

    def set_values(self, group, buf, check, t):
        """Set the group's variables from the master's buffer ``buf`` (doubles), each by its FMI type."""
        if group.reals_only:
            check(self, self.set_real(self.c, group.vrs, group.n, buf), "fmi2SetReal", t)
            return
        for typ, (pos, vrs, values) in group.typed.items():
            for j, p in enumerate(pos):
                values[j] = (buf[p] if typ == "Real" else
                             fmi3.integer_of(buf[p], c_int, self.name, group.names[p], t) if typ == "Integer" else
                             int(buf[p]))
            check(self, self._fn["Set", typ](self.c, vrs, len(vrs), values), f"fmi2Set{typ}", t)

    def get_values(self, group, buf, check, t):
        """Read the group's variables into the master's buffer ``buf`` as doubles (a Boolean as 0 or 1)."""
        if group.reals_only:
            check(self, self.get_real(self.c, group.vrs, group.n, buf), "fmi2GetReal", t)
            return
        for typ, (pos, vrs, values) in group.typed.items():
            check(self, self._fn["Get", typ](self.c, vrs, len(vrs), values), f"fmi2Get{typ}", t)
            for j, p in enumerate(pos):
                buf[p] = float(bool(values[j])) if typ == "Boolean" else float(values[j])

    def enter_initialization(self, t0, t_stop, parameters, check):
        check(self, self.fmu.fmi2SetupExperiment(self.c, 0, 0.0, t0, 1, t_stop), "fmi2SetupExperiment", t0)
        _set_parameters(self, parameters, check, t0)
        check(self, self.fmu.fmi2EnterInitializationMode(self.c), "fmi2EnterInitializationMode", t0)
        self.initialized = True

    def exit_initialization(self, check, t0):
        check(self, self.fmu.fmi2ExitInitializationMode(self.c), "fmi2ExitInitializationMode", t0)

    def release(self):
        if self.initialized:
            self.fmu.fmi2Terminate(self.c)
        self.fmu.fmi2FreeInstance(self.c)


_TYPES2 = {"Real": c_double, "Integer": c_int, "Boolean": c_int}
"""FMI 2.0 types the master exchanges -> the C type of their ``fmi2Get<Type>``/``fmi2Set<Type>`` values
(``fmi2Boolean`` is an int; Enumeration goes through Integer, FMI 2.0.4 §2.1.7)."""


class _Group2:
    """Variables of one FMI 2.0 exchange (``vr_array``): their value references in buffer order and, per
    FMI type, their positions in the master's buffer with a typed value array.

    A group of Real variables only (``reals_only``) is set and got in one ``fmi2SetReal``/``fmi2GetReal``
    call on the master's buffer itself, the only kind the native kernel steps.
    """

    def __init__(self, slave, names):
        self.n, self.names = len(names), list(names)
        self.vrs = (c_uint * self.n)(*[slave.vars[n].valueReference for n in names])
        typed = {}
        for pos, name in enumerate(names):
            v = slave.vars[name]
            t = "Integer" if v.type == "Enumeration" else v.type
            typed.setdefault(t, ([], []))
            typed[t][0].append(pos)
            typed[t][1].append(v.valueReference)
        self.reals_only = set(typed) <= {"Real"}
        self.typed = {t: (pos, (c_uint * len(vrs))(*vrs), (_TYPES2[t] * len(vrs))())
                      for t, (pos, vrs) in typed.items()}


def _ticks_per_second(resolution):
    """Integer clock ticks per second when the resolution divides a second (1 ns -> 1e9), else None."""
    inv = 1.0 / resolution
    return round(inv) if abs(inv - round(inv)) < 1e-9 * inv else None


def run_system(system, *, stop_time=None, output_interval=None, progress=False, log=None, logging_on=False,
               use_native=True):
    """Run ``system`` and return a :class:`~fracimp_fmu.cosim.result.Result`.

    Parameters
    ----------
    system : System
    stop_time : float, optional
        Overrides ``system.stop_time``.
    output_interval : float, optional
        Record every instance on this grid [s] (a multiple of the common step), and at the stop time,
        instead of after each of its own steps; keeps memory bounded on long runs. Overrides
        ``system.output_interval``.
    progress : bool or callable
        ``True`` shows progress on stderr; a callable is called as ``progress(done, total)`` with
        clock periods done so far (between chunks of the stepping loop).
    log : file-like, optional
        Where FMU log messages go (``sys.stderr`` for the terminal); they are always kept for errors.
    logging_on : bool
        Ask the FMUs to log (``loggingOn`` of ``fmi2Instantiate``).
    use_native : bool
        Step in the compiled kernel (:mod:`~fracimp_fmu.cosim.native`) when it is available; the
        Python loop gives bit-identical results, only slower.

    Returns
    -------
    Result
        ``Result.partial`` is true when SIGINT or SIGTERM stopped the run (between two steps, in the
        main thread): every instance is freed and the rows recorded so far are returned; a line on
        stderr says so.

    Raises
    ------
    ValidationError
        The system is invalid (before any FMU is instantiated).
    RecordingTooLarge
        The recording would not fit in the memory available (before any FMU is instantiated).
    CosimError
        An FMU returned Discard, Error or Fatal; every instance has been freed.
    """
    if stop_time is not None:
        system.stop_time = stop_time
    if output_interval is not None:
        system.output_interval = output_interval
    system.__post_init__()
    t_setup = _time.perf_counter()
    descriptions, steps = validate_system(system)
    tps = _ticks_per_second(system.resolution)

    def seconds(ticks):  # libcosim: double(nanoseconds) / 1e9
        return ticks / tps if tps else ticks * system.resolution

    start = round(system.start_time / system.resolution)
    stop = round(system.stop_time / system.resolution)
    macro = math.gcd(*steps.values())
    n_periods = -(-(stop - start) // macro)  # the last one ends at the stop time, maybe early
    record_every = None
    if system.output_interval is not None:
        ticks = clock_ticks(system.output_interval, system.resolution)
        if ticks is None or ticks % macro:
            raise SchemaError(f"experiment.output_interval = {system.output_interval!r} s: must be a multiple of "
                              f"the common step {seconds(macro)!r} s")
        record_every = ticks // macro
    outs, recorded = _outputs(system, descriptions)
    _check_memory(system, outs, steps, macro, n_periods, record_every)
    _warn_undriven(system, descriptions)

    log_sink = _Log(log)
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = log_sink.callback
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

    slaves = {}
    interrupt = Interrupt()

    def check(slave, status, call, t):
        if status > 1:
            slave.fatal = slave.fatal or status == 4
            raise CosimError(slave.name, call, t, status, log_sink.messages.get(slave.name, []))

    try:
        interrupt.install()
        for inst in system.instances:
            md = descriptions[inst.name]
            if fmi3.is_fmi3(md):
                slaves[inst.name] = fmi3.Instance3(inst, md, _unzipped(inst.fmu), log_sink, logging_on,
                                                   system.resolution, start, steps[inst.name])
            else:
                slaves[inst.name] = _Slave(inst, md, _unzipped(inst.fmu), callbacks, logging_on)
        plan = _Plan(system, slaves, steps, macro, start, stop, outs, recorded)
        t0 = seconds(start)
        for inst in system.instances:
            slaves[inst.name].enter_initialization(t0, seconds(stop), inst.parameters, check)
        plan.initial_exchange(check, t0)
        for inst in system.instances:
            slaves[inst.name].exit_initialization(check, t0)
        plan.record_initial(check, t0)
        plan.prepare(n_periods, record_every)
        t_step = _time.perf_counter()
        # The native kernel calls fmi2SetReal and fmi2GetReal only: a system with an FMI 3.0 instance, or
        # exchanging FMI 2.0 Integer, Enumeration or Boolean variables, steps in Python.
        kernel = native.load() if use_native and plan.reals_only() else None
        bar = progress if callable(progress) else None
        shown = Progress("co-simulation", seconds(stop) - t0, unit="s simulated",
                         enabled=progress is True) if not callable(progress) else None
        chunk = max(1, min(n_periods, 20000))
        done = n_periods
        for m0 in range(0, n_periods, chunk):
            m1 = min(n_periods, m0 + chunk)
            plan.load_signals(m0, m1, seconds)
            if kernel is None:
                reached = plan.run_python(m0, m1, seconds, check, interrupt.flag)
            else:
                reached = kernel.run(plan, m0, m1, tps, system.resolution, interrupt.flag, check)
            if reached < m1:
                done = reached
                break
            if bar is not None:
                bar(m1, n_periods)
            if shown is not None and m1 < n_periods:
                shown.update(seconds(start + m1 * macro) - t0)
        reached_t = seconds(min(start + done * macro, stop))
        if shown is not None:
            shown.done = reached_t - t0
            shown.close()
        result = plan.result(seconds, done)
        result.timing = {"setup_s": t_step - t_setup, "stepping_s": _time.perf_counter() - t_step,
                         "native": kernel is not None}
        result.units = _units(descriptions, result.names)
        result.title = _title(system, descriptions)
        result.reached = reached_t
        if done < n_periods:
            result.partial, result.signal = True, signal.Signals(interrupt.flag.value).name
            sys.stderr.write(f"interrupted ({result.signal}) at t = {reached_t!r} s of {seconds(stop)!r} s: "
                             f"stopped between steps; the results so far are kept, marked partial\n")
            sys.stderr.flush()
        return result
    finally:
        for s in slaves.values():
            # After Fatal an instance must not be called again (DESIGN.md §7): leave it alone.
            if s.fatal:
                continue
            try:
                s.release()
            except Exception:  # freeing must reach every instance even if one misbehaves
                pass
        interrupt.restore()


class Interrupt:
    """SIGINT and SIGTERM handlers that only set a flag, installed while a run lasts.

    The flag (the signal's number) is read between steps, by the Python loop and by the native kernel,
    so an interrupt never raises inside an FMU's code. Only in the main thread (where Python runs
    signal handlers); a signal ignored when the run starts (nohup, a CI runner) stays ignored.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.flag = ctypes.c_int(0)
        self.previous = {}

    def _handle(self, signum, frame):
        if not self.flag.value:
            self.flag.value = signum

    def install(self):
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in self.SIGNALS:
            if signal.getsignal(sig) is not signal.SIG_IGN:
                self.previous[sig] = signal.signal(sig, self._handle)

    def restore(self):
        for sig, handler in self.previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        self.previous.clear()


class RecordingTooLarge(ValueError):
    """The recording a run would make does not fit in the memory available."""


def _outputs(system, descriptions):
    """``(outs, recorded)``: per instance the outputs read after each step (connected or recorded) and
    the recorded ones."""
    record = system.record
    if record is None:
        record = [f"{n}.{v.name}" for n, md in descriptions.items() for v in md.modelVariables
                  if v.causality == "output" and fmi3.kind(v.type) == "real"
                  and not getattr(v, "dimensions", None)]
    outs = {i.name: [] for i in system.instances}
    for name in [c.source for c in system.connections] + list(record):
        inst, _, var = name.partition(".")
        if var not in outs[inst]:
            outs[inst].append(var)
    recorded = {i.name: [] for i in system.instances}
    for name in record:
        inst, _, var = name.partition(".")
        recorded[inst].append(var)
    return outs, recorded


def _available_memory():
    """Bytes of memory available now (``MemAvailable``), or ``None`` where it cannot be read."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _check_memory(system, outs, steps, macro, n_periods, record_every):
    """Refuse, before anything is allocated, a recording larger than the memory available.

    A run holds its rows (one float per output per row) and the combined table written to a file
    (one float per recorded variable per row of the densest instance); this counts both.
    """
    rows = {n: (-(-n_periods // record_every) if record_every else -(-n_periods // (steps[n] // macro))) + 1
            for n in outs}
    n_rec = sum(len(v) for v in outs.values())
    need = 8 * (sum(rows[n] * max(1, len(outs[n])) for n in outs) + max(rows.values()) * (n_rec + 1))
    have = _available_memory()
    if have is None or need <= have // 2:
        return
    densest = max(rows.values())
    # A grid of k clock periods per row (k = 1, 2, 5, 10, 20, ...) that would take a quarter of it.
    wanted = n_periods * need / densest / (have / 4)
    k = next(m * 10**e for e in range(40) for m in (1, 2, 5) if m * 10**e >= wanted)
    grid = k * macro * system.resolution
    raise RecordingTooLarge(f"recording this run needs {_bytes(need)} ({densest:.3g} rows of the densest "
                            f"instance), more than half the {_bytes(have)} of memory available; record on a "
                            f"coarser grid, e.g. output_interval = {grid:.3g} s (--output-interval), or "
                            f"fewer variables ([record] variables)")


def _bytes(n):
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} EiB"


def _warn_undriven(system, descriptions):
    """Say once which inputs nothing drives and no parameter sets: they stay at their start values for the
    whole run."""
    driven = {c.target for c in system.connections} | set(system.inputs)
    driven |= {f"{i.name}.{p}" for i in system.instances for p in i.parameters}  # held at the value set
    idle = [f"{n}.{v.name} = {v.start if v.start is not None else 0}"
            for n, md in descriptions.items() for v in md.modelVariables
            if v.causality == "input" and v.type != "Clock" and f"{n}.{v.name}" not in driven]
    if idle:
        warnings.warn(f"input(s) neither connected, driven nor set, held at their start values for the whole "
                      f"run: {', '.join(idle)}", UndrivenInputWarning, stacklevel=3)


class UndrivenInputWarning(UserWarning):
    """Inputs of a system that no connection and no signal drives."""


def _title(system, descriptions):
    """What ran, in a line: each instance's model and step, the interval and the transfer scheme."""
    def step(h):
        return f"{h * 1e3:g} ms" if h < 1 else f"{h:g} s"

    parts = [f"{i.name}: {descriptions[i.name].modelName} every {step(i.step)}" for i in system.instances]
    return f"{', '.join(parts)}; {system.start_time:g} to {system.stop_time:g} s, {system.algorithm}"


def _units(descriptions, names):
    """``{'instance.variable': unit}`` from the modelDescriptions (the variable's or its type's unit)."""
    units = {}
    for name in names:
        inst, _, var = name.partition(".")
        v = next((v for v in descriptions[inst].modelVariables if v.name == var), None)
        unit = getattr(v, "unit", None) or getattr(getattr(v, "declaredType", None), "unit", None)
        if unit:
            units[name] = unit
    return units


_UNZIPPED = {}  # (path, mtime, size) -> folder, under one temporary root removed at exit
_UNZIP_ROOT = []


def _unzipped(fmu):
    """The FMU unpacked once per process, kept until exit.

    An FMU that embeds Python (pythonfmu) keeps its modules imported after the instance is freed, and may
    read its files later (a module imported on first use); deleting the folder after a run would break
    the next run of the same FMU in this process.
    """
    fmu = Path(fmu).resolve()
    stat = fmu.stat()
    key = (str(fmu), stat.st_mtime_ns, stat.st_size)
    if key not in _UNZIPPED:
        if not _UNZIP_ROOT:
            _UNZIP_ROOT.append(tempfile.mkdtemp(prefix="fracimp-cosim-"))
            atexit.register(shutil.rmtree, _UNZIP_ROOT[0], True)
        _UNZIPPED[key] = str(extract_fmu(fmu, tempfile.mkdtemp(dir=_UNZIP_ROOT[0])))
    return _UNZIPPED[key]


def _set_parameters(slave, parameters, check, t0):
    for name, value in parameters.items():
        v = slave.vars[name]
        vr = (c_uint * 1)(v.valueReference)
        if v.type == "Real":
            status = slave.fmu.fmi2SetReal(slave.c, vr, 1, (c_double * 1)(value))
        elif v.type in ("Integer", "Enumeration"):
            status = slave.fmu.fmi2SetInteger(slave.c, vr, 1,
                                              (c_int * 1)(fmi3.integer_of(value, c_int, slave.name, name, t0)))
        elif v.type == "Boolean":
            status = slave.fmu.fmi2SetBoolean(slave.c, vr, 1, (c_int * 1)(int(value)))
        else:
            status = slave.fmu.fmi2SetString(slave.c, vr, 1, (ctypes.c_char_p * 1)(value.encode()))
        check(slave, status, f"fmi2Set{v.type} of parameter {name!r}", t0)


class _Plan:
    """Pre-computed buffers and index maps so the stepping loop does no lookups.

    The run is ``n_periods`` clock periods of ``macro`` ticks (the greatest common divisor of the
    steps); the last period, and each instance's last step, end at the stop time, shorter if the
    steps do not divide the run.
    """

    def __init__(self, system, slaves, steps, macro, start, stop, outs, recorded):
        self.system = system
        self.order = [slaves[n] for n in (system.order or [i.name for i in system.instances])]
        self.slaves = slaves
        self.every = {n: steps[n] // macro for n in slaves}
        self.step_ticks = steps
        self.macro = macro
        self.start, self.stop = start, stop
        self.gauss_seidel = system.algorithm == "gauss-seidel"
        self.outs, self.recorded = outs, recorded
        self.out_vr = {n: slaves[n].vr_array(v) for n, v in self.outs.items()}
        # new_buf: outputs after the instance's last step; out_buf: what its targets read (published at
        # the step's end time). Records are taken from new_buf per step and from out_buf on a grid.
        self.new_buf = {n: (c_double * max(1, len(v)))() for n, v in self.outs.items()}
        self.out_buf = {n: (c_double * max(1, len(v)))() for n, v in self.outs.items()}
        self.new_np = {n: np.frombuffer(self.new_buf[n], dtype=float)[: len(v)] for n, v in self.outs.items()}
        self.out_np = {n: np.frombuffer(self.out_buf[n], dtype=float)[: len(v)] for n, v in self.outs.items()}
        # Inputs: from connections (source instance, position in its outputs) and from signals.
        self.links = {n: [] for n in slaves}
        self.in_names = {n: [] for n in slaves}
        for c in system.connections:
            si, _, sv = c.source.partition(".")
            ti, _, tv = c.target.partition(".")
            self.links[ti].append((len(self.in_names[ti]), si, self.outs[si].index(sv)))
            self.in_names[ti].append(tv)
        self.signals = {n: [] for n in slaves}
        for target, sig in system.inputs.items():
            ti, _, tv = target.partition(".")
            self.signals[ti].append((len(self.in_names[ti]), sig))
            self.in_names[ti].append(tv)
        self.sig_pos = {n: [pos for pos, _ in self.signals[n]] for n in slaves}
        self.in_vr = {n: slaves[n].vr_array(v) for n, v in self.in_names.items()}
        self.in_buf = {n: (c_double * max(1, len(v)))() for n, v in self.in_names.items()}
        self.rows = {}

    def _gather(self, name, t):
        buf = self.in_buf[name]
        for pos, src, idx in self.links[name]:
            buf[pos] = self.out_buf[src][idx]
        for pos, sig in self.signals[name]:
            buf[pos] = float(sig.evaluate(t))

    def _push(self, slave, check, t):
        if self.in_names[slave.name]:
            slave.set_values(self.in_vr[slave.name], self.in_buf[slave.name], check, t)

    def _pull(self, slave, check, t):
        if self.outs[slave.name]:
            slave.get_values(self.out_vr[slave.name], self.new_buf[slave.name], check, t)

    def reals_only(self):
        """Whether every exchange is of FMI 2.0 Real variables (what the native kernel steps)."""
        return all(isinstance(s, _Slave) and self.in_vr[n].reals_only and self.out_vr[n].reals_only
                   for n, s in self.slaves.items())

    def _publish(self, name):
        self.out_np[name][:] = self.new_np[name]

    def initial_exchange(self, check, t0):
        """In initialization mode: outputs at t0 feed the inputs at t0 (signals evaluated at t0)."""
        for s in self.order:
            self._pull(s, check, t0)
            self._publish(s.name)
        for s in self.order:
            self._gather(s.name, t0)
            self._push(s, check, t0)

    def record_initial(self, check, t0):
        for s in self.order:
            self._pull(s, check, t0)
            self._publish(s.name)

    def steps_in(self, name, m0, m1):
        """Indices ``k0, k1``: the instance's steps starting in clock periods ``m0 .. m1-1``."""
        every = self.every[name]
        return -(-m0 // every), -(-m1 // every)

    def prepare(self, n_periods, record_every=None):
        """Allocate the records for ``n_periods`` clock periods (the memory was estimated before).

        Rows are recorded after each step of an instance, or, with ``record_every`` (in clock periods),
        for every instance at each multiple of it and at the stop time.
        """
        names = list(self.slaves)
        self.n_periods = n_periods
        self.record_every = record_every
        n_rows = {n: (-(-n_periods // record_every) if record_every else self.steps_in(n, 0, n_periods)[1]) + 1
                  for n in names}
        self.rows = {n: np.zeros((n_rows[n], len(self.outs[n]))) for n in names}
        for n in names:
            self.rows[n][0] = self.new_np[n]
        self.row_ticks = {n: (record_every * self.macro if record_every else self.step_ticks[n]) for n in names}
        self.step_index = dict.fromkeys(names, 0)

    def load_signals(self, m0, m1, seconds):
        """Evaluate the signals, vectorised, at the start of each step an instance starts in periods
        ``m0 .. m1-1``: row ``k - sig_base`` holds the inputs of the instance's step ``k``."""
        self.sig_base, self.sig_values = {}, {}
        for n in self.slaves:
            k0, k1 = self.steps_in(n, m0, m1)
            times = seconds(self.start + np.arange(k0, k1) * self.step_ticks[n])
            self.sig_base[n] = k0
            self.sig_values[n] = np.ascontiguousarray(
                np.column_stack([sig.evaluate(times) for _, sig in self.signals[n]]) if self.signals[n]
                else np.zeros((k1 - k0, 0)))

    def run_python(self, m0, m1, seconds, check, interrupt):
        """Clock periods ``m0 .. m1-1`` in Python (the native kernel does the same, faster); returns the
        period reached: ``m1``, or the first period not run when ``interrupt`` was set."""
        names = list(self.slaves)
        period = math.lcm(*self.every.values())
        due_of = [[s for s in self.order if p % self.every[s.name] == 0] for p in range(period)] \
            if period <= 10000 else None
        # Instances whose step ends at the end of period p (their outputs are published then).
        ends_of = [[n for n in names if (p + 1) % self.every[n] == 0] for p in range(period)] \
            if period <= 10000 else None
        step_index, rec, record_every, last = self.step_index, self.rows, self.record_every, self.n_periods - 1
        for m in range(m0, m1):
            if interrupt.value:
                return m
            due = due_of[m % period] if due_of else [s for s in self.order if m % self.every[s.name] == 0]
            tick = self.start + m * self.macro
            t = seconds(tick)
            # As libcosim: h = time(end) - time(t), so that t + h is exactly the next point.
            hs = {s.name: seconds(min(tick + self.step_ticks[s.name], self.stop)) - t for s in due}
            if self.gauss_seidel:
                for s in due:
                    self._gather_step(s.name, step_index[s.name])
                    self._push(s, check, t)
                    check(s, s.do_step(s.c, t, hs[s.name], 1), "fmi2DoStep", t)
                    self._pull(s, check, t)
                    self._publish(s.name)
            else:
                for s in due:
                    self._gather_step(s.name, step_index[s.name])
                for s in due:
                    self._push(s, check, t)
                for s in due:
                    check(s, s.do_step(s.c, t, hs[s.name], 1), "fmi2DoStep", t)
                for s in due:
                    self._pull(s, check, t)
            for s in due:
                step_index[s.name] += 1
            ending = names if m == last else ends_of[m % period] if ends_of else \
                [n for n in names if (m + 1) % self.every[n] == 0]
            for n in ending:
                self._publish(n)
            if record_every is None:
                for s in due:
                    rec[s.name][step_index[s.name]] = self.new_np[s.name]
            elif (m + 1) % record_every == 0 or m == last:
                r = -(-(m + 1) // record_every)
                for n in names:
                    rec[n][r] = self.out_np[n]
        return m1

    def _gather_step(self, name, k):
        buf = self.in_buf[name]
        for pos, src, idx in self.links[name]:
            buf[pos] = self.out_buf[src][idx]
        row = self.sig_values[name][k - self.sig_base[name]]
        for j, pos in enumerate(self.sig_pos[name]):
            buf[pos] = row[j]

    def result(self, seconds, done):
        """The rows recorded in the first ``done`` clock periods (all of them after a whole run)."""
        out = {}
        for n, rows in self.rows.items():
            if done >= self.n_periods:
                filled = rows.shape[0]
            elif self.record_every:
                filled = done // self.record_every + 1
            else:
                filled = self.step_index[n] + 1
            ticks = np.minimum(self.start + np.arange(filled) * self.row_ticks[n], self.stop)
            dtype = [("time", float)] + [(v, float) for v in self.recorded[n]]
            arr = np.zeros(filled, dtype=dtype)
            arr["time"] = seconds(ticks)
            for v in self.recorded[n]:
                arr[v] = rows[:filled, self.outs[n].index(v)]
            out[n] = arr
        return Result(out)
