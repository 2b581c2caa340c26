"""Base of the controller cores: fast ticks, held outputs and an explicit, copyable state.

A core's whole state (filter memories, tick counter, held inputs and outputs) lives in one ``dict`` of
flat lists of Python floats (ints for counters), so that an FMU can save, restore and serialise it
bit-exactly (:meth:`MultirateCore.get_state` gives it as numpy arrays). Lists, not arrays, because a tick
is a few dozen multiply-adds on vectors of length 1-6: numpy costs about a microsecond per indexing,
slicing or call on arrays this small (more with a multithreaded BLAS on a busy machine), float arithmetic
tens of nanoseconds, and a controller FMU runs thousands of ticks per simulated second.
"""

from dataclasses import dataclass

import numpy as np

from ..param_checks import bounded, finite
from .program import UNROLL_MAX, Program, dot, python_function
from .ticks import MAX_TICKS_PER_STEP, ticks_in

__all__ = ["MultirateCore", "Param", "Port", "TickFilter", "check_parameters", "restored_state"]

# The ranges a real device needs (DESIGN.md §5): every parameter and input is finite and bounded, so that
# no value can make a core allocate, fit or tick without end. SI units.
MASS_MAX = 1e4  # kg
DAMPING_MAX = 1e6  # N s/m
STIFFNESS_MAX = 1e8  # N s^(1-r)/m
FORCE_MAX = 1e9  # N
X_MAX = 1e6  # m
V_MAX = 1e6  # m/s
F_MIN, FREQ_MAX = 1e-3, 1e7  # Hz: band edges and cut-offs
ORDER_MAX = 20  # order of a fractional approximation
# Order of a multirate fit (fracimp_fmu.fractional): its search has rate_ratio * order poles and a budget
# growing as their square (order 4 at rate_ratio 2: about 30 s for a full GSPO, order 8: 90 s), and high
# orders lose precision in double arithmetic; `fracimp fit --n` and the cores' fitted filters stop here.
FIT_ORDER_MAX = 6


def _interval(lo, hi, lo_open, hi_open):
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


@dataclass(frozen=True)
class Param:
    """A core parameter as the FMU layer exposes it: name, default, SI unit, description and range.

    ``type`` is ``float``, ``int`` or ``str``. A number lies in the finite interval from ``min`` to ``max``
    (closed, unless ``min_open``/``max_open``); ``note`` adds what depends on other parameters (``"<
    f_high"``), checked by the core itself. A ``str`` takes one of ``choices``. The README tables, the
    modelDescription's ``min``/``max`` (closed bounds only) and :meth:`check` all read these fields.
    """

    name: str
    default: object
    unit: str
    description: str
    min: float = None
    max: float = None
    type: type = float
    min_open: bool = False
    max_open: bool = False
    note: str = ""
    choices: tuple = ()

    @property
    def allowed(self):
        """The range as text: ``"[0, 1e+05]"``, ``"[0.001, 1e+05], < f_high"``, ``"{multirate, cfe}"``."""
        text = ("{" + ", ".join(self.choices) + "}" if self.choices
                else _interval(self.min, self.max, self.min_open, self.max_open))
        return f"{text}, {self.note}" if self.note else text

    def check(self, value):
        """``value`` as this parameter's type, or ``ValueError`` naming the parameter and its range."""
        if self.choices:
            if value not in self.choices:
                raise ValueError(f"{self.name} = {value!r} must be one of {', '.join(self.choices)}")
            return value
        return bounded(self.name, value, self.min, self.max, unit=self.unit, integer=self.type is int,
                       lo_open=self.min_open, hi_open=self.max_open)


@dataclass(frozen=True)
class Port:
    """An input or output of a core: name, SI unit, description, start value; an input's finite range
    ``[min, max]`` (the FMU refuses a value outside it)."""

    name: str
    unit: str
    description: str
    start: float = 0.0
    min: float = None
    max: float = None

    @property
    def allowed(self):
        return _interval(self.min, self.max, False, False)

    def check(self, value):
        """``value`` as a float, or ``ValueError`` naming the input and its range."""
        return bounded(self.name, value, self.min, self.max, unit=self.unit)


def check_parameters(params, **values):
    """``values`` (name -> value) checked against the ranges of ``params`` (:class:`Param`), typed; a dict.
    Every core calls it first, so that nothing is allocated for a value outside its range."""
    by_name = {p.name: p for p in params}
    return {name: by_name[name].check(value) for name, value in values.items()}


class TickFilter:
    """Per-tick realisation of a :class:`~fracimp_fmu.fractional.MultirateFilter`.

    Its memories live in a state dict owned by the core (keys ``<name>.u``, ``<name>.y``), so the core's
    state round trip covers them. Output at tick ``k`` equals ``MultirateFilter.simulate`` sample ``k``.

    :meth:`statements` describe one fast tick for a core's :class:`~.program.Program`;
    ``tick(state, sample, u=0.0)`` runs them alone (on a slow tick, ``sample`` is true and ``u`` is the new
    input sample) and returns the output.
    """

    def __init__(self, name, filt):
        self.name = name
        self.num = np.array(filt.num, dtype=float)
        # Trailing zeros of the denominator add nothing: a Grünwald-Letnikov FIR's tail is all zeros.
        self.den_tail = np.trim_zeros(np.array(filt.den[1:], dtype=float), "b")
        self.scale = float(filt.scale)
        self.filter = filt
        self._keys = (name + ".u", name + ".y", name + ".bu")
        self.alias = "".join(c if c.isalnum() else "_" for c in name)
        program = Program("tick", ("sample", "u=0.0"), self.states(), self.statements("sample", "u", "out"),
                          "out", self.consts())
        self.tick = python_function(program, state_argument=True)

    def init_state(self, state):
        state[self._keys[0]] = [0.0] * self.num.size  # slow input history, newest first
        state[self._keys[1]] = [0.0] * self.den_tail.size  # raw fast output history, newest first
        state[self._keys[2]] = [0.0]  # the numerator's sum B u, set on each slow tick

    def states(self):
        """The filter's state arrays for a :class:`~.program.Program` (alias -> key, length, kind)."""
        a = self.alias
        out = {f"{a}_u": (self._keys[0], self.num.size, "float"), f"{a}_bu": (self._keys[2], 1, "float")}
        if self.den_tail.size:
            out[f"{a}_y"] = (self._keys[1], self.den_tail.size, "float")
        return out

    def consts(self):
        """The coefficients by name: ``<alias>_b`` (numerator), ``<alias>_a`` (denominator tail, if any),
        ``<alias>_scale``."""
        a = self.alias
        tail = {f"{a}_a": self.den_tail.tolist()} if self.den_tail.size else {}
        return {f"{a}_b": self.num.tolist(), **tail, f"{a}_scale": self.scale}

    def statements(self, sample, u, out):
        """One fast tick: on ``sample`` the input ``u`` (an expression) enters the history and the numerator's
        sum ``B u`` is taken (it changes only then); ``out`` (a local) gets the output. Up to
        :data:`~.program.UNROLL_MAX` coefficients the sums are written out term by term (left to right, as
        ``sum(map(mul, ...))`` adds them: the same result but for the sign of a zero sum); a fitted filter
        has 4-10."""
        a = self.alias
        ua, ya, b, c, bu = f"{a}_u", f"{a}_y", f"{a}_b", f"{a}_a", f"{a}_bu"
        y = f"{a}_acc"
        long = self.num.size + self.den_tail.size > UNROLL_MAX
        if long:
            numerator = [("longdot", y, b, ua), ("=", f"{bu}[0]", y)]
        else:
            numerator = [("=", f"{bu}[0]", dot([f"{b}[{i}]" for i in range(self.num.size)],
                                               [f"{ua}[{i}]" for i in range(self.num.size)]))]
        stmts = [("if", sample, [("shift", ua, u), *numerator], []), ("=", y, f"{bu}[0]")]
        if self.den_tail.size and long:
            stmts += [("longdot", f"{a}_fb", c, ya), ("=", y, f"{y} - {a}_fb"), ("shift", ya, y)]
        elif self.den_tail.size:
            n = self.den_tail.size
            stmts += [("=", y, f"{y} - ({dot([f'{c}[{i}]' for i in range(n)], [f'{ya}[{i}]' for i in range(n)])})"),
                      ("shift", ya, y)]
        stmts.append(("=", out, f"{a}_scale * {y}"))
        return stmts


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
        Param("T_in", 1e-3, "s", "input sampling period", 1e-6, 1.0),
        Param("rate_ratio", 2, "1", "output ticks per input sample", 1, 64, int),
    )

    @property
    def inputs(self):
        return tuple(p.name for p in self.INPUTS)

    @property
    def outputs(self):
        return tuple(p.name for p in self.OUTPUTS)

    def __init__(self, T_in=1e-3, rate_ratio=2, t0=0.0):
        p = check_parameters(MultirateCore.PARAMETERS, T_in=T_in, rate_ratio=rate_ratio)
        self.T_in, self.rate_ratio = p["T_in"], p["rate_ratio"]
        self.t0 = finite("t0", t0)
        self.fast_period = self.T_in / self.rate_ratio
        self.max_step = MAX_TICKS_PER_STEP * self.fast_period  # the longest fmi2DoStep (DESIGN.md §7)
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
        """Run the ticks due by ``t + h`` with inputs ``u`` (sequence in the order of ``inputs``).

        The ticks run are ``k_next .. k_end - 1`` (:func:`~.ticks.ticks_in`): the first is the counter's,
        never taken from ``t``; the caller checks that ``t`` is this core's time (the FMU does). A step
        of more than :data:`~.ticks.MAX_TICKS_PER_STEP` ticks raises ``ValueError`` before anything runs.
        Returns the held outputs after the step (a new list).
        """
        st = self.state
        k_next = st["k"]
        ticks = ticks_in(k_next[0], t, h, self.t0, self.fast_period)
        if len(ticks) > MAX_TICKS_PER_STEP:
            raise ValueError(f"h = {h!r} s spans {len(ticks)} ticks, more than {MAX_TICKS_PER_STEP} (the allowed "
                             f"range of h is (0, {self.max_step:g}] s)")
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
