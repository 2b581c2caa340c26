"""The 1-DOF motor-driven mass both controllers act on: ``M v' = F_m + F_h - B v``, ``x' = v``.

Integrated exactly for inputs held over each step (zero-order-hold discretisation), for any step size.
"""

import numpy as np

from .core import DAMPING_MAX, FORCE_MAX, MASS_MAX, V_MAX, X_MAX, Param, Port, check_parameters, restored_state
from .program import Program, python_function

__all__ = ["MAX_STEP", "MotorPlant", "zoh_step"]

MAX_STEP = 1e4  # s: the longest fmi2DoStep of the plant (0 < h <= MAX_STEP)


def zoh_step(M, B, h, x, v, F):
    """Exact state after ``h`` seconds with the total force ``F`` held constant; returns ``(x, v)``."""
    return tuple(MotorPlant(M, B, x, v).step(h, F, 0.0))


class MotorPlant:
    """Motor-driven mass with viscous friction.

    Parameters
    ----------
    M : float
        Mass [kg], ``> 0``.
    B : float
        Viscous friction [N s/m], ``>= 0``.
    x0, v0 : float
        Initial position [m] and velocity [m/s].

    Notes
    -----
    The outputs ``x`` and ``v`` are states, so they do not depend directly on the inputs (no direct
    feedthrough). ``step(h, F_m, F_h)`` advances ``h`` seconds with both forces [N] held and returns
    ``[x, v]`` (a new list); it runs :meth:`program`, the one description of the arithmetic (the
    standalone FMU's C is written from it too).
    """

    INPUTS = (Port("F_m", "N", "motor force", 0.0, -FORCE_MAX, FORCE_MAX),
              Port("F_h", "N", "human (external) force", 0.0, -FORCE_MAX, FORCE_MAX))
    OUTPUTS = (Port("x", "m", "position"), Port("v", "m/s", "velocity"))
    PARAMETERS = (
        Param("M", 0.5, "kg", "mass", 0.0, MASS_MAX, min_open=True),
        Param("B", 1.0, "N.s/m", "viscous friction", 0.0, DAMPING_MAX),
        Param("x0", 0.0, "m", "initial position", -X_MAX, X_MAX),
        Param("v0", 0.0, "m/s", "initial velocity", -V_MAX, V_MAX),
    )
    max_step = MAX_STEP
    inputs = tuple(p.name for p in INPUTS)
    outputs = tuple(p.name for p in OUTPUTS)

    def __init__(self, M=0.5, B=1.0, x0=0.0, v0=0.0):
        p = check_parameters(self.PARAMETERS, M=M, B=B, x0=x0, v0=v0)
        self.M, self.B, self.x0, self.v0 = p["M"], p["B"], p["x0"], p["v0"]
        # step size -> (tau (1 - exp(-h/tau)), 1 - exp(-h/tau)): a master's steps take a few values (its
        # times are integer ticks / 1e9, so the same step differs by an ulp from one point to the next)
        self._program_cache = {}
        self.step = python_function(self.program()).__get__(self)
        self._reset = python_function(self.reset_program()).__get__(self)
        self.reset()

    def reset(self):
        self.state = {"xv": [0.0, 0.0]}  # Python floats: see core.py
        self._reset()

    @property
    def x(self):
        return self.state["xv"][0]

    @property
    def v(self):
        return self.state["xv"][1]

    def output_values(self):
        """``[x, v]`` (a new list), in the order of ``outputs``."""
        return self.state["xv"][:]

    def program(self):
        """The exact step as a :class:`~fracimp_fmu.control.program.Program` ``step(h, F_m, F_h)``."""
        exact = [
            ("cached", "h", ("tau_g", "g"), [
                ("=", "g", "-fracimp_expm1(-h * B / M)"),  # 1 - exp(-h/tau), accurate for small h/tau
                ("=", "tau_g", "M / B * g")]),
            ("=", "v_inf", "F / B"),
            ("=", "x1", "x + v_inf * h + (v - v_inf) * tau_g"),
            ("=", "v1", "v + (v_inf - v) * g"),
        ]
        body = [
            ("=", "x", "xv[0]"), ("=", "v", "xv[1]"), ("=", "F", "F_m + F_h"),
            ("if", "B == 0.0", [("=", "x1", "x + v * h + 0.5 * F * h * h / M"), ("=", "v1", "v + F * h / M")],
             exact),
            ("=", "xv[0]", "x1"), ("=", "xv[1]", "v1"),
        ]
        return Program("step", ("h", "F_m", "F_h"), {"xv": ("xv", 2, "float")}, body, ["x1", "v1"],
                       {"M": self.M, "B": self.B})

    def reset_program(self):
        """The initial state (and outputs) as a :class:`~fracimp_fmu.control.program.Program` ``reset()``."""
        return Program("reset", (), {"xv": ("xv", 2, "float")}, [("=", "xv[0]", "x0"), ("=", "xv[1]", "v0")],
                       ["xv[0]", "xv[1]"], {"x0": self.x0, "v0": self.v0})

    def get_state(self):
        return {key: np.array(value, dtype=float) for key, value in self.state.items()}

    def set_state(self, state):
        """Restore a state from :meth:`get_state` (keys, shapes and dtypes must match)."""
        self.state = restored_state(self.get_state(), state)
