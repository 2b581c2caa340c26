"""FMI 3.0 Co-Simulation instances in the master: typed variables, Event Mode and periodic input clocks.

An :class:`Instance3` has the stepping interface of the master's FMI 2.0 instances (values travel as
doubles in the master's buffers; each FMI 3.0 type is set and got through its own function from
:data:`TYPES`), so both kinds run side by side in one system, in the Python loop.

How clocks are scheduled (README, "FMI 3.0"): the master supports time-based periodic input clocks
(``intervalVariability`` constant, fixed or tunable; FMI 3.0 §2.4.7). Clock ``c`` ticks at
``startTime + shift + j interval``, on the master's integer tick grid; a tick must fall on a
communication point of its instance (validation refuses an interval or shift that is not a multiple of
the instance's step). Before the step that starts at a tick, with ``eventModeUsed = true``, the master
enters Event Mode, activates every clock that ticks then in one ``fmi3SetClock`` call, sets the clocked
inputs of the active clocks (and the other inputs), calls ``fmi3UpdateDiscreteStates`` until it no longer
asks for an update (at most :data:`MAX_EVENT_ITERATIONS` times), reads the clocked outputs of the active
clocks, and enters Step Mode. Clocked variables are exchanged in Event Mode only: between ticks a clocked
output holds the value read at its clock's last tick (its start value, or 0, before the first one). When
two clocks tick at once the FMU sees both active in the same Event Mode and evaluates its partitions in
its own order (our FMUs: the input partition first). An FMU without ``hasEventMode`` is instantiated
with ``eventModeUsed = false`` and steps as an FMI 2.0 FMU does.
"""

import ctypes
import functools
import math
import zipfile
from ctypes import POINTER, c_bool, c_char_p, c_double, c_float, c_int, c_uint, c_void_p
from dataclasses import dataclass
from fractions import Fraction
from xml.etree import ElementTree

from fmpy.fmi3 import FMU3Slave

from ..errors import RunError

__all__ = ["EventError", "Instance3", "TransferError", "integer_of", "MAX_EVENT_ITERATIONS", "TYPES", "clock_problems", "is_fmi3", "kind",
           "read_clocks"]

MAX_EVENT_ITERATIONS = 100
"""``fmi3UpdateDiscreteStates`` calls in one Event Mode before the master gives up (an FMU that never
settles is an error, not a hang)."""

TYPES = {
    "Float64": c_double, "Float32": c_float,
    "Int8": ctypes.c_int8, "UInt8": ctypes.c_uint8, "Int16": ctypes.c_int16, "UInt16": ctypes.c_uint16,
    "Int32": ctypes.c_int32, "UInt32": ctypes.c_uint32, "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64,
    "Boolean": c_bool,
}
"""FMI 3.0 numeric and Boolean types -> the C type of their ``fmi3Get<Type>``/``fmi3Set<Type>`` values
(Enumeration goes through Int64, as the standard says)."""

_KINDS = {"Real": "real", "Float64": "real", "Float32": "real", "Integer": "integer", "Enumeration": "integer",
          "Boolean": "boolean", "String": "string", "Binary": "binary", "Clock": "clock"}
_KINDS.update({t: "integer" for t in TYPES if t.startswith(("Int", "UInt"))})

_PERIODIC = ("constant", "fixed", "tunable")


class EventError(RunError):
    """An FMI 3.0 instance broke the event protocol (never settled, ended itself, returned early) or
    reported a clock interval the master cannot schedule."""


class TransferError(RunError):
    """A value the master passes on (from a connection or an input signal) does not fit the type of the
    variable that receives it."""


@functools.cache  # integer_of runs at every integer set of every step: the range once per C type
def _integer_range(ctype):
    bits = 8 * ctypes.sizeof(ctype)
    return (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if ctype(-1).value < 0 else (0, (1 << bits) - 1)


def integer_of(value, ctype, instance, name, t):
    """``value`` (a double of the master's buffers) as the int an integer variable of C type ``ctype``
    receives. A value that is not a whole number inside the type's range raises :class:`TransferError`
    naming the instance, the variable, the value and the range (ctypes would wrap or truncate it silently:
    an FMI 3.0 Int64 of 2**31 into an FMI 2.0 Integer became -2**31)."""
    lo, hi = _integer_range(ctype)
    whole = isinstance(value, int) or (math.isfinite(value) and value == int(value))
    if not (whole and lo <= value <= hi):
        bits = 8 * ctypes.sizeof(ctype)
        raise TransferError(f"instance {instance!r}: input {name!r} ({'' if lo else 'un'}signed {bits}-bit integer, "
                            f"{lo}..{hi}) cannot take {value!r} at t = {t!r} s")
    return int(value)


def kind(type_name):
    """What an FMI 2.0 or 3.0 variable type carries: 'real' (Real, Float64, Float32), 'integer'
    (Integer, Enumeration, Int8 .. UInt64), 'boolean', 'string', 'binary' or 'clock'."""
    return _KINDS.get(type_name, type_name)


def is_fmi3(md):
    return md.fmiVersion.startswith("3.")


@dataclass
class ClockInfo:
    """A clock's timing attributes from the modelDescription (fmpy does not read them)."""

    name: str
    value_reference: int
    causality: str
    interval_variability: str
    interval: Fraction | None  # seconds, from intervalDecimal or intervalCounter / resolution
    shift: Fraction


def _seconds(decimal, counter, resolution):
    if counter is not None and resolution is not None:
        return Fraction(int(counter), int(resolution))
    return Fraction(decimal) if decimal is not None else None


def read_clocks(fmu):
    """``{clock name: ClockInfo}`` from the FMU's modelDescription.xml."""
    with zipfile.ZipFile(fmu) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    clocks = {}
    for e in root.iter("Clock"):
        a = e.attrib
        if "name" not in a:  # a Clock type definition, not a variable
            continue
        clocks[a["name"]] = ClockInfo(
            a["name"], int(a["valueReference"]), a.get("causality", "local"), a.get("intervalVariability", ""),
            _seconds(a.get("intervalDecimal"), a.get("intervalCounter"), a.get("resolution")),
            _seconds(a.get("shiftDecimal", "0"), a.get("shiftCounter"), a.get("resolution")) or Fraction(0))
    return clocks


def _ticks(seconds, resolution):
    """``seconds`` (a Fraction) in integer master ticks, or ``None``."""
    n = seconds / Fraction(resolution).limit_denominator(10**12)
    return int(n) if n.denominator == 1 else None


def _fit(what, seconds, resolution, step, step_s, zero_ok):
    """A problem with a clock's interval or shift, or ``None`` when it is a multiple of the step."""
    ticks = _ticks(seconds, resolution)
    if ticks is None or ticks < 0 or (ticks == 0 and not zero_ok):
        return f"{what} {float(seconds)!r} s is not a positive multiple of the clock resolution {resolution!r} s"
    if step and ticks % step:
        return f"{what} {float(seconds)!r} s is not a multiple of the instance's step {step_s!r} s"
    return None


def clock_problems(system, descriptions, steps):
    """Problems of the FMI 3.0 instances' clocks, of connections of clocked variables and of variables
    the master cannot exchange (arrays, String, Binary; of FMI 2.0 FMUs too), one line each.

    A clocked output connected to a clocked input needs clocks of the same interval and shift; a clocked
    output feeding a plain input holds its value between ticks, a plain output feeding a clocked input is
    sampled at the input's ticks.
    """
    problems, clocks = [], {}
    for inst in system.instances:
        md = descriptions.get(inst.name)
        if md is None or not is_fmi3(md):
            continue
        clocks[inst.name] = read_clocks(inst.fmu) if any(v.type == "Clock" for v in md.modelVariables) else {}
        if not md.coSimulation.hasEventMode:
            continue  # eventModeUsed = false: the FMU ticks its clocks itself
        for c in clocks[inst.name].values():
            where = f"instance {inst.name!r}: clock {c.name!r}"
            if c.causality != "input":
                problems.append(f"{where}: causality {c.causality!r}; this master ticks input clocks only "
                                f"(time-based clocks are inputs, FMI 3.0 §2.4.7)")
            elif c.interval_variability not in _PERIODIC:
                problems.append(f"{where}: intervalVariability {c.interval_variability!r}; this master ticks "
                                f"periodic clocks only ({', '.join(_PERIODIC)})")
            else:
                for what, value, zero_ok in (("interval", c.interval, False), ("shift", c.shift, True)):
                    if value is not None:
                        p = _fit(what, value, system.resolution, steps.get(inst.name), inst.step, zero_ok)
                        if p:
                            problems.append(f"{where}: {p}")
    used = [(n, "connection") for c in system.connections for n in (c.source, c.target)]
    used += [(n, "input signal") for n in system.inputs] + [(n, "record") for n in system.record or ()]
    for name, what in used:
        inst, _, var = name.partition(".")
        v = descriptions[inst].modelVariables if inst in descriptions else []
        v = next((x for x in v if x.name == var), None)
        if v is not None and getattr(v, "dimensions", None):
            problems.append(f"{what} {name!r}: an array variable ({len(v.dimensions)} dimension(s)); the master "
                            f"exchanges scalar variables only")
        elif v is not None and kind(v.type) not in ("real", "integer", "boolean", "clock"):
            problems.append(f"{what} {name!r}: type {v.type}; the master exchanges numbers and Booleans only")
    for conn in system.connections:
        ends = []
        for name in (conn.source, conn.target):
            inst, _, var = name.partition(".")
            md = descriptions.get(inst)
            v = next((v for v in md.modelVariables if v.name == var), None) if md else None
            ends.append(None if v is None else (inst, v))
        if None in ends:
            continue
        (si, sv), (ti, tv) = ends
        if "clock" in (kind(sv.type), kind(tv.type)):
            problems.append(f"connection {conn}: clocks are ticked by the master, not connected")
            continue
        sc = [clocks.get(si, {}).get(c.name) for c in (sv.clocks or [])]
        tc = [clocks.get(ti, {}).get(c.name) for c in (tv.clocks or [])]
        if sc and tc and None not in sc + tc:
            timing = {(c.interval, c.shift) for c in sc + tc}
            if len(timing) > 1 or None in {c.interval for c in sc + tc}:
                names = ", ".join(f"{c.name} ({_describe(c)})" for c in sc + tc)
                problems.append(f"connection {conn}: clocks of different timing: {names}; clocked variables "
                                f"connect only through clocks of the same interval and shift")
    return problems


def _describe(c):
    if c.interval is None:
        return f"{c.interval_variability}, interval from the FMU"
    return f"interval {float(c.interval)!r} s, shift {float(c.shift)!r} s"


def _start(v):
    """A scalar variable's start value as a double (0 without one); fmpy keeps FMI 3.0 starts as text."""
    text = str(v.start).strip() if v.start is not None else ""
    return 0.0 if not text else float({"true": 1, "false": 0}.get(text, text))


class _Group:
    """Variables of one exchange (``vr_array``): per type, their positions in the master's buffer and
    typed value arrays; clocked variables apart, with their clocks."""

    def __init__(self, instance, names):
        self.names = list(names)
        self.typed = {}
        self.clocked = []  # (position, value reference)
        for pos, name in enumerate(names):
            v = instance.vars[name]
            if v.clocks and instance.event_mode:
                self.clocked.append((pos, v.valueReference))
                continue
            t = "Int64" if v.type == "Enumeration" else v.type
            self.typed.setdefault(t, ([], []))
            self.typed[t][0].append(pos)
            self.typed[t][1].append(v.valueReference)
        self.typed = {t: (pos, (c_uint * len(vrs))(*vrs), (TYPES[t] * len(vrs))())
                      for t, (pos, vrs) in self.typed.items()}


class Instance3:
    """One running FMI 3.0 Co-Simulation instance, driven by the master like an FMI 2.0 one.

    Parameters
    ----------
    inst : Instance
    md : ModelDescription
    unzipdir : str
    log : the master's log collector (``messages`` per instance and an optional ``sink``)
    logging_on : bool
    resolution : float
        The master's clock tick [s].
    start, step : int
        The run's start and the instance's step, in master ticks.
    """

    def __init__(self, inst, md, unzipdir, log, logging_on, resolution, start, step):
        self.name, self.md = inst.name, md
        self.vars = {v.name: v for v in md.modelVariables}
        self.event_mode = bool(md.coSimulation.hasEventMode)
        self.resolution, self.start, self.step = resolution, start, step
        self.fatal = self.initialized = False
        self._log = log
        self.fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=inst.name)
        self.fmu.instantiate(loggingOn=logging_on, eventModeUsed=self.event_mode, earlyReturnAllowed=False,
                             logMessage=self._message)
        self.c = self.fmu.component
        dll = self.fmu.dll
        self._fn = {}
        for t, ctype in TYPES.items():
            for op in ("Get", "Set"):
                f = getattr(dll, f"fmi3{op}{t}")
                f.argtypes = [c_void_p, POINTER(c_uint), ctypes.c_size_t, POINTER(ctype), ctypes.c_size_t]
                f.restype = c_int
                self._fn[op, t] = f
        self._do_step = dll.fmi3DoStep
        self._do_step.argtypes = [c_void_p, c_double, c_double, c_bool, POINTER(c_bool), POINTER(c_bool),
                                  POINTER(c_bool), POINTER(c_double)]
        self._do_step.restype = c_int
        self._flags = [c_bool(), c_bool(), c_bool(), c_double()]
        self._clocks = []  # [value reference, name, interval ticks or None, next tick, tunable]
        if self.event_mode:
            for c in read_clocks(inst.fmu).values():
                interval = None if c.interval is None else _ticks(c.interval, resolution)
                self._clocks.append([c.value_reference, c.name, interval, start + _ticks(c.shift, resolution),
                                     c.interval_variability == "tunable"])
        self._clocked_in = {}   # value reference -> latest value for a clocked input (set at its clock's tick)
        self._clocked_out = {v.valueReference: _start(v) for v in md.modelVariables if v.clocks}
        self._in_event = False
        self._event_due = False
        self._k = 0
        self._check = None
        self._by_vr = {v.valueReference: v for v in md.modelVariables}

    def _message(self, env, status, category, message):
        text = (message or b"").decode("utf-8", "replace")
        self._log.messages.setdefault(self.name, []).append(text)
        if self._log.sink is not None:
            from .master import STATUS
            label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
            self._log.sink.write(f"[{label}] {self.name}: {text}\n")

    # the master's stepping interface ------------------------------------------------------------------

    def vr_array(self, names):
        return _Group(self, names)

    def set_values(self, group, buf, check, t):
        for typ, (pos, vrs, values) in group.typed.items():
            for j, p in enumerate(pos):
                values[j] = (buf[p] if typ.startswith("Float") else bool(buf[p]) if typ == "Boolean" else
                             integer_of(buf[p], TYPES[typ], self.name, group.names[p], t))
            check(self, self._fn["Set", typ](self.c, vrs, len(vrs), values, len(vrs)), f"fmi3Set{typ}", t)
        for p, vr in group.clocked:
            self._clocked_in[vr] = buf[p]

    def get_values(self, group, buf, check, t):
        for typ, (pos, vrs, values) in group.typed.items():
            check(self, self._fn["Get", typ](self.c, vrs, len(vrs), values, len(vrs)), f"fmi3Get{typ}", t)
            for j, p in enumerate(pos):
                buf[p] = float(values[j])
        for p, vr in group.clocked:
            buf[p] = self._clocked_out[vr]

    def do_step(self, c, t, h, no_set_prior):
        tick = self.start + self._k * self.step
        active = [clk for clk in self._clocks if clk[3] == tick]
        if self.event_mode and (self._in_event or self._event_due or active):
            if not self._in_event:
                self._check(self, self.fmu.dll.fmi3EnterEventMode(c), "fmi3EnterEventMode", t)
            self._event(c, t, tick, active)
            self._check(self, self.fmu.dll.fmi3EnterStepMode(c), "fmi3EnterStepMode", t)
            self._in_event = self._event_due = False
        event, terminate, early, last = self._flags
        self._check(self, self._do_step(c, t, h, bool(no_set_prior), ctypes.byref(event), ctypes.byref(terminate),
                                        ctypes.byref(early), ctypes.byref(last)), "fmi3DoStep", t)
        if terminate.value:
            raise EventError(f"instance {self.name!r}: fmi3DoStep from t = {t!r} s returned terminateSimulation"
                             f" = true (the FMU ended the simulation){self._last_messages()}")
        if early.value:
            raise EventError(f"instance {self.name!r}: fmi3DoStep from t = {t!r} s returned earlyReturn = true "
                             f"(at {last.value!r} s) though it was instantiated with earlyReturnAllowed = false")
        self._event_due = self.event_mode and event.value
        self._k += 1
        return 0

    def _event(self, c, t, tick, active):
        """One Event Mode at ``tick``: clocks, clocked inputs, discrete-state updates, clocked outputs."""
        if active:
            vrs = (c_uint * len(active))(*[clk[0] for clk in active])
            on = (c_bool * len(active))(*([True] * len(active)))
            self._check(self, self.fmu.dll.fmi3SetClock(c, vrs, len(active), on), "fmi3SetClock", t)
        ticking = {clk[0] for clk in active}
        inputs = [(vr, v) for vr, v in self._clocked_in.items() if self._clock_of(vr) & ticking]
        self._set_values(c, inputs, t)
        flags = [c_bool() for _ in range(5)] + [c_double()]
        for _ in range(MAX_EVENT_ITERATIONS):
            self._check(self, self.fmu.dll.fmi3UpdateDiscreteStates(c, *map(ctypes.byref, flags)),
                        "fmi3UpdateDiscreteStates", t)
            if flags[1].value:
                raise EventError(f"instance {self.name!r}: fmi3UpdateDiscreteStates at t = {t!r} s returned "
                                 f"terminateSimulation = true (the FMU ended the simulation)"
                                 f"{self._last_messages()}")
            if not flags[0].value:
                break
        else:
            raise EventError(f"instance {self.name!r}: fmi3UpdateDiscreteStates at t = {t!r} s still asks for an "
                             f"update after {MAX_EVENT_ITERATIONS} calls (discreteStatesNeedUpdate never false)")
        outputs = [vr for vr in self._clocked_out if self._clock_of(vr) & ticking]
        for vr, value in self._get_values(c, outputs, t).items():
            self._clocked_out[vr] = value
        for clk in active:
            if clk[4]:
                self._ask_interval(c, clk, t)
            clk[3] += clk[2]

    def _clock_of(self, vr):
        return {c.valueReference for c in self._by_vr[vr].clocks}

    def _set_values(self, c, pairs, t):
        by_type = {}
        for vr, value in pairs:
            by_type.setdefault(self._by_vr[vr].type, []).append((vr, value))
        for typ, items in by_type.items():
            t3 = "Int64" if typ == "Enumeration" else typ
            vrs = (c_uint * len(items))(*[vr for vr, _ in items])
            if t3.startswith("Float"):
                converted = [float(v) for _, v in items]
            elif t3 == "Boolean":
                converted = [bool(v) for _, v in items]
            else:
                converted = [integer_of(v, TYPES[t3], self.name, self._by_vr[vr].name, t) for vr, v in items]
            values = (TYPES[t3] * len(items))(*converted)
            self._check(self, self._fn["Set", t3](c, vrs, len(items), values, len(items)), f"fmi3Set{t3}", t)

    def _get_values(self, c, vrs_in, t):
        out = {}
        by_type = {}
        for vr in vrs_in:
            by_type.setdefault(self._by_vr[vr].type, []).append(vr)
        for typ, items in by_type.items():
            t3 = "Int64" if typ == "Enumeration" else typ
            vrs = (c_uint * len(items))(*items)
            values = (TYPES[t3] * len(items))()
            self._check(self, self._fn["Get", t3](c, vrs, len(items), values, len(items)), f"fmi3Get{t3}", t)
            out.update({vr: float(values[j]) for j, vr in enumerate(items)})
        return out

    def _ask_interval(self, c, clk, t):
        """The interval of a clock from the FMU (fmi3GetIntervalDecimal, FMI 3.0 §2.2), in ticks."""
        vr = (c_uint * 1)(clk[0])
        interval, qualifier = (c_double * 1)(), (c_int * 1)()
        self._check(self, self.fmu.dll.fmi3GetIntervalDecimal(c, vr, 1, interval, qualifier), "fmi3GetIntervalDecimal",
                    t)
        if qualifier[0] == 0 and clk[2] is None:  # fmi3IntervalNotYetKnown
            raise EventError(f"instance {self.name!r}: clock {clk[1]!r}: fmi3GetIntervalDecimal says the interval "
                             f"is not yet known at t = {t!r} s")
        if qualifier[0] != 2 and clk[2] is not None:  # not fmi3IntervalChanged: the interval stays
            return
        seconds = Fraction(interval[0]).limit_denominator(10**12)
        problem = _fit("interval", seconds, self.resolution, self.step, self.step * self.resolution, False) \
            if math.isfinite(interval[0]) and interval[0] > 0 else f"interval {interval[0]!r} s is not positive"
        if problem:
            raise EventError(f"instance {self.name!r}: clock {clk[1]!r} (from fmi3GetIntervalDecimal): {problem}")
        clk[2] = _ticks(seconds, self.resolution)

    def _last_messages(self):
        messages = self._log.messages.get(self.name, [])
        return "; FMU log: " + " | ".join(messages[-5:]) if messages else ""

    # life cycle ---------------------------------------------------------------------------------------

    def enter_initialization(self, t0, t_stop, parameters, check):
        self._check = check
        for name, value in parameters.items():
            v = self.vars[name]
            if kind(v.type) == "string":
                status = self.fmu.dll.fmi3SetString(self.c, (c_uint * 1)(v.valueReference), 1,
                                                (c_char_p * 1)(value.encode()), 1)
                check(self, status, f"fmi3SetString of parameter {name!r}", t0)
            else:
                self._set_values(self.c, [(v.valueReference, value)], t0)
        check(self, self.fmu.dll.fmi3EnterInitializationMode(self.c, False, 0.0, t0, True, t_stop),
              "fmi3EnterInitializationMode", t0)
        self.initialized = True

    def exit_initialization(self, check, t0):
        for clk in self._clocks:
            if clk[2] is None:
                self._ask_interval(self.c, clk, t0)
        check(self, self.fmu.dll.fmi3ExitInitializationMode(self.c), "fmi3ExitInitializationMode", t0)
        self._in_event = self.event_mode  # with eventModeUsed the FMU is now in Event Mode (FMI 3.0 §4.2)

    def release(self):
        if self.initialized:
            self.fmu.dll.fmi3Terminate(self.c)
        self.fmu.dll.fmi3FreeInstance(self.c)
