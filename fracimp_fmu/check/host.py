"""A minimal FMI 2.0 co-simulation host on fmpy: load an FMU, capture its log, drive instances call by call.

Used by the child processes of ``fracimp check`` (:mod:`.dynamic`) and of our own FMU tests
(``tests/fmu_cases``). A process that loads a pythonfmu 0.7.0 FMU can abort at exit after correct output
(DESIGN.md §7), so a child prints its result as one JSON line tagged :data:`RESULT_TAG` with
``"complete": true`` (:func:`emit`) and the parent judges that line, not the exit code. :func:`load` also
registers a pythonfmu library's ``finalizePythonInterpreter`` in an ``atexit`` hook (after loading it),
which avoids the abort.

The logger callback goes through fmpy's native proxy, so messages are formatted printf-style as a C host
would do it: a raw ``%`` in a message would show up garbled (or crash) here.

Imports only the standard library and fmpy, never the rest of ``fracimp_fmu``: the tests load this file
by path into a child that cannot import the package (``tests/fmu_cases/case_numpy_only.py``).
"""

import atexit
import ctypes
import json
import sys
from pathlib import Path

from fmpy import extract, platform, read_model_description, sharedLibraryExtension
from fmpy.fmi1 import FMICallException, calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

__all__ = ["API", "COMPARED", "ENDED", "FUNCTIONS", "INSTANTIATE", "REAL", "RESULT_TAG", "STANDARD", "STATUS",
           "Instance", "Log", "Messages", "args", "emit", "fmi_name", "identify", "library_path", "load"]

RESULT_TAG = "FRACIMP-RESULT "
STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
API = "fmi2"
INSTANTIATE = "fmi2Instantiate"
REAL = ("Real",)
COMPARED = ("Real",)
ENDED = "fmi2Discard, fmi2Terminated = true: legal, FMI 2.0.4 §4.2.3"
STANDARD = "FMI 2.0"
"""For the probes of :mod:`.dynamic` (as :mod:`.host3` for FMI 3.0): the functions' prefix, the
instantiation, the real types (inputs the probes drive), the output types the feedthrough probe compares,
how an FMU ends itself legally, the standard's name."""
FUNCTIONS = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
    "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
    "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
    "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
    "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus",
)
"""The functions a co-simulation binary must export (FMI 2.0.4 §2.1.1, §4.2)."""


def fmi_name(method):
    """The FMI 2.0 function of an fmpy method name (``doStep`` -> ``fmi2DoStep``)."""
    return "fmi2" + method[0].upper() + method[1:]


def identify(lib):
    """What a loaded binary (:class:`ctypes.CDLL`) says it is: ``(problem or None, description)``."""
    lib.fmi2GetVersion.restype = ctypes.c_char_p
    lib.fmi2GetTypesPlatform.restype = ctypes.c_char_p
    version, types = lib.fmi2GetVersion().decode(), lib.fmi2GetTypesPlatform().decode()
    if version != "2.0" or types != "default":
        return (f"fmi2GetVersion() = {version!r}, fmi2GetTypesPlatform() = {types!r} (expected '2.0', 'default')",
                None)
    return None, f"version {version}, types platform {types}"


_libraries = []


def args():
    """The JSON argument of a child script (``sys.argv[1]``)."""
    return json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}


def emit(result, tag=RESULT_TAG):
    """Print the result line (exactly representable floats, NaN allowed) and flush."""
    print(tag + json.dumps({**result, "complete": True}), flush=True)


class Messages:
    """Log messages as dicts (``instance``, ``status``, ``category``, ``message``), taken in turns."""

    def __init__(self):
        self.messages = []

    def record(self, instance, status, category, message):
        self.messages.append({"instance": (instance or b"").decode("utf-8", "replace"),
                              "status": STATUS[status] if 0 <= status < len(STATUS) else str(status),
                              "category": (category or b"").decode("utf-8", "replace"),
                              "message": (message or b"").decode("utf-8", "replace")})

    def take(self):
        out, self.messages = self.messages, []
        return out


class Log(Messages):
    """Log messages of all instances, formatted printf-style by fmpy's native proxy."""

    def __init__(self):
        super().__init__()
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(self.callbacks))

    def _log(self, env, instance, status, category, message):
        self.record(instance, status, category, message)


def library_path(md, unzipdir):
    """Path of the FMU's co-simulation binary for this platform."""
    return Path(unzipdir) / "binaries" / platform / f"{md.coSimulation.modelIdentifier}{sharedLibraryExtension}"


def load(fmu, unzipdir=None):
    """Model description and extraction folder of an FMU; registers the exit-time finalisation of a
    pythonfmu binary (a library without ``finalizePythonInterpreter`` is left alone)."""
    md = read_model_description(fmu)
    unzipdir = extract(fmu, unzipdir=unzipdir) if unzipdir is None or not Path(unzipdir).exists() else unzipdir
    handle = ctypes.CDLL(str(library_path(md, unzipdir)))  # keeps the library mapped past fmpy's dlclose
    _libraries.append(handle)
    finalize = getattr(handle, "finalizePythonInterpreter", None)
    if finalize is not None:
        atexit.register(finalize)
    return md, unzipdir


_ACCESS = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean",
           "String": "String"}


class Instance:
    """One FMU instance driven call by call; every call returns its fmi2Status (no exceptions).

    ``instantiate=False`` leaves the instantiation to the caller (``fmu.instantiate``), for a host that
    must see a failing ``fmi2Instantiate``. ``watch``, when given, is a context manager factory called as
    ``watch(method, args)`` around every call (the check's detector of hung calls).
    """

    def __init__(self, md, unzipdir, name, log, logging_on=True, instantiate=True, watch=None):
        self.md, self.name, self.log, self.watch = md, name, log, watch
        self.vars = {v.name: v for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fatal = False
        self.freed = False
        self.ended = None  # the start of the step in which the FMU ended itself (fmi2Discard, fmi2Terminated)
        if instantiate:
            self.instantiate(logging_on)

    def instantiate(self, logging_on=True):
        """fmi2Instantiate with the log's callbacks (raises when it returns NULL)."""
        self.fmu.instantiate(callbacks=self.log.callbacks, loggingOn=logging_on)

    def call(self, method, *a, **kw):
        """Run ``fmu.<method>``; returns ``(status, value)``. Refuses to call after fmi2Fatal."""
        if self.fatal:
            raise RuntimeError(f"{self.name}: never call an instance again after fmi2Fatal")
        try:
            if self.watch is None:
                return 0, getattr(self.fmu, method)(*a, **kw)
            with self.watch(method, (*a, *kw.values())):
                return 0, getattr(self.fmu, method)(*a, **kw)
        except FMICallException as e:
            self.fatal = self.fatal or e.status == 4
            return e.status, None

    def vr(self, name):
        return self.vars[name].valueReference

    def set(self, **values):
        """Set variables by name (type from the model description); returns the worst status.
        Enumerations are set with fmi2SetInteger (FMI 2.0.4 §2.1.7)."""
        worst = 0
        for name, value in values.items():
            method = "set" + _ACCESS[self.vars[name].type]
            status, _ = self.call(method, [self.vr(name)], [value])
            worst = max(worst, status)
        return worst

    def get(self, *names):
        """Values by name (Reals as floats); raises if a get fails."""
        out = []
        for name in names:
            kind = self.vars[name].type
            method = "get" + _ACCESS[kind]
            status, value = self.call(method, [self.vr(name)])
            if status:
                raise RuntimeError(f"{method}({name}) returned {STATUS[status]}")
            out.append(value[0].decode() if kind == "String" else value[0])
        return out

    def initialize(self, start_time=0.0, **params):
        """setupExperiment, enterInitializationMode, parameters, exitInitializationMode: the statuses."""
        statuses = {"setup": self.call("setupExperiment", startTime=start_time)[0],
                    "enter": self.call("enterInitializationMode")[0]}
        statuses["set"] = self.set(**params) if params else 0
        statuses["exit"] = self.call("exitInitializationMode")[0]
        return statuses

    def step(self, t, h):
        """fmi2DoStep; a step that returns fmi2Discard while ``fmi2GetBooleanStatus(fmi2Terminated)`` is
        true is the FMU ending itself, legally (FMI 2.0.4 §4.2.3): :attr:`ended` is then set to ``t``."""
        status = self.call("doStep", currentCommunicationPoint=t, communicationStepSize=h)[0]
        if status == 2:
            terminated_status, terminated = self.call("getBooleanStatus", 3)  # fmi2Terminated
            if terminated_status == 0 and terminated:
                self.ended = t
        return status

    def until_tick(self, t, h):
        """The step from ``t`` the importer may take instead of ``h``: ``h`` (FMI 2.0 has no clocks)."""
        return h

    def free(self):
        """Free the instance (never one that returned fmi2Fatal: pythonfmu released it already)."""
        if not self.fatal and not self.freed:
            self.freed = True
            self.fmu.freeInstance()
