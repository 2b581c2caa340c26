"""Base of the controller cores: fast ticks, held outputs and an explicit, copyable state.

A core is pure numpy. Its whole state (filter memories, tick counter, held inputs and outputs) lives in
one ``dict`` of numpy arrays so that an FMU can save, restore and serialise it bit-exactly.
"""

from dataclasses import dataclass
from operator import mul

import numpy as np

from ..checks import finite, integer_at_least, positive
from .ticks import ticks_in

__all__ = ["MultirateCore", "Param", "Port", "TickFilter"]


@dataclass(frozen=True)
class Param:
    """A core parameter as the FMU layer exposes it: name, default, SI unit, description.

    ``type`` is ``float`` or ``int``; ``allowed`` is a short human-readable range (``"(0, inf)"``).
    """

    name: str
    default: float
    unit: str
    description: str
    allowed: str = ""
    type: type = float


@dataclass(frozen=True)
class Port:
    """An input or output of a core: name, SI unit, description, start value."""

    name: str
    unit: str
    description: str
    start: float = 0.0


class TickFilter:
    """Per-tick realisation of a :class:`~fracimp_fmu.fractional.MultirateFilter`.

    Its memories live in a state dict owned by the core (keys ``<name>.u``, ``<name>.y``), so the core's
    state round trip covers them. Output at tick ``k`` equals ``MultirateFilter.simulate`` sample ``k``.
    """

    def __init__(self, name, filt):
        self.name = name
        self.num = np.array(filt.num, dtype=float)
        self.den_tail = np.array(filt.den[1:], dtype=float)
        self.scale = float(filt.scale)
        self.filter = filt
        # The tick runs on Python floats: numpy calls on arrays this small cost microseconds each
        # (more with a multithreaded BLAS on a busy machine), float arithmetic tens of nanoseconds.
        self._keys = (name + ".u", name + ".y")
        self._num, self._den_tail = self.num.tolist(), self.den_tail.tolist()

    def init_state(self, state):
        state[self._keys[0]] = np.zeros(self.num.size)  # slow input history, newest first
        state[self._keys[1]] = np.zeros(self.den_tail.size)  # raw fast output history, newest first

    def tick(self, state, sample, u=0.0):
        """Advance one fast tick; on a slow tick, ``u`` is the new input sample. Returns the output."""
        uh, yh = state[self._keys[0]], state[self._keys[1]]
        if sample:
            uh[1:] = uh[:-1]
            uh[0] = u
        y = sum(map(mul, self._num, uh.tolist())) - sum(map(mul, self._den_tail, yh.tolist()))
        if yh.size:
            yh[1:] = yh[:-1]
            yh[0] = y
        return self.scale * y


class MultirateCore:
    """Common tick machinery of the controller cores.

    Subclasses set ``INPUTS``, ``OUTPUTS`` (:class:`Port`) and ``PARAMETERS`` (:class:`Param`, the keyword
    arguments of ``__init__``, named as the FMU variables), build their blocks in ``__init__`` before calling
    ``super().__init__``, fill their memories in :meth:`_init_state` and compute one fast tick in
    :meth:`_tick`.

    Parameters
    ----------
    T_in : float
        Input sampling period [s].
    rate_ratio : int
        Output ticks per input sample (``>= 1``); the fast period is ``T_in / rate_ratio``.
    t0 : float
        Start time [s]: tick ``k`` lies at ``t0 + k T_in / rate_ratio``.
    """

    INPUTS: tuple = ()
    OUTPUTS: tuple = ()
    PARAMETERS: tuple = (
        Param("T_in", 1e-3, "s", "input sampling period", "(0, inf)"),
        Param("rate_ratio", 2, "1", "output ticks per input sample", ">= 1", int),
    )

    @property
    def inputs(self):
        return tuple(p.name for p in self.INPUTS)

    @property
    def outputs(self):
        return tuple(p.name for p in self.OUTPUTS)

    def __init__(self, T_in=1e-3, rate_ratio=2, t0=0.0):
        self.T_in = positive("T_in", T_in, "s")
        self.rate_ratio = integer_at_least("rate_ratio", rate_ratio, 1)
        self.t0 = finite("t0", t0)
        self.fast_period = self.T_in / self.rate_ratio
        self.reset()

    def reset(self):
        """Return to the initial state (as freshly constructed)."""
        self.state = {
            "k": np.zeros(1, dtype=np.int64),  # next tick to run
            "u": np.zeros(len(self.inputs)),  # inputs held since the last slow tick
            "y": np.zeros(len(self.outputs)),  # outputs of the last tick
        }
        self._init_state(self.state)

    @property
    def tick(self):
        """Index of the next tick to run."""
        return int(self.state["k"][0])

    @property
    def time(self):
        """Time of the next tick [s]."""
        return self.t0 + self.tick * self.fast_period

    def output(self, name):
        return float(self.state["y"][self.outputs.index(name)])

    def step(self, t, h, u):
        """Run the ticks in ``[t, t + h)`` with inputs ``u`` (sequence in the order of ``inputs``).

        The first tick run must be the next tick due: a step that skips or repeats ticks raises
        ``ValueError``. Returns the held outputs after the step.
        """
        ticks = ticks_in(t, h, self.t0, self.fast_period)
        if len(ticks) and ticks.start != self.tick:
            raise ValueError(
                f"step from t = {t!r} s starts at tick {ticks.start}, but the next tick due is "
                f"{self.tick} (t = {self.time!r} s): steps must follow each other"
            )
        st = self.state
        held, y, k_next = st["u"], st["y"], st["k"]
        for k in ticks:
            sample = k % self.rate_ratio == 0
            if sample:
                held[:] = u
            y[:] = self._tick(sample, held)
            k_next[0] = k + 1
        return y.copy()

    def get_state(self):
        """Deep copy of the whole state."""
        return {key: value.copy() for key, value in self.state.items()}

    def set_state(self, state):
        """Restore a state from :meth:`get_state` (keys, shapes and dtypes must match)."""
        if set(state) != set(self.state):
            raise ValueError(f"state keys {sorted(state)} do not match {sorted(self.state)}")
        for key, value in state.items():
            value = np.asarray(value)
            ref = self.state[key]
            if value.shape != ref.shape or value.dtype != ref.dtype:
                raise ValueError(f"state[{key!r}] has shape/dtype {value.shape}/{value.dtype}, "
                                 f"expected {ref.shape}/{ref.dtype}")
        self.state = {key: np.array(value, copy=True) for key, value in state.items()}

    def _init_state(self, state):
        raise NotImplementedError

    def _tick(self, sample, u):
        raise NotImplementedError
