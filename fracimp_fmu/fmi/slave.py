"""pythonfmu slave base: a core of ``control/`` as an FMI 2.0 co-simulation FMU (pythonfmu 0.7.0).

An entry script in ``fmus/`` subclasses :class:`CoreSlave` and names its core. The logic (variables,
multirate stepping, call order, FMU state, errors) is :class:`~.adapter.CoreAdapter`'s, shared with the FMI
3.0 build (:mod:`.slave3`); this module adds pythonfmu's ``Fmi2Slave`` and its variable classes.
"""

from .adapter import _CONTINUITY_TOL, CoreAdapter, filters_json, printf_safe, tick_filters  # noqa: F401 (_CONTINUITY_TOL: the standalone build)

try:  # inside an FMU: the runtime part of pythonfmu bundled under this package's unique name
    from .._pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
    from .._pythonfmu.fmi2slave import Fmi2Slave
    from .._pythonfmu.variables import Boolean, Integer, Real, String
except ImportError:  # in the library (and while pythonfmu builds the FMU)
    from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
    from pythonfmu.fmi2slave import Fmi2Slave
    from pythonfmu.variables import Boolean, Integer, Real, String

__all__ = ["CoreSlave", "filters_json", "printf_safe", "tick_filters"]


class CoreSlave(CoreAdapter, Fmi2Slave):
    """FMI 2.0 co-simulation slave around a core class (the attributes: :class:`~.adapter.CoreAdapter`)."""

    _STATUS = Fmi2Status
    _CLASSES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
    _ENUMS = (Fmi2Causality, Fmi2Variability, Fmi2Initial)
    _text = staticmethod(printf_safe)
