"""FMU entry script: the 1-DOF motor-driven mass (see fracimp_fmu.control.plant)."""

from fracimp_fmu.control.plant import MotorPlant as Core
from fracimp_fmu.fmi.slave import CoreSlave


class MotorPlant(CoreSlave):
    """1-DOF motor-driven mass M v' = F_m + F_h - B v, x' = v, integrated exactly for held forces."""

    core = Core
    step_size = 1e-4
    initial_dependencies = {"x": ("x0",), "v": ("v0",)}
