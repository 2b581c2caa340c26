"""pythonfmu3 slave base: a core of ``control/`` as an FMI 3.0 co-simulation FMU (pythonfmu3 0.3.4).

The FMI 3.0 layer over :class:`~.adapter.CoreAdapter`, whose logic the FMI 2.0 FMUs use
(:class:`~.slave.CoreSlave`): the same variables as typed FMI 3.0 variables (``Real`` -> ``Float64``,
``Integer`` -> ``Int32``) plus the independent variable ``time`` after them, the same stepping, call order,
FMU state and errors, messages naming the FMI 3.0 calls (:func:`fmi3_text`). pythonfmu3 finds the slave
class by a regular expression on the entry script (``class X(... Fmi3Slave ...):``), so an FMI 3.0 entry
class lists ``Fmi3Slave`` itself: ``class Model(CoreSlave3, Fmi3Slave)`` (the build writes it,
:mod:`.build3`).

pythonfmu3 0.3.4 (read in its ``fmi_functions.cpp`` / ``PySlaveInstance.cpp``) behaves as pythonfmu 0.7.0
here: a Python exception is ``fmi3Fatal`` with the instance's Python objects released, hooks other than
``do_step`` cannot return an error, a false ``do_step`` is ``fmi3Discard``. It passes no start time (its
``fmi3EnterInitializationMode`` drops the arguments): the FMU's loader (``loader3.c``) calls
:meth:`CoreSlave3.setup_experiment` with it first.
"""

import re

from .adapter import INSTANTIATED, CoreAdapter, filters_json

try:  # inside an FMU: the runtime part of pythonfmu3 bundled under this package's unique name
    from .._pythonfmu3.enums import Fmi3Causality, Fmi3Initial, Fmi3Status, Fmi3Variability
    from .._pythonfmu3.fmi3slave import Fmi3Slave
    from .._pythonfmu3.variables import Boolean, Float64, Int32, String
except ImportError:  # in the library (and while pythonfmu3 builds the FMU)
    from pythonfmu3.enums import Fmi3Causality, Fmi3Initial, Fmi3Status, Fmi3Variability
    from pythonfmu3.fmi3slave import Fmi3Slave
    from pythonfmu3.variables import Boolean, Float64, Int32, String

__all__ = ["CoreSlave3", "Fmi3Slave", "TYPES3", "filters_json", "fmi3_text"]

# FMI 3.0 type of each FMI 2.0 variable type of :mod:`.variables`
TYPES3 = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
_CALLS3 = {"fmi2GetFMUstate": "fmi3GetFMUState", "fmi2SetFMUstate": "fmi3SetFMUState",
           "fmi2DeSerializeFMUstate": "fmi3DeserializeFMUState", "fmi2SetupExperiment": "fmi3EnterInitializationMode"}
_NAMES = re.compile(r"fmi2(?:(?:Get|Set)(?:Real|Integer)\b|GetFMUstate|SetFMUstate|DeSerializeFMUstate|SetupExperiment)|"
                    r"\bfmi2(?=[A-Z])|\btype (?:Real|Integer)\b")


def _name3(match):
    text = match.group(0)
    if text in _CALLS3:
        return _CALLS3[text]
    if text.startswith("type "):
        return "type " + TYPES3[text[5:]]
    if text == "fmi2":
        return "fmi3"
    return "fmi3" + text[4:7] + TYPES3[text[7:]]


def fmi3_text(message):
    """A message of :class:`~.adapter.CoreAdapter` as the FMI 3.0 FMU says it: its FMI 2.0 call and type names
    in FMI 3.0 (``fmi2SetReal`` -> ``fmi3SetFloat64``, ``fmi2SetupExperiment`` -> the start time of
    ``fmi3EnterInitializationMode``), no NUL, valid UTF-8 (the FMI 3.0 logger is no printf format: ``%``
    stays)."""
    text = _NAMES.sub(_name3, str(message)).replace("\x00", "\\x00")
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


class CoreSlave3(CoreAdapter, Fmi3Slave):
    """FMI 3.0 co-simulation slave around a core class (the attributes: :class:`~.adapter.CoreAdapter`)."""

    _STATUS = Fmi3Status
    _CLASSES = {"Real": Float64, "Integer": Int32, "Boolean": Boolean, "String": String}
    _ENUMS = (Fmi3Causality, Fmi3Variability, Fmi3Initial)
    _text = staticmethod(fmi3_text)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        time = Float64("time", causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous,
                       description="simulation time [s]", getter=self._time)
        self.register_variable(time)
        self._time_vr = time.value_reference

    def _time(self):
        return self._t0 if self._t_next is None else self._t_next

    def setup_experiment(self, start_time):
        """The start time of ``fmi3EnterInitializationMode`` (the loader's call, before pythonfmu3's); out of
        order it is left to :meth:`enter_initialization_mode`, which refuses the call."""
        if self._phase == INSTANTIATED:
            super().setup_experiment(start_time)

    def get_float64(self, vrs):
        if self._time_vr not in vrs:
            return self.get_real(vrs)
        return [self._time() if vr == self._time_vr else self.get_real([vr])[0] for vr in vrs]

    def set_float64(self, vrs, values):
        if self._time_vr in vrs:  # an argument error: nothing applied, the instance stays usable
            self._log_error(f"fmi3SetFloat64: value reference {self._time_vr} is the independent variable time, "
                            f"which cannot be set; none of the {len(vrs)} values of this call was applied")
            return
        self.set_real(vrs, values)

    def get_int32(self, vrs):
        return self.get_integer(vrs)

    def set_int32(self, vrs, values):
        self.set_integer(vrs, values)

    @classmethod
    def _fmu_state_from_bytes(cls, data):
        state = super()._fmu_state_from_bytes(data)
        if "invalid" in state:
            state["invalid"] = fmi3_text(state["invalid"])
        return state
