"""FMU entry script: the DOB-based force-sensor-less power assist (see fracimp_fmu.control.dob)."""

from fracimp_fmu.control.dob import DobPowerAssist as Core
from fracimp_fmu.fmi.slave import CoreSlave


class DobPowerAssist(CoreSlave):
    """Force-sensor-less power assist: disturbance observer, model impedance P_M and velocity loop A."""

    core = Core
