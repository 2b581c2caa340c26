"""FMU entry script: the fractional-order impedance controller (see fracimp_fmu.control.impedance)."""

from fracimp_fmu.control.impedance import FractionalImpedance as Core
from fracimp_fmu.fmi.slave import CoreSlave


class FractionalImpedance(CoreSlave):
    """Impedance controller with fractional stiffness K_d s^-r (multirate filter), position feedback only."""

    core = Core
