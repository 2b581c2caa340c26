"""The fmpy-based multirate co-simulation master for any FMI 2.0 co-simulation FMUs (DESIGN.md §6)."""

from .master import CosimError, run_system
from .result import Result
from .signals import Signal
from .system import Connection, Instance, System, load_system, save_system
from .validate import ValidationError, validate_system

__all__ = ["Connection", "CosimError", "Instance", "Result", "Signal", "System", "ValidationError",
           "load_system", "run_system", "save_system", "validate_system"]
