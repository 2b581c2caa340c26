"""Discrete-time controller and plant cores (pure numpy, no FMI): the truth the FMUs wrap (paper §III–IV)."""

from .core import MultirateCore, Param, Port, TickFilter
from .loop import LoopResult, simulate_loop
from .plant import MotorPlant, zoh_step
from .ticks import tick_index, ticks_in

__all__ = ["LoopResult", "MotorPlant", "MultirateCore", "Param", "Port", "TickFilter", "simulate_loop", "tick_index",
           "ticks_in", "zoh_step"]
