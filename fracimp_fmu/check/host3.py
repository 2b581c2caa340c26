"""The FMI 3.0 Co-Simulation counterpart of :mod:`.host`: load an FMU, capture its log, drive instances.

:class:`Instance` has the interface of :class:`.host.Instance` (``call`` by the FMI 2.0 method names of
fmpy, ``set``, ``get``, ``initialize``, ``step``, ``free``, ``ended``), so that the probes of
:mod:`.dynamic` and the call sequences of :mod:`.actions` run unchanged on FMI 3.0 FMUs. With
``event_mode=True`` it is instantiated with ``eventModeUsed = true`` and ticks the FMU's periodic input
clocks itself: before a step that starts at a tick (and after ``fmi3ExitInitializationMode``) it is in
Event Mode, activates the clocks ticking then (``fmi3SetClock``), sets the clocked inputs set since their
last tick, calls ``fmi3UpdateDiscreteStates`` until settled (at most 100 times), reads the clocked
outputs and enters Step Mode; a clocked output holds its value between ticks (FMI 3.0 §2.2, §4.2).

An array variable (``<Dimension>``, FMI 3.0 §2.4.7.8) is set from and got as a tuple of its nValues
values, the product of its dimensions: a dimension's ``start``, or the value of the structural parameter
it names, which the probes never change (its ``start``), :func:`n_values`.

Imports only the standard library and fmpy (and the probes' :class:`.dynamic.ProbeError`).
"""

import ctypes
import math
from contextlib import nullcontext
from pathlib import Path

from fmpy import platform_tuple, read_model_description, sharedLibraryExtension
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave, fmi3Float64, fmi3IntervalQualifier, fmi3ValueReference

from .dynamic import ProbeError
from .host import STATUS, Messages

__all__ = ["API", "COMPARED", "ENDED", "FUNCTIONS", "INSTANTIATE", "REAL", "STANDARD", "STATUS", "Instance", "Log",
           "fmi_name", "identify", "library_path", "load", "n_values", "on_grid", "start_values"]

API = "fmi3"
INSTANTIATE = "fmi3InstantiateCoSimulation"
REAL = ("Float64", "Float32")
COMPARED = ("Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64", "Boolean",
            "Enumeration")
ENDED = "terminateSimulation = true: legal, FMI 3.0 §4.2"
STANDARD = "FMI 3.0"
_TYPES = ("Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64", "Boolean",
          "String", "Binary", "Clock")
FUNCTIONS = (
    "fmi3GetVersion", "fmi3SetDebugLogging", "fmi3InstantiateCoSimulation", "fmi3FreeInstance",
    "fmi3EnterInitializationMode", "fmi3ExitInitializationMode", "fmi3EnterEventMode", "fmi3Terminate", "fmi3Reset",
    *(f"fmi3{get}{t}" for get in ("Get", "Set") for t in _TYPES),
    "fmi3GetNumberOfVariableDependencies", "fmi3GetVariableDependencies", "fmi3GetFMUState", "fmi3SetFMUState",
    "fmi3FreeFMUState", "fmi3SerializedFMUStateSize", "fmi3SerializeFMUState", "fmi3DeserializeFMUState",
    "fmi3GetDirectionalDerivative", "fmi3GetAdjointDerivative", "fmi3EnterConfigurationMode",
    "fmi3ExitConfigurationMode", "fmi3GetIntervalDecimal", "fmi3GetIntervalFraction", "fmi3GetShiftDecimal",
    "fmi3GetShiftFraction", "fmi3SetIntervalDecimal", "fmi3SetIntervalFraction", "fmi3SetShiftDecimal",
    "fmi3SetShiftFraction", "fmi3EvaluateDiscreteStates", "fmi3UpdateDiscreteStates",
    "fmi3EnterStepMode", "fmi3GetOutputDerivatives", "fmi3DoStep",
)
"""The functions a Co-Simulation binary must export (FMI 3.0 §2.2.1: every common function and every one
of Co-Simulation, §4.2; those of Model Exchange and Scheduled Execution need not be there)."""
_METHODS = {"getFMUstate": "getFMUState", "setFMUstate": "setFMUState", "freeFMUstate": "freeFMUState",
            "serializeFMUstate": "serializeFMUState", "deSerializeFMUstate": "deserializeFMUState"}
_SETTLE = 100


def fmi_name(method):
    """The FMI 3.0 function a method name of :class:`Instance` calls."""
    m = _METHODS.get(method, method)
    return "fmi3" + m[0].upper() + m[1:]


class Log(Messages):
    """Log messages of all instances (the FMI 3.0 callback names no instance)."""

    def callback(self, env, status, category, message):
        self.record(b"", status, category, message)


def library_path(md, unzipdir):
    return Path(unzipdir) / "binaries" / platform_tuple / f"{md.coSimulation.modelIdentifier}{sharedLibraryExtension}"


def identify(lib):
    """What a loaded binary (:class:`ctypes.CDLL`) says it is: ``(problem or None, description)``."""
    lib.fmi3GetVersion.restype = ctypes.c_char_p
    version = lib.fmi3GetVersion().decode()
    if not version.startswith("3."):
        return f"fmi3GetVersion() = {version!r} (expected '3.x')", None
    return None, f"version {version}"


def load(fmu, unzipdir):
    """Model description and extraction folder (already unpacked by the parent)."""
    return read_model_description(str(Path(unzipdir) / "modelDescription.xml")), unzipdir


def _access(v):
    return "Int64" if v.type == "Enumeration" else v.type


def n_values(v):
    """nValues of the variable ``v`` (an fmpy ModelVariable): 1 for a scalar, else the product of its
    dimensions (FMI 3.0 §2.4.7.8); raises :class:`.dynamic.ProbeError` when a size is not declared."""
    n = 1
    for i, d in enumerate(v.dimensions or []):
        size = d.start if d.start is not None else getattr(d.variable, "start", None)
        if size is None or not str(size).strip().isdigit():
            raise ProbeError(f"array variable {v.name}: dimension {i + 1} has no start and its structural parameter "
                             f"{getattr(d.variable, 'name', d.valueReference)!r} no start value: its size is unknown "
                             f"(FMI 3.0 §2.4.7.8)")
        n *= int(size)
    return n


def start_values(v):
    """The start values of the array variable ``v``, a tuple of nValues floats (FMI 3.0 §2.4.7.8: one start
    value for every element, or nValues of them; 0.0 without a start)."""
    n = n_values(v)
    given = [float(x) for x in str(v.start).split()] if v.start is not None else [0.0]
    if len(given) not in (1, n):
        raise ProbeError(f"array variable {v.name}: {len(given)} start values for {n} elements (FMI 3.0 §2.4.7.8)")
    return tuple(given * n if len(given) == 1 else given)


class Instance:
    """One FMI 3.0 Co-Simulation instance driven call by call; every call returns its fmi3Status.

    ``clocks``: ``[(value reference, interval [s], shift [s])]`` of the periodic input clocks (ticked only
    with ``event_mode``; an interval ``None`` is asked with ``fmi3GetIntervalDecimal`` after
    ``fmi3EnterInitializationMode``).
    """

    def __init__(self, md, unzipdir, name, log, instantiate=True, watch=None, event_mode=False, clocks=()):
        self.md, self.name, self.log, self.watch = md, name, log, watch
        self.vars = {v.name: v for v in md.modelVariables}
        self.fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.event_mode = event_mode
        self.clocks = [list(c) for c in clocks] if event_mode else []
        self.clocked = {c[0]: [] for c in self.clocks}  # clock vr -> clocked variable names
        for v in md.modelVariables:
            for vr in (v.clocks or []) if event_mode else []:
                vr = getattr(vr, "valueReference", vr)
                if vr in self.clocked:
                    self.clocked[vr].append(v.name)
        self.pending, self.held = {}, {}
        self.fatal = self.freed = False
        self.ended = None
        self.t0 = 0.0
        self.in_event = self.need_event = False
        if instantiate:
            self.instantiate()

    def instantiate(self):
        """fmi3InstantiateCoSimulation with the log's callback (raises when it returns NULL)."""
        self.fmu.instantiate(loggingOn=True, eventModeUsed=self.event_mode, logMessage=self.log.callback)

    def call(self, method, *a, **kw):
        """Run the FMI 3.0 counterpart of ``fmu.<method>`` (an FMI 2.0 name of fmpy); ``(status, value)``."""
        if self.fatal:
            raise RuntimeError(f"{self.name}: never call an instance again after fmi3Fatal")
        if method == "enterInitializationMode":
            kw = {"startTime": self.t0}
        elif method == "reset":
            self.ended, self.in_event, self.pending, self.held = None, False, {}, {}
        elif method == "setFMUstate" and self.in_event:
            # a state is taken between steps, in Step Mode: the Event Mode after initialization first
            status = self._tick(self.t0)
            if status > 1:
                return status, None
        try:
            with self.watch(fmi_name(method), (*a, *kw.values())) if self.watch else nullcontext():
                return 0, getattr(self.fmu, _METHODS.get(method, method))(*a, **kw)
        except FMICallException as e:
            self.fatal = self.fatal or e.status == 4
            return e.status, None

    def vr(self, name):
        return self.vars[name].valueReference

    def _is_clocked(self, name):
        return any(name in names for names in self.clocked.values())

    def _set(self, name, value):
        """fmi3Set<Type> of one variable (a tuple for an array); its status."""
        v = self.vars[name]
        return self.call("set" + _access(v), [v.valueReference], list(value) if v.dimensions else [value])[0]

    def _get(self, name):
        """fmi3Get<Type> of one variable: ``(status, value)``, a tuple for an array."""
        v = self.vars[name]
        status, value = self.call("get" + _access(v), [v.valueReference], n_values(v))
        return status, (None if value is None else tuple(value) if v.dimensions else value[0])

    def set(self, **values):
        worst = 0
        for name, value in values.items():
            if self._is_clocked(name) and self.vars[name].causality == "input":
                self.pending[name] = value  # set at its clock's next tick, in Event Mode
                continue
            worst = max(worst, self._set(name, value))
        return worst

    def _held(self, name):
        v = self.vars[name]
        return self.held.get(name, (0,) * n_values(v) if v.dimensions else 0)

    def get(self, *names):
        out = []
        for name in names:
            if name in self.held or (self._is_clocked(name) and self.vars[name].causality == "output"):
                out.append(self._held(name))
                continue
            status, value = self._get(name)
            if status:
                raise RuntimeError(f"fmi3Get{_access(self.vars[name])}({name}) returned {STATUS[status]}")
            out.append(value)
        return out

    def initialize(self, start_time=0.0, **params):
        """Enter Initialization Mode, parameters, exit (with Event Mode: the first Event Mode follows in
        :meth:`step`); the statuses."""
        self.t0 = start_time
        statuses = {"enter": self.call("enterInitializationMode")[0]}
        statuses["set"] = self.set(**params) if params else 0
        for c in self.clocks:
            if c[1] is None and not statuses["enter"]:
                c[1] = self._interval(c[0])
        statuses["exit"] = self.call("exitInitializationMode")[0]
        self.in_event = self.event_mode and not statuses["exit"]
        return statuses

    def _interval(self, vr):
        intervals, qualifiers = (fmi3Float64 * 1)(), (fmi3IntervalQualifier * 1)()
        with self.watch("fmi3GetIntervalDecimal", (vr,)) if self.watch else nullcontext():
            self.fmu.fmi3GetIntervalDecimal(self.fmu.component, (fmi3ValueReference * 1)(vr), 1, intervals,
                                            qualifiers)
        return intervals[0]

    def _tick(self, t):
        """The Event Mode at ``t`` when a clock ticks then; the worst status."""
        ticking = [c[0] for c in self.clocks if c[1] and on_grid(t - self.t0 - c[2], c[1])]
        if not ticking and not self.need_event:
            return 0 if not self.in_event else self._leave()
        status = 0 if self.in_event else self.call("enterEventMode")[0]
        if status > 1:
            return status
        status = max(status, self.call("setClock", ticking, [True] * len(ticking))[0])
        for vr in ticking:
            for name in self.clocked[vr]:
                if name in self.pending:
                    status = max(status, self._set(name, self.pending.pop(name)))
        for _ in range(_SETTLE):
            s, flags = self.call("updateDiscreteStates")
            status = max(status, s)
            if s > 1 or not flags[0]:
                break
        else:
            self.log.messages.append({"instance": self.name, "status": "Error", "category": "check",
                                      "message": f"discreteStatesNeedUpdate still true after {_SETTLE} calls"})
            return 3
        if status > 1:
            return status
        for vr in ticking:
            for name in self.clocked[vr]:
                if self.vars[name].causality == "output":
                    s, value = self._get(name)
                    status = max(status, s)
                    self.held[name] = value if value is not None else self._held(name)
        return max(status, self._leave())

    def event(self, clocks):
        """Enter Event Mode (unless in it) and activate ``clocks`` (value references) only; the worst status.
        The next :meth:`step` ticks the clocks due then in this Event Mode."""
        status = 0 if self.in_event else self.call("enterEventMode")[0]
        if status <= 1:
            self.in_event = True
            if clocks:
                status = max(status, self.call("setClock", list(clocks), [True] * len(clocks))[0])
        return status

    def _leave(self):
        self.in_event = self.need_event = False
        return self.call("enterStepMode")[0]

    def step(self, t, h):
        """fmi3DoStep (after the Event Mode of a tick at ``t``); ``ended`` is set when the FMU ends."""
        status = self._tick(t) if self.event_mode else 0
        if status > 1:
            return status
        status, flags = self.call("doStep", currentCommunicationPoint=t, communicationStepSize=h)
        if status <= 1 and flags is not None:
            self.need_event = self.event_mode and bool(flags[0])
            if flags[1]:
                self.ended = t
                return 2
        return status

    def until_tick(self, t, h):
        """The step from ``t`` the importer may take instead of ``h``: with Event Mode, up to the next tick
        of a clock at most (a step never passes one)."""
        for _, interval, shift in self.clocks:
            if interval:
                j = (t - self.t0 - shift) / interval
                h = min(h, self.t0 + shift + (round(j) + 1 if on_grid(t - self.t0 - shift, interval)
                                              else math.ceil(j)) * interval - t)
        return h

    def free(self):
        if not self.fatal and not self.freed:
            self.freed = True
            self.fmu.freeInstance()


def on_grid(dt, interval):
    """True when a periodic clock of ``interval`` [s] ticks ``dt`` after its first tick."""
    j = round(dt / interval)
    return j >= 0 and abs(dt - j * interval) <= 1e-6 * interval
