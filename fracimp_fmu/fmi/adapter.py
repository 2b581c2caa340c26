"""The slave logic shared by the pythonfmu FMUs, FMI 2.0 and 3.0: a core of ``control/`` as an FMU, once.

:class:`CoreAdapter` is what :class:`~.slave.CoreSlave` (FMI 2.0, pythonfmu 0.7.0) and
:class:`~.slave3.CoreSlave3` (FMI 3.0, pythonfmu3) do alike; each adds its pythonfmu base class and a thin
FMI layer (variable objects, status enum, message text). An entry script in ``fmus/`` subclasses
:class:`~.slave.CoreSlave` and names its core; everything else is here:
variables generated from the core (:mod:`.variables`), native multirate stepping (``doStep(t, h)`` ->
``core.step(t, h, inputs)``, the core owns the tick semantics of DESIGN.md §5), the FMI call-order
state machine, the whole-state get/set/serialise (:mod:`.state`), and errors.

Messages name the FMI 2.0 calls; the FMI 3.0 layer says them in FMI 3.0 (:func:`~.slave3.fmi3_text`).

Statuses. pythonfmu 0.7.0 (measured, and read in its ``PySlaveInstance.cpp`` / ``fmi2.cpp``; pythonfmu3
0.3.4 alike, see :mod:`.slave3`) turns any
Python exception in any hook into ``fmi2Fatal`` and then keeps using the Python objects it has released;
it ignores the return value of every hook except ``do_step``, where a false value gives ``fmi2Discard``
(and ``fmi2Terminated = true``). No Python hook can return ``fmi2Error``. So this class never lets an
exception out of a hook and reports every error the only non-fatal way pythonfmu allows (the FMU's native
loader, :mod:`.loader`, then makes every call that logged an error return ``fmi2Error``):

* the error is logged at once (status ``fmi2Error``, category ``logStatusError``), naming the variable,
  its value and the allowed range (declared on the core's ``Param``/``Port``), and nothing is clamped or
  applied: a Set call is all or nothing;
* an argument error (an unknown value reference, a wrong type) leaves the instance as it was;
* a value error (an input or parameter outside its range, NaN and inf included) and a call out of order
  are kept: every later ``fmi2DoStep`` logs the error again and is not taken, until ``fmi2Reset`` (or
  ``fmi2SetFMUstate`` with a good state);
* a bad step (``h`` outside ``(0, max_step]``, a time that is not the instance's own within
  ``TICK_TOL`` of a tick) is refused; the state is unchanged and the master may step again.

The loader answers ``fmi2Terminated`` itself: a refused step is no end (false), and it checks the
arguments pythonfmu would crash on before any call reaches Python (``loader.c``; FMI 3.0: ``loader3.c``,
which also answers ``terminateSimulation`` false and ``lastSuccessfulTime``).

Log messages (with pythonfmu alone: only with logging on; through the loader: errors and warnings
always) go through the FMI layer's ``_text``: for FMI 2.0 safe for printf-style loggers (``%``
doubled, no NUL, valid UTF-8), because importers pass them as the format string.
"""

import inspect
import json
import math
import sys
from math import isfinite

from ..control.core import TickFilter
from ..control.ticks import TICK_TOL
from . import fastpath
from .state import StateFormatError, from_bytes, to_bytes
from .variables import FILTERS, core_variables, is_multirate

__all__ = ["CoreAdapter", "filters_json", "printf_safe", "tick_filters"]

INSTANTIATED, INITIALIZATION, STEP, TERMINATED = "instantiated", "initialization mode", "step mode", "terminated"
_PHASES = (INSTANTIATED, INITIALIZATION, STEP, TERMINATED)
_PY_TYPES = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
_BAD_VALUE = {"Real": math.nan, "Integer": 0, "Boolean": False, "String": ""}
# A plant step must start where the last one ended, up to float jitter of the master's time arithmetic (a
# controller's: within TICK_TOL of its fast tick, DESIGN.md §7).
_CONTINUITY_TOL = 1e-6
_REFUSING = "the FMU refuses to step until fmi2Reset or fmi2SetFMUstate"
# pythonfmu 0.7.0's fmi2Instantiate (findClass) executes the entry script again and then calls Py_DECREF
# on the *borrowed* globals dict of the entry module: without a compensating reference the dict is freed
# and a later fmi2Instantiate crashes the host. Each execution of the script's class statement (the
# import, then once per fmi2Instantiate) adds one reference here (8 bytes), see __init_subclass__.
_ENTRY_GLOBALS_REFS = []


def printf_safe(text):
    """``text`` made safe as a printf format string: ``%`` doubled, NUL escaped, valid UTF-8."""
    text = str(text).replace("%", "%%").replace("\x00", "\\x00")
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


class CoreAdapter:
    """Co-simulation slave logic around a core class, for a pythonfmu slave base (FMI 2.0: :class:`~.slave.CoreSlave`,
    FMI 3.0: :class:`~.slave3.CoreSlave3`).

    The FMI layer gives ``_STATUS`` (its status enum: ``ok``, ``warning``, ``error``), ``_CLASSES`` (its
    variable class of each :class:`~.variables.VarSpec` type), ``_ENUMS`` (its causality, variability and
    initial enums) and ``_text(message)`` (a
    message as its hosts can print it).

    Subclass attributes (the entry script sets them):

    core : type
        A :class:`~fracimp_fmu.control.MultirateCore` subclass (``step(t, h, u)``) or a plant with
        ``step(h, *inputs)`` (:class:`~fracimp_fmu.control.MotorPlant`), with ``INPUTS``, ``OUTPUTS``,
        ``PARAMETERS``, ``get_state``/``set_state``.
    step_size : float, optional
        ``DefaultExperiment`` step [s]; default the core's fast tick ``T_in / rate_ratio``.
    stop_time : float
        ``DefaultExperiment`` stop time [s].
    initial_dependencies : dict
        Output name -> names of the parameters its initial value depends on (``InitialUnknowns``);
        outputs not listed depend on nothing (a controller's held output is 0 before its first tick).
    """

    core = None
    step_size = None
    stop_time = 1.0
    initial_dependencies = {}

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        entry = sys.modules.get(cls.__module__)
        if entry is not None:
            _ENTRY_GLOBALS_REFS.append(vars(entry))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        cls = type(self)
        self.description = cls.model_description_text()
        self._specs = core_variables(cls.core)
        self._multirate = is_multirate(cls.core)
        self._inputs = tuple(cls.core.INPUTS)
        self._in_lo = [float(p.min) for p in self._inputs]
        self._in_hi = [float(p.max) for p in self._inputs]
        self._params = {p.name: p for p in cls.core.PARAMETERS}
        self._input_names = tuple(p.name for p in self._inputs)
        self._input_index = {name: i for i, name in enumerate(self._input_names)}
        self._output_index = {p.name: i for i, p in enumerate(cls.core.OUTPUTS)}
        self._by_vr = {}
        self._y = None  # outputs of the running core (a list), None before fmi2ExitInitializationMode
        self._values = {s.name: s.start for s in self._specs if s.causality == "parameter"}
        self._u = [float(p.start) for p in self._inputs]  # the inputs, in the order of the core's INPUTS
        self._phase = INSTANTIATED
        self._error = None  # a kept error: every doStep reports it until reset
        self._t0 = 0.0
        self._t_next = None  # where the next step must start
        self._h_prev = 0.0
        self._core = None
        self._core_key = None
        self._preview = (None, None, None)  # (key, core, error) of the core built for reads before init
        causality, variability, initial = self._ENUMS
        for spec in self._specs:
            var = self._CLASSES[spec.type](
                spec.name,
                causality=causality[spec.causality],
                variability=variability[spec.variability],
                initial=initial[spec.initial] if spec.initial else None,
                description=spec.description,
                getter=lambda spec=spec: self._read(spec),
                setter=lambda value, spec=spec: self._write(spec, value),
            )
            self.register_variable(var)
            self._by_vr[var.value_reference] = spec
        # The hot paths of fmi2SetReal/fmi2GetReal: value reference -> input name / output index.
        self._real_inputs = {vr: self._input_index[s.name] for vr, s in self._by_vr.items()
                             if s.causality == "input" and s.type == "Real"}
        self._real_outputs = {vr: self._output_index[s.name] for vr, s in self._by_vr.items()
                              if s.name in self._output_index and s.type == "Real"}
        fastpath.offer(self)  # the loader calls this slave's hooks itself (fastpath.py)

    # ------------------------------------------------------------------ class-level facts (build time)
    @classmethod
    def model_description_text(cls):
        """First line of the entry class's own docstring (else the core's): the FMU's description."""
        doc = inspect.cleandoc(cls.__doc__ or cls.core.__doc__ or cls.__name__)
        return doc.splitlines()[0]

    @classmethod
    def variables(cls):
        """The :class:`~.variables.VarSpec` list, in value-reference order."""
        return core_variables(cls.core)

    @classmethod
    def default_step(cls):
        """``DefaultExperiment`` step [s]: :attr:`step_size` or the default fast tick."""
        if cls.step_size is not None:
            return float(cls.step_size)
        defaults = {p.name: p.default for p in cls.core.PARAMETERS}
        return float(defaults["T_in"]) / int(defaults["rate_ratio"])

    # ------------------------------------------------------------------ errors and logging
    def _log_error(self, message):
        self.log(self._text(message), self._STATUS.error)

    def _fail(self, message):
        """Log an error and keep it: the instance refuses to step until reset."""
        self._log_error(message)
        if self._error is None:
            self._error = message

    def _internal(self, where, exc):
        self._fail(f"{where}: internal error {type(exc).__name__}: {exc} (please report)")

    # ------------------------------------------------------------------ core construction and reads
    def _param_values(self, values=None):
        values = self._values if values is None else values
        return {p.name: values[p.name] for p in type(self).core.PARAMETERS}

    def _make_core(self, values=None, t0=None):
        core = type(self).core
        kwargs = self._param_values(values)
        params = inspect.signature(core).parameters
        if "t0" in params or any(p.kind is p.VAR_KEYWORD for p in params.values()):
            kwargs["t0"] = self._t0 if t0 is None else t0
        from ..fractional.cache import reporting

        with reporting(self._log_fit):  # a fit at start-up is logged: what, which route, how long
            return core(**kwargs)

    def _log_fit(self, level, message):
        self.log(self._text(message), self._STATUS.warning if level == "warning" else self._STATUS.ok)

    def _key(self, values=None, t0=None):
        return (tuple(sorted(self._param_values(values).items())), self._t0 if t0 is None else t0)

    def _current_core(self):
        """The running core, or before initialisation a preview built from the current parameters."""
        if self._core is not None:
            return self._core
        key = self._key()
        if self._preview[0] != key:
            try:
                self._preview = (key, self._make_core(), None)
            except Exception as e:
                self._preview = (key, None, str(e))
                self._log_error(f"outputs cannot be computed with these parameters: {e}")
        return self._preview[1]

    def _read(self, spec):
        index = self._output_index.get(spec.name)
        if index is not None:
            core = self._current_core()
            return math.nan if core is None else core.output_values()[index]
        if spec.causality == "input":
            return self._u[self._input_index[spec.name]]
        if spec.causality == "parameter":
            return self._values[spec.name]
        core = self._current_core()
        if spec.name == FILTERS:
            return "" if core is None else filters_json(core)
        raise AssertionError(f"{spec.name} is neither an output, an input, a parameter nor {FILTERS}")

    def _refusal(self, spec, value):
        """Why ``spec`` cannot be set now (a message), or None."""
        what = f"fmi2Set{spec.type}: {spec.causality} {spec.name}"
        if spec.causality not in ("input", "parameter"):
            return f"{what} cannot be set; the value {value!r} was not applied"
        if spec.causality == "parameter" and self._phase not in (INSTANTIATED, INITIALIZATION):
            return (f"{what} is fixed: it can be set only before fmi2ExitInitializationMode "
                    f"(the FMU is in {self._phase}); the value {value!r} was not applied")
        if self._phase == TERMINATED:
            return f"{what} cannot be set after fmi2Terminate; the value {value!r} was not applied"
        return None

    def _write(self, spec, value):
        refusal = self._refusal(spec, value)
        if refusal is not None:
            self._fail(refusal)
            return
    def _checked(self, spec, value):
        """``value`` for ``spec`` (an input or parameter) within its declared range, else ``ValueError``."""
        declared = self._inputs[self._input_index[spec.name]] if spec.causality == "input" else self._params[spec.name]
        return declared.check(_PY_TYPES[spec.type](value) if spec.type == "String" else value)

    def _apply(self, spec, value):
        if spec.causality == "input":
            self._u[self._input_index[spec.name]] = value
        else:
            self._values[spec.name] = value

    # ------------------------------------------------------------------ getters and setters (FMI entry)
    def _get_many(self, vrs, fmi_type):
        out = []
        for vr in vrs:
            try:
                spec = self._by_vr.get(vr)
                if spec is None or spec.type != fmi_type:
                    self._log_error(f"fmi2Get{fmi_type}: value reference {vr % 2**32} is not a variable of type "
                                    f"{fmi_type} of this FMU; returned {_BAD_VALUE[fmi_type]!r}")
                    out.append(_BAD_VALUE[fmi_type])
                else:
                    out.append(_PY_TYPES[fmi_type](self._read(spec)))
            except BaseException as e:  # never let an exception become fmi2Fatal
                self._internal(f"fmi2Get{fmi_type}", e)
                out.append(_BAD_VALUE[fmi_type])
        return out

    def _set_many(self, vrs, values, fmi_type):
        """All or nothing: every value is checked first; on any error none is applied. An unknown value
        reference or one that cannot be set (an output) is an argument error (logged, the instance stays
        usable); a call out of order and a value outside its range are kept (:data:`_REFUSING`)."""
        try:
            checked, unknown, kept = [], [], []
            for vr, value in zip(vrs, values):
                spec = self._by_vr.get(vr)
                if spec is None or spec.type != fmi_type:
                    unknown.append(f"fmi2Set{fmi_type}: value reference {vr % 2**32} is not a variable of type {fmi_type} "
                                   f"of this FMU")
                    continue
                refusal = self._refusal(spec, value)
                if spec.causality not in ("input", "parameter"):  # not settable: an argument error
                    unknown.append(refusal)
                    continue
                if refusal is None:
                    try:
                        checked.append((spec, self._checked(spec, value)))
                    except ValueError as e:
                        refusal = f"fmi2Set{fmi_type}: {spec.causality} {e}; the value was not applied; {_REFUSING}"
                if refusal is not None:
                    kept.append(refusal)
            if not unknown and not kept:
                for spec, value in checked:
                    self._apply(spec, value)
                return
            note = "" if len(vrs) == 1 else f" (none of the {len(vrs)} values of this call was applied)"
            for message in unknown:
                self._log_error(message + note)
            for message in kept:
                self._fail(message + note)
        except BaseException as e:
            self._internal(f"fmi2Set{fmi_type}", e)

    def get_real(self, vrs):
        y = self._y
        if y is not None:  # the hot path: outputs of the running core
            outputs = self._real_outputs
            try:
                return [y[outputs[vr]] for vr in vrs]
            except Exception:  # not only outputs: _get_many says which is wrong
                pass
        return self._get_many(vrs, "Real")

    def get_integer(self, vrs):
        return self._get_many(vrs, "Integer")

    def get_boolean(self, vrs):
        return self._get_many(vrs, "Boolean")

    def get_string(self, vrs):
        return self._get_many(vrs, "String")

    def set_real(self, vrs, values):
        if self._phase != TERMINATED and len(vrs) == len(values):  # the hot path: inputs within their ranges
            inputs, lo, hi = self._real_inputs, self._in_lo, self._in_hi
            try:
                at = [inputs[vr] for vr in vrs]
                new = [float(v) for v in values]
            except Exception:  # not only inputs: _set_many says which is wrong
                at = None
            if at is not None and all(lo[i] <= v <= hi[i] for i, v in zip(at, new)):
                u = self._u
                for i, v in zip(at, new):
                    u[i] = v
                return
        self._set_many(vrs, values, "Real")

    def set_integer(self, vrs, values):
        self._set_many(vrs, values, "Integer")

    def set_boolean(self, vrs, values):
        self._set_many(vrs, values, "Boolean")

    def set_string(self, vrs, values):
        self._set_many(vrs, values, "String")

    # ------------------------------------------------------------------ FMI state machine
    def _out_of_order(self, call, allowed):
        self._fail(f"{call} called in {self._phase}; it is allowed only in {' or '.join(allowed)}")

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        try:
            if self._phase != INSTANTIATED:
                self._out_of_order("fmi2SetupExperiment", [INSTANTIATED])
            elif not math.isfinite(start_time):
                self._fail(f"fmi2SetupExperiment: startTime = {start_time!r} s must be finite")
            else:
                self._t0 = float(start_time)
        except BaseException as e:
            self._internal("fmi2SetupExperiment", e)

    def enter_initialization_mode(self):
        try:
            if self._phase != INSTANTIATED:
                self._out_of_order("fmi2EnterInitializationMode", [INSTANTIATED])
            else:
                self._phase = INITIALIZATION
        except BaseException as e:
            self._internal("fmi2EnterInitializationMode", e)

    def exit_initialization_mode(self):
        try:
            if self._phase != INITIALIZATION:
                self._out_of_order("fmi2ExitInitializationMode", [INITIALIZATION])
                return
            self._phase = STEP
            self._t_next = self._t0
            try:
                key = self._key()
                preview = self._preview[1] if self._preview[0] == key else None  # never stepped: reuse it
                self._core = preview if preview is not None else self._make_core()
                self._core_key = key
                self._y = self._core.output_values()
            except ValueError as e:  # the cores' checks name the parameter and its allowed range
                self._fail(f"fmi2ExitInitializationMode: invalid parameter: {e}")
            except Exception as e:
                self._fail(f"fmi2ExitInitializationMode: cannot set up the model: {type(e).__name__}: {e}")
        except BaseException as e:
            self._internal("fmi2ExitInitializationMode", e)

    def terminate(self):
        try:
            if self._phase != STEP:
                self._out_of_order("fmi2Terminate", [STEP])
            else:
                self._phase = TERMINATED
        except BaseException as e:
            self._internal("fmi2Terminate", e)

    def do_step(self, current_time, step_size):
        """``fmi2DoStep``: True -> fmi2OK; False -> fmi2Discard (the step was not taken, see module doc)."""
        return self.fast_step(current_time, step_size, None) is not None

    def fast_value_references(self):
        """``(input_vrs, output_vrs, input_min, input_max)``: the value references of :meth:`fast_step`'s
        inputs and outputs, in their order, and the inputs' allowed ranges."""
        by_name = {spec.name: vr for vr, spec in self._by_vr.items()}
        return (tuple(by_name[name] for name in self._input_names),
                tuple(by_name[p.name] for p in type(self).core.OUTPUTS), tuple(self._in_lo), tuple(self._in_hi))

    def fast_sync(self):
        """For the loader's fused calls: ``(inputs, outputs)`` as lists while the instance steps (step mode,
        no kept error), else None (the loader then uses the plain hooks)."""
        if self._phase != STEP or self._error is not None or self._y is None:
            return None
        return self._u[:], self._y[:]

    def fast_step(self, t, h, fused_inputs):
        """The loader's fused ``fmi2DoStep`` (:mod:`.fastpath`): take the inputs ``fused_inputs`` (in the
        order of the core's INPUTS, within their ranges: the loader's fmi2SetReal checked them; None: the
        inputs as set, which the setters checked),
        step, and return the outputs (a list, in the order of the core's OUTPUTS), or None if the step was
        refused or failed (logged: fmi2Error through the loader)."""
        # One frame and a few comparisons for a good step (it runs thousands of times per simulated
        # second); every message is built only on an error.
        try:
            if fused_inputs is not None:
                if len(fused_inputs) != len(self._u):
                    raise ValueError(f"the loader passed {len(fused_inputs)} inputs, not {len(self._u)}")
                self._u[:] = fused_inputs
            if self._phase != STEP or self._error is not None:
                return self._refuse_step(t, h)
            core = self._core
            if not (0.0 < h <= core.max_step and isfinite(t)):
                return self._refuse_step(t, h, f"h = {h!r} s is outside the allowed range (0, {core.max_step:g}] s "
                                          f"(and t = {t!r} s must be finite)")
            t_next = self._t_next
            if t != t_next and abs(t - t_next) > (TICK_TOL * core.fast_period if self._multirate else
                                                  max(_CONTINUITY_TOL * self._h_prev, 8 * math.ulp(t_next))):
                return self._refuse_step(t, h, f"t = {t!r} s is not this instance's time t = {t_next!r} s (where "
                                          f"the last step ended, or of a restored FMU state)")
            u = self._u
            try:  # both kinds of core return their outputs after the step (a new list)
                y = core.step(t, h, u) if self._multirate else core.step(h, *u)
            except ValueError as e:  # the core refuses before it changes anything
                return self._refuse_step(t, h, str(e))
            self._t_next = t + h
            self._h_prev = h
            self._y = y
            if isfinite(sum(y)) or all(map(isfinite, y)):  # one sum for the usual case (a finite sum overflows)
                return y
            p, value = next((p, v) for p, v in zip(self._core.OUTPUTS, y) if not isfinite(v))
            self._fail(f"{_call(t, h)}: output {p.name} became {value!r}: the model diverged "
                       f"(unstable loop or filter)")
            return None
        except BaseException as e:
            self._internal("fmi2DoStep", e)
            return None

    def _refuse_step(self, t, h, reason=None):
        """Log why ``fmi2DoStep(t, h)`` is not taken; returns None (fmi2Discard)."""
        call = _call(t, h)
        if self._phase != STEP:
            earlier = f"; earlier error: {self._error}" if self._error is not None else ""
            self._log_error(f"{call} called in {self._phase}; it is allowed only in {STEP} (after "
                            f"fmi2ExitInitializationMode); the step was not taken{earlier}")
        elif reason is None:
            self._log_error(f"{call}: refused because of an earlier error: {self._error}")
        else:
            self._log_error(f"{call}: {reason}; the step was not taken")
        return None

    # ------------------------------------------------------------------ FMU state (whole state, bit-exact)
    def _get_fmu_state(self):
        try:
            info = {
                "model": type(self).__name__,
                "phase": self._phase,
                "error": self._error,
                "values": {**self._values, **dict(zip(self._input_names, self._u))},
                "t0": self._t0,
                "t_next": self._t_next,
                "h_prev": self._h_prev,
                "core": self._core is not None,
            }
            return {"info": info, "arrays": self._core.get_state() if self._core is not None else {}}
        except BaseException as e:
            self._internal("fmi2GetFMUstate", e)
            return {"invalid": f"fmi2GetFMUstate failed: {e}"}

    def _set_fmu_state(self, state):
        try:
            self._restore(state)
        except (StateFormatError, ValueError, TypeError, KeyError) as e:
            self._fail(f"fmi2SetFMUstate: {e}; the FMU state was not changed")
        except BaseException as e:
            self._internal("fmi2SetFMUstate", e)

    @classmethod
    def _state_info(cls, state):
        """The checked contents of a state (``{"info", "arrays"}``): ``(phase, error, values, t0, t_next,
        h_prev)`` with every value typed and within its range, else :class:`StateFormatError`."""
        if not isinstance(state, dict) or "info" not in state:
            raise StateFormatError(state.get("invalid", "not an FMU state") if isinstance(state, dict)
                                   else "not an FMU state")
        info = state["info"]
        try:
            if info.get("model") != cls.__name__:
                raise StateFormatError(f"the state belongs to model {info.get('model')!r}, not {cls.__name__!r}")
            if info["phase"] not in _PHASES:
                raise StateFormatError(f"unknown phase {info['phase']!r}")
            values = dict(info["values"])
            declared = {p.name: p for p in (*cls.core.PARAMETERS, *cls.core.INPUTS)}
            if set(values) != set(declared):
                raise StateFormatError(f"state variables {sorted(values)} do not match {sorted(declared)}")
            values = {name: declared[name].check(value) for name, value in values.items()}
            times = [None if info[k] is None else float(info[k]) for k in ("t0", "t_next", "h_prev")]
            if times[0] is None or times[2] is None or not all(isfinite(x) for x in times if x is not None):
                raise StateFormatError(f"the state's times t0, t_next, h_prev = {times} must be finite")
            error = info["error"]
            if not (error is None or isinstance(error, str)) or not isinstance(info["core"], bool):
                raise StateFormatError("malformed state: error or core")
            if info["core"] and not isinstance(state["arrays"], dict):
                raise StateFormatError("malformed state: no core arrays")
        except (KeyError, TypeError, AttributeError, ValueError) as e:
            if isinstance(e, StateFormatError):
                raise
            raise StateFormatError(f"malformed state: {type(e).__name__}: {e}") from None
        return info["phase"], error, values, *times

    def _restore(self, state):
        phase, error, values, t0, t_next, h_prev = self._state_info(state)
        core = None
        if state["info"]["core"]:
            key = self._key(values, t0)
            core = self._core if self._core is not None and key == self._core_key else self._make_core(values, t0)
            try:
                core.set_state(state["arrays"])  # checked first: a refused state changes nothing
            except ValueError as e:
                raise StateFormatError(f"core {e}") from None
        else:
            key = None
        self._phase, self._error, self._t0 = phase, error, t0
        self._u = [values.pop(name) for name in self._input_names]
        self._values = values
        self._t_next, self._h_prev = t_next, h_prev
        self._core, self._core_key = core, key
        self._y = None if core is None else core.output_values()

    @staticmethod
    def _fmu_state_to_bytes(state):
        try:
            return to_bytes(state["info"], state["arrays"])
        except BaseException:
            return b""  # deserialising it gives an invalid state; fmi2SetFMUstate then logs the error

    @classmethod
    def _fmu_state_from_bytes(cls, data):
        """The state in ``data``, checked now (pythonfmu calls this on the class: no instance to log through);
        bytes that are no state of this model give ``{"invalid": message}``, which the loader refuses with
        fmi2Error at fmi2DeSerializeFMUstate and fmi2SetFMUstate refuses too."""
        try:
            info, arrays = from_bytes(data)
            state = {"info": info, "arrays": arrays}
            cls._state_info(state)
            return state
        except BaseException as e:
            return {"invalid": f"fmi2DeSerializeFMUstate: {e}"}


def _call(t, h):
    return f"fmi2DoStep(t = {t!r} s, h = {h!r} s)"


def tick_filters(core):
    """The :class:`TickFilter` blocks of a core (attributes, or inside list/tuple/dict attributes), by name."""
    found = {}
    for value in vars(core).values():
        items = value if isinstance(value, (list, tuple)) else value.values() if isinstance(value, dict) else [value]
        for item in items:
            if isinstance(item, TickFilter):
                found[item.name] = item
    return dict(sorted(found.items()))


def filters_json(core):
    """JSON text of the filters a core uses (the coefficients in use), sorted by name; exact floats."""
    return json.dumps([{"name": name, **tf.filter.to_dict(), "label": getattr(tf.filter, "label", "")}
                       for name, tf in tick_filters(core).items()])
