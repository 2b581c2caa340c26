"""Base of the controller cores: fast ticks, held outputs and an explicit, copyable state.

A core's whole state (filter memories, tick counter, held inputs and outputs) lives in one ``dict`` of
flat lists of Python floats (ints for counters), so that an FMU can save, restore and serialise it
bit-exactly (:meth:`MultirateCore.get_state` gives it as numpy arrays). Lists, not arrays, because a tick
is a few dozen multiply-adds on vectors of length 1-6: numpy costs about a microsecond per indexing,
slicing or call on arrays this small (more with a multithreaded BLAS on a busy machine), float arithmetic
tens of nanoseconds, and a controller FMU runs thousands of ticks per simulated second.
"""

from dataclasses import dataclass
from operator import mul

import numpy as np

from ..checks import finite, integer_at_least, positive
from .ticks import ticks_in

__all__ = ["MultirateCore", "Param", "Port", "TickFilter", "restored_state"]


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

    ``tick(state, sample, u=0.0)`` advances one fast tick (on a slow tick, ``sample`` is true and ``u`` is the
    new input sample) and returns the output; it is compiled per filter (:func:`_compile_tick`).
    """

    def __init__(self, name, filt):
        self.name = name
        self.num = np.array(filt.num, dtype=float)
        self.den_tail = np.array(filt.den[1:], dtype=float)
        self.scale = float(filt.scale)
        self.filter = filt
        self._keys = (name + ".u", name + ".y")
        self.tick = _compile_tick(self._keys, self.num.tolist(), self.den_tail.tolist(), self.scale)

    def init_state(self, state):
        state[self._keys[0]] = [0.0] * self.num.size  # slow input history, newest first
        state[self._keys[1]] = [0.0] * self.den_tail.size  # raw fast output history, newest first


# Longest filter (coefficients) compiled to straight-line code; longer ones (Grünwald-Letnikov memories of
# thousands of samples) would overflow the compiler and gain nothing: there sum(map(mul)) is the fast form.
_UNROLL_MAX = 32


def _compile_tick(keys, num, den_tail, scale):
    """``TickFilter.tick`` for these coefficients.

    Up to :data:`_UNROLL_MAX` coefficients it is straight-line Python (exec'd once per filter): the sums of
    products are written out term by term and added left to right as ``sum(map(mul, ...))`` adds them, so
    the result is the same (to the bit, but for the sign of a zero sum); a fitted filter has 4-10
    coefficients, and the unrolled form costs a third as much per tick. The coefficients are names in the
    function's globals, never printed floats.
    """
    ku, ky = keys
    if len(num) + len(den_tail) > _UNROLL_MAX:
        def tick(state, sample, u=0.0):
            uh, yh = state[ku], state[ky]
            if sample:
                uh.insert(0, u)
                uh.pop()
            y = sum(map(mul, num, uh)) - sum(map(mul, den_tail, yh))
            if yh:
                yh.insert(0, y)
                yh.pop()
            return scale * y
        return tick
    b = [f"b{i}" for i in range(len(num))]
    a = [f"a{i}" for i in range(len(den_tail))]
    u = [f"u{i}" for i in range(len(num))]
    y = [f"y{i}" for i in range(len(den_tail))]
    lines = ["def tick(state, sample, u=0.0):",
             f"    uh = state[{ku!r}]",
             "    if sample:",
             "        uh.insert(0, u)",
             "        uh.pop()",
             f"    {', '.join(u)}, = uh",
             f"    y = {' + '.join(f'{c} * {v}' for c, v in zip(b, u))}"]
    if den_tail:
        lines += [f"    yh = state[{ky!r}]",
                  f"    {', '.join(y)}, = yh",
                  f"    y = y - ({' + '.join(f'{c} * {v}' for c, v in zip(a, y))})",
                  "    yh.insert(0, y)",
                  "    yh.pop()"]
    lines.append("    return scale * y")
    namespace = {"scale": scale, **dict(zip(b, num)), **dict(zip(a, den_tail))}
    exec(compile("\n".join(lines) + "\n", f"<TickFilter {ku[:-2]}>", "exec"), namespace)
    return namespace["tick"]


def restored_state(reference, state):
    """A core's state dict (lists) from ``state`` (arrays by key, as a core's ``get_state`` gives them), after
    checking it against ``reference`` (the core's own ``get_state``): the same keys, and for each the same
    shape and dtype, else ``ValueError`` naming what differs. Nothing is changed on an error."""
    if set(state) != set(reference):
        raise ValueError(f"state keys {sorted(state)} do not match {sorted(reference)}")
    arrays = {key: np.asarray(value) for key, value in state.items()}
    for key, a in arrays.items():
        ref = reference[key]
        if a.shape != ref.shape or a.dtype != ref.dtype:
            raise ValueError(f"state {key!r} has shape/dtype {a.shape}/{a.dtype}, expected {ref.shape}/{ref.dtype}")
    return {key: a.tolist() for key, a in arrays.items()}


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
    INTEGER_STATE = frozenset({"k"})  # state keys that hold counters (int64 in get_state)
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
            "k": [0],  # next tick to run
            "u": [0.0] * len(self.INPUTS),  # inputs held since the last slow tick
            "y": [0.0] * len(self.OUTPUTS),  # outputs of the last tick
        }
        self._init_state(self.state)

    @property
    def tick(self):
        """Index of the next tick to run."""
        return self.state["k"][0]

    @property
    def time(self):
        """Time of the next tick [s]."""
        return self.t0 + self.tick * self.fast_period

    def output(self, name):
        return self.state["y"][self.outputs.index(name)]

    def output_values(self):
        """The outputs of the last tick, in the order of ``outputs`` (a new list)."""
        return self.state["y"][:]

    def step(self, t, h, u):
        """Run the ticks in ``[t, t + h)`` with inputs ``u`` (sequence in the order of ``inputs``).

        The first tick run must be the next tick due: a step that skips or repeats ticks raises
        ``ValueError``. Returns the held outputs after the step (a new list).
        """
        ticks = ticks_in(t, h, self.t0, self.fast_period)
        st = self.state
        k_next = st["k"]
        if ticks and ticks.start != k_next[0]:
            raise ValueError(
                f"step from t = {t!r} s starts at tick {ticks.start}, but the next tick due is "
                f"{self.tick} (t = {self.time!r} s): steps must follow each other"
            )
        held, y, m = st["u"], st["y"], self.rate_ratio
        for k in ticks:
            sample = k % m == 0
            if sample:
                held[:] = u
            y[:] = self._tick(sample, held)  # the tick reads st["k"][0] == k
            k_next[0] = k + 1
        return y[:]

    def get_state(self):
        """Deep copy of the whole state, as numpy arrays (int64 for counters, float64 otherwise)."""
        return {key: np.array(value, dtype=np.int64 if key in self.INTEGER_STATE else float)
                for key, value in self.state.items()}

    def set_state(self, state):
        """Restore a state from :meth:`get_state` (keys, shapes and dtypes must match)."""
        self.state = restored_state(self.get_state(), state)

    def _init_state(self, state):
        raise NotImplementedError

    def _tick(self, sample, u):
        raise NotImplementedError
