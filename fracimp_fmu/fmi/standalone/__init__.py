"""Standalone FMUs: the cores of ``control/`` as generated C FMI 2.0 (or 3.0) co-simulation FMUs, no Python inside.

``build_standalone(out, names, overrides)`` writes ``FractionalImpedance.fmu``, ``DobPowerAssist.fmu`` and
``MotorPlant.fmu`` with the model names, variables, units, defaults and error behaviour of the pythonfmu
FMUs (:mod:`fracimp_fmu.fmi.build`). Each FMU holds

* ``sources/``: the hand-written plumbing (``c/fmi2.c``: every FMI function, argument checks, the tick
  contract, whole-state get/set/serialise; ``c/blocks.c``: numerical building blocks computed when the
  parameters are fixed) and the generated model (``model.c``, ``model_config.h``): variables, ranges,
  coefficients and the tick, written from each core's :class:`~fracimp_fmu.control.program.Program`
  (the same description the Python core runs), and ``maths.c`` / ``maths.h``, the elementary functions
  of :mod:`fracimp_fmu.control.maths` (no C library's ``expm1`` or ``tan``), listed in the
  modelDescription's ``SourceFiles``; ``c/fracimp_fp.h`` turns contraction into fused multiply-adds off;
* ``binaries/linux64/<Model>.so``: those sources compiled here (``$CC``, else ``gcc`` or ``cc``), C99 only.

FMI 3.0 (``fmi_version=3``): the same generated model, ``c/fmi3.c`` over the FMI 2.0 plumbing (compiled
in, not exported) and the standard's headers; ``binaries/x86_64-linux``, ``sources/buildDescription.xml``;
with ``clocks`` the controllers have an input clock (``T_in``) and an output clock (the fast tick) and
Event Mode (:func:`.description.model_description3`, the header of ``c/fmi3.c``).

What can change when. The fractional filters are made at build time, from the parameters given by
``--set`` (else the defaults): the parameters they depend on are ``constant`` variables of the
standalone FMU (a state a parameter sizes has room for its largest value: the DOB's force history, Q chain
and P_M), and
a host that tries to set one to another value gets ``fmi2Error`` with the command that rebuilds the FMU.
The other parameters are ``fixed`` (settable until ``fmi2ExitInitializationMode``), checked against the
cores' ranges in C; what is closed-form is computed in C from them at initialisation (``Model.derived``:
the derivative filter, the DOB's exact discretisations of Q and P_M and velocity weights), so that
the tick grid (``T_in``, ``rate_ratio``) is settable where no fractional filter depends on it; where
parameters size a state beyond a fixed capacity (the Grünwald-Letnikov memory: ``f_low``, ``T_in``,
``rate_ratio``) the plumbing allocates it at initialisation and the C computes its coefficients in it
(``Model.dynamic``, ``ModelData.dyn``: the weights for any fractional ``r``)
(:func:`tunable_parameters`; not with clocks, whose intervals are declared constant).
"""

import json
import os
import re
import shutil
import subprocess
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from ...control.core import MultirateCore
from ...control.dob import Q_MAX
from ...control.impedance import GL_MAX_MEMORY
from ...control.program import UNROLL_MAX
from ..build import FMU_NAMES, SCRIPTS_DIR, load_slave_class
from ..slave import _CONTINUITY_TOL, filters_json
from ..variables import core_variables, is_multirate
from .cgen import c_array, c_double, c_function, c_maths, used_names
from .description import build_description, model_description, model_description3

__all__ = ["C_DIR", "MODELS", "build_model", "build_standalone", "c_compiler", "compile_sources", "generate_sources",
           "tunable_parameters"]

C_DIR = Path(__file__).with_name("c")
PLUMBING = ("fmi2.c", "blocks.c", "fmi2_api.h", "fracimp_model.h", "fracimp_fp.h", "blocks.h")
# FMI 3.0: c/fmi3.c over the FMI 2.0 plumbing, and the standard's headers (2-Clause BSD, notice inside)
PLUMBING3 = PLUMBING + ("fmi3.c", "fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
PLATFORM = {2: "linux64", 3: "x86_64-linux"}
# Largest step of a plant (decision of the project: 0 < h <= 1e4 s) and of a tick core (fast ticks).
PLANT_MAX_STEP = 1e4
MAX_TICKS_PER_STEP = 10**7


@dataclass(frozen=True)
class Model:
    """What the standalone build needs to know of a core beyond its :class:`Program`.

    ``tunable(core)``: the parameters the C reads at run time (settable until initialisation); the
    others are constants of the built FMU. ``derived(core)``: C calls of :file:`c/blocks.c` that compute
    coefficients of the program from tunable parameters when the FMU is initialised, as ``(call,
    names)``: the call writes the coefficients ``names`` (scalars and rows, sizes as in the program) to
    ``d->derived`` from its start (``{out}`` in the call); ``{p:NAME}`` stands for a parameter,
    ``{c:NAME}`` for a built-in value, ``{v:NAME}`` for either, as ``NAME`` is settable or not. At the build's own parameters the C takes the values Python
    computed (the same bits whatever the C library's order of additions). ``checks(core)``: ``(C
    condition, message)`` pairs refused at initialisation (placeholders as above); a derived name may
    be ``(NAME, capacity)``, a row as long as a settable parameter makes it (room for the longest).
    ``sized(core)``: ``{state key: (parameter, capacity, length)}``, states whose length a settable
    ``parameter`` gives: ``capacity`` elements in the C state, ``length`` (a C expression of the
    program's names) shifted, or None (not a history); where ``parameter`` is a constant of the build,
    the length is the build's.
    A derived call that reads no settable parameter is left out (its coefficients are the build's).
    ``variants(core, tunable)``: ``(overrides, C index)`` where settable parameters shape the tick
    itself: the C has the tick of the core built with each of the ``overrides`` (dicts of parameter
    values) and runs the one at ``C index`` (an expression of ``{p:NAME}``); the derived calls must then
    put what a value sizes last; None: one tick. ``dynamic(core)``: a :class:`Dynamic` where settable
    parameters size states beyond any fixed capacity (allocated at initialisation), else None.
    """

    tunable: object
    derived: object = field(default=lambda core: ())
    checks: object = field(default=lambda core: ())
    sized: object = field(default=lambda core: {})
    variants: object = field(default=lambda core, tunable: None)
    dynamic: object = field(default=lambda core: None)


@dataclass(frozen=True)
class Dynamic:
    """States and coefficients in the memory the parameters size (``ModelData.dyn``, allocated at
    initialisation). ``locals``: ``(name, C expression)`` of int64 sizes, from parameters
    (placeholders as in :class:`Model`); ``layout``: ``(name, size)`` in order, the program's state
    aliases and coefficient names, ``size`` a C expression of the locals; ``prepare``: the C call that
    computes the coefficients (``{at:NAME}``: where ``NAME`` lies); ``what``: the memory, for messages;
    ``shape``: parameters over the build's of the core whose tick is written (the same statements, with
    the histories as loops)."""

    locals: tuple
    layout: tuple
    prepare: str
    what: str
    shape: dict = field(default_factory=dict)


# The tick grid's parameters: settable where no filter depends on them, except in an FMI 3.0 build with
# clocks (their intervals are declared constant).
GRID = ("T_in", "rate_ratio")
RATE_RATIO_MAX = int(next(p.max for p in MultirateCore.PARAMETERS if p.name == "rate_ratio"))
Q_LAGS_MAX = int(Q_MAX)  # the DOB's longest Q chain (blocks.h: FRACIMP_MAX_LAGS)
# The band and order of the fits: settable (checked, unused) where nothing is fitted.
FIT_BAND = ("f_low", "f_high", "order")


def _dob_tunable(core):
    # tau_q shapes the fitted fractional part of Q: settable only when q is an integer, and so is q (a
    # tick for each number of lags, Model.variants; a fractional q is refused, checked); the tick grid
    # only when no part is fitted (the exact discretisations of Q and P_M, the velocity weights are
    # computed in C, the force history has room for the largest rate_ratio); K_m and r_m where P_M has no
    # fitted part (K_m = 0 or r_m integer; a fractional r_m with K_m > 0 is refused, checked): the C has
    # the tick of P_M with one state (damper) and with two (spring, K_m > 0 and r_m = 1), Model.variants.
    from ...control.dob import needs_fit

    fitted_pm = core.K_m > 0.0 and core.r_m not in (0.0, 1.0)
    return (("A", "M_n", "B_n", "M_m", "B_m") + (("tau_q", "q") if core.q == int(core.q) else ())
            + (() if needs_fit(core.parameters()) else GRID + FIT_BAND)
            + (() if fitted_pm else ("K_m", "r_m")))


def _dob_checks(core):
    checks = (("!({v:f_high} > {v:f_low})", "f_high is outside the allowed range (f_low, inf) Hz"),)
    if core.q == int(core.q):
        checks += (("{p:q} != floor({p:q})",
                    "a fractional q needs a fit of its fractional part: this standalone FMU was built for an "
                    "integer q; rebuild it: fracimp build --standalone --set DobPowerAssist.q=VALUE"),)
    if not (core.K_m > 0.0 and core.r_m not in (0.0, 1.0)):
        checks += (("{p:K_m} > 0.0 && !({p:r_m} == 0.0 || {p:r_m} == 1.0)",
                    "a fractional r_m with K_m > 0 needs a fit of s^-r_m: this standalone FMU was built without "
                    "one (r_m = 0 or 1, or K_m = 0); rebuild it: fracimp build --standalone --set "
                    "DobPowerAssist.K_m=VALUE --set DobPowerAssist.r_m=VALUE"),)
    return checks


def _dob_derived(core):
    # the Q chain's coefficients last: their number follows q (Model.variants)
    n, m = len(core._qi_step[0]), len(core._pm_step[0])
    names = ["q_c", "q_dv", "q_dF", *[f"q_phi{i}" for i in range(n)], *[f"q_gam{i}" for i in range(n)],
             *[f"pm_phi{i}" for i in range(m)], "pm_g"]
    return (("fracimp_velocity_weights({v:rate_ratio}, {out})", (("c_v", RATE_RATIO_MAX),)),
            ("fracimp_dob_coefficients({v:M_n}, {v:B_n}, {v:tau_q}, (int){v:q}, {v:M_m}, {v:B_m}, {v:K_m}, "
             "{v:r_m}, {v:T_in} / {v:rate_ratio}, {out})", names))


def _dob_sized(core):
    # the force history: rate_ratio + 1 ticks; the Q chain: floor(q) lags; P_M: 1 or 2 states
    return {"F_hist": ("rate_ratio", RATE_RATIO_MAX + 1, "rate_ratio + 1"), "qi": ("q", Q_LAGS_MAX, None),
            "pm": ("K_m", 2, None)}


def _dob_variants(core, tunable):
    # a tick for each number of lags of Q (q settable) and for P_M without and with its spring (K_m and
    # r_m settable): index = lags - 1, times 2, plus 1 for the spring
    lags = [{"q": float(n)} for n in range(1, Q_LAGS_MAX + 1)] if "q" in tunable else [{}]
    springs = [{"K_m": 0.0, "r_m": 0.0}, {"K_m": 1.0, "r_m": 1.0}] if "K_m" in tunable else [{}]
    if len(lags) * len(springs) == 1:
        return None
    index = [f"((int){{p:q}} - 1) * {len(springs)}" if len(lags) > 1 else "0",
             "({p:K_m} > 0.0 && {p:r_m} == 1.0)" if len(springs) > 1 else "0"]
    return [{**a, **b} for a in lags for b in springs], " + ".join(index)


# Upper bounds that depend on other parameters: (the parameter, the bound at the build's value); where
# that parameter is settable the bound is checked at initialisation instead (Model.checks).
DEPENDENT_BOUNDS = {"f_d": ("T_in", lambda core: 0.5 / core.T_in)}  # below the input Nyquist frequency

def _gl_runtime(core):
    """A Grünwald-Letnikov build computes its filter in C: r settable (within the fractional orders), and
    f_low, T_in and rate_ratio, which size its memory (``1/(f_low T_in)`` samples in ``rate_ratio`` fast
    delays, sized at initialisation: Model.dynamic)."""
    return core.method == "gl" and core.fractional


def _impedance_dynamic(core):
    if not _gl_runtime(core):
        return None
    # the weights and scale (fracimp_gl_integrator writes them in a row) and the input history: the core's
    # TickFilter "I_r" (its denominator is 1: no output history); a memory short enough for
    # the core to write its sums out is written from the core with a longer one (its sums as loops: the
    # same additions in the same order)
    short = core._Ir.num.size + core._Ir.den_tail.size <= UNROLL_MAX
    return Dynamic(shape={"f_low": min(core.f_low, 1.0 / ((UNROLL_MAX + 1) * core.T_in))} if short else {},
                   locals=(("gl_L", f"fracimp_gl_memory({{v:f_low}}, {{v:T_in}}, {GL_MAX_MEMORY})"),),
                   layout=(("I_r_b", "gl_L + 1"), ("I_r_scale", "1"), ("I_r_u", "gl_L + 1")),
                   prepare="fracimp_gl_integrator({p:r}, {v:T_in}, (int)gl_L, {at:I_r_b})",
                   what=f"the Grunwald-Letnikov memory that f_low, T_in and rate_ratio size (L = min({GL_MAX_MEMORY}, "
                        "ceil(1/(f_low T_in))) samples in rate_ratio fast delays)")


def _impedance_derived(core):
    # a Grünwald-Letnikov filter's weights: in its memory (Model.dynamic)
    return (("fracimp_derivative_filter({p:f_d}, {v:T_in}, {out})",
             ("d_a1", "d_a2", "d_v0", "d_v1", "d_v2", "d_c0", "d_c1", "d_c2", "d_dc")),)


def _impedance_tunable(core):
    # T_in and rate_ratio shape every fractional filter (a fit; the Grünwald-Letnikov memory of
    # 1/(f_low T_in) samples, embedded in rate_ratio fast delays): settable without one only, and so are
    # the band and order (checked as the core checks them, unused), and r, 0 or 1 (the tick
    # chooses the spring or the damper at run time), and method (one of its choices, unused). A
    # Grünwald-Letnikov build reads f_low and the grid only (its memory, sized at initialisation:
    # Model.dynamic): f_high and order are checked, unused.
    return (("M_d", "B_d", "K_d", "J_n", "B_n", "f_d")
            + (("r", "f_high", "order", "f_low") + GRID if _gl_runtime(core) else ())
            + (() if core.fractional else ("r", "method") + GRID + FIT_BAND))


def _impedance_checks(core):
    checks = ()
    if not core.fractional or _gl_runtime(core):  # the core's checks that read T_in and rate_ratio
        checks += (("!({p:f_d} < 0.5 / {v:T_in})",
                    "f_d is outside the allowed range (0, 1/(2 T_in)) Hz (below the input Nyquist frequency)"),
                   ("!({v:f_low} < {p:f_high})", "f_low and f_high must satisfy 0 < f_low < f_high"),
                   ("{p:f_high} > {v:rate_ratio} / (2.0 * {v:T_in})",
                    "f_high is above the fast Nyquist frequency rate_ratio/(2 T_in): choose a smaller T_in or a "
                    "larger rate_ratio, or rebuild with another band: fracimp build --standalone --set "
                    "FractionalImpedance.f_high=VALUE"))
    if not core.fractional:
        checks += (("!({p:r} == 0.0 || {p:r} == 1.0)",
                    "a fractional r needs a fractional filter: this standalone FMU was built for r = 0 or 1 (a "
                    "damper or a spring); rebuild it: fracimp build --standalone --set FractionalImpedance.r=VALUE"),)
    if _gl_runtime(core):
        checks += (("{p:r} == 0.0 || {p:r} == 1.0",
                    "r = 0 (a damper) and r = 1 (a spring) have no fractional filter: this standalone FMU was "
                    "built for a fractional r; rebuild it: fracimp build --standalone --set "
                    "FractionalImpedance.r=VALUE"),)
    return checks


MODELS = {
    "MotorPlant": Model(tunable=lambda core: ("M", "B", "x0", "v0")),
    "FractionalImpedance": Model(tunable=_impedance_tunable, derived=_impedance_derived, checks=_impedance_checks,
                                 dynamic=_impedance_dynamic),
    "DobPowerAssist": Model(tunable=_dob_tunable, derived=_dob_derived, checks=_dob_checks, sized=_dob_sized,
                            variants=_dob_variants),
}


def tunable_parameters(name, core, clocks=False):
    """The parameters of the standalone ``name`` FMU built as ``core`` that the C reads at run time
    (settable until initialisation); with ``clocks`` (FMI 3.0) the tick grid's are constants."""
    return tuple(p for p in MODELS[name].tunable(core) if not (clocks and p in GRID))


def _range(decl, core, tunable=()):
    """``(lo, hi, lo_closed, hi_closed)`` of a parameter or input (a core's ``Param`` / ``Port``): its
    numeric bounds where it declares them (``min``, ``max``, ``min_open``, ``max_open``), else read from
    its ``allowed`` text; narrowed by the model's bounds that depend on built-in constants (not on the
    ``tunable`` parameters: those bounds are checked at initialisation)."""
    inf = float("inf")
    if hasattr(decl, "min"):
        lo = -inf if decl.min is None else float(decl.min)
        hi = inf if decl.max is None else float(decl.max)
        lo_closed = decl.min is not None and not getattr(decl, "min_open", False)
        hi_closed = decl.max is not None and not getattr(decl, "max_open", False)
    elif not getattr(decl, "allowed", "") or decl.allowed == "finite":
        lo, hi, lo_closed, hi_closed = -inf, inf, False, False
    else:
        m = re.fullmatch(r"([\[(])\s*([^,]+),\s*(.+?)([\])])", decl.allowed)
        if m is None:
            raise ValueError(f"parameter {decl.name}: cannot read the range {decl.allowed!r}")
        bound = lambda text: 0.5 / core.T_in if text.strip() == "1/(2 T_in)" else float(text)
        lo, hi, lo_closed, hi_closed = bound(m.group(2)), bound(m.group(3)), m.group(1) == "[", m.group(4) == "]"
    depends, extra = DEPENDENT_BOUNDS.get(decl.name, (None, None))
    if extra is not None and depends not in tunable and extra(core) <= hi:
        hi, hi_closed = extra(core), False
    return lo, hi, lo_closed, hi_closed


def _c_bound(x):
    return "-HUGE_VAL" if x == float("-inf") else "HUGE_VAL" if x == float("inf") else c_double(x)


def _c_string(text):
    return json.dumps(text, ensure_ascii=True).replace("?", "\\?")


def _derived_layout(spec, core, program, param_index, settable):
    """Where the derived coefficients of ``program`` (the tick of ``core``) lie in ``d->derived``:
    ``(index, size, groups)``, ``index``: name -> offset; ``groups``: ``(g, start, built values, call,
    settable parameters it reads)`` of each call of ``Model.derived`` that reads a settable parameter."""
    size = lambda value: len(value) if isinstance(value, (list, tuple)) else 1
    index, total, groups = {}, 0, []
    for g, (call, names) in enumerate(spec.derived(core)):
        call = settable(call)
        used_params = sorted(set(re.findall(r"\{p:(\w+)\}", call)), key=param_index.get)
        if not used_params:  # nothing it reads is settable: its coefficients stay the build's
            continue
        start, baked = total, []
        for n in names:  # NAME, or (NAME, capacity): a row that a settable parameter sizes
            n, capacity = n if isinstance(n, tuple) else (n, size(program.consts[n]))
            index[n] = total
            value = program.consts[n]
            value = list(value) if isinstance(value, (list, tuple)) else [value]
            baked += value + [0.0] * (capacity - len(value))
            total += capacity
        groups.append((g, start, baked, call, used_params))
    return index, total, groups


def _bindings(program, param_index, derived_index, file_consts, suffix="", bound=None):
    """C bindings of the coefficients ``program`` reads: ``bound`` (name -> binding), settable parameters,
    derived coefficients, and the others declared at file scope (appended to ``file_consts``, named
    with ``suffix``)."""
    runtime = dict(bound or {})
    used = used_names(program)
    for cname, value in program.consts.items():
        if cname not in used or cname in runtime:
            continue
        integer = isinstance(value, int) and not isinstance(value, bool)
        if cname in param_index:
            runtime[cname] = (("const int64_t", f"(int64_t)d->params[{param_index[cname]}]") if integer
                              else f"d->params[{param_index[cname]}]")
        elif cname in derived_index:
            runtime[cname] = (("const double *const", f"d->derived + {derived_index[cname]}")
                              if isinstance(value, (list, tuple)) else f"d->derived[{derived_index[cname]}]")
        else:
            array = isinstance(value, (list, tuple))
            ctype = "int64_t" if integer else "double"
            text = c_array(value) if array else str(value) if integer else c_double(value)
            file_consts.append(f"static const {ctype} {cname}{suffix}{f'[{len(value)}]' if array else ''} = {text};")
            if suffix:
                runtime[cname] = (f"const {ctype} *const" if array else f"const {ctype}", cname + suffix)
    return runtime


def _c_text(name, text):
    """A C char array holding ``text`` (C99 compilers need accept string literals of 4095 characters only)."""
    data = text.encode() + b"\0"
    body = ",\n    ".join(", ".join(map(str, data[i:i + 24])) for i in range(0, len(data), 24))
    return f"static const char {name}[] = {{\n    {body}}};"


def _text_function(core, param_index, file_consts, dyn=(None, (), None)):
    """``fracimp_text``, ``fracimp_text_size`` (see fracimp_model.h) and ``TEXT_SIZE``: a model with a
    memory sized at run time (``dyn``: its :class:`Dynamic`, C locals and placeholder resolver; a
    Grünwald-Letnikov build) writes the text of the filter in use (:func:`_dynamic_text_function`); else
    the build's text."""
    head = "const char *fracimp_text(const ModelData *d, const VarInfo *v, char *buf, size_t size) {"
    fixed_size = ["size_t fracimp_text_size(const ModelData *d) {", "    (void)d;", "    return TEXT_SIZE;", "}", ""]
    if dyn[0] is not None:
        return _dynamic_text_function(core, param_index, file_consts, *dyn)
    return "\n".join([head, "    (void)d;", "    (void)buf;", "    (void)size;", "    return v->text;", "}", "",
                      *fixed_size]), 1


def _dynamic_text_function(core, param_index, file_consts, dynamic, prelude, resolve):
    """:func:`_text_function` of a Grünwald-Letnikov build: once its parameters are prepared, where any of
    ``r``, ``f_low``, ``T_in``, ``rate_ratio`` is not the build's, the text of ``filters_json`` with the
    weights and scale computed in C, ``L``, the denominator (``1.0`` and ``rate_ratio L`` zeros),
    ``rate_ratio`` and ``T`` in use (numbers as Python's ``repr``; the label's ``s^-r`` as ``%g``, as
    Python's ``:g``)."""
    filt, mark = core._Ir.filter, "\x00"
    L = core._Ir.num.size - 1
    label = filt.label.replace(f"L={L} ", f"L={mark} ").replace(f"s^-{core.r:g}", "s^-" + mark)
    if label.count(mark) != 2:
        raise ValueError(f"cannot find the memory and the order in the label {filt.label!r}")
    entry = {"name": core._Ir.name, **filt.to_dict(), "label": label}
    entry.update(num=mark, den=mark, rate_ratio=mark, T=mark, scale=mark)
    text = json.dumps([entry])
    quoted = json.dumps(mark)
    parts = text.replace(quoted, quoted[1:-1]).split(quoted[1:-1])  # around num, den, rate_ratio, T, scale, L, r
    if len(parts) != 8:
        raise ValueError(f"cannot split the text of the filter {text!r}")
    file_consts += [_c_text(f"text_{i}", part) for i, part in enumerate(parts)]
    at = {n: i for i, (n, _) in enumerate(dynamic.layout)}
    if at.get("I_r_b") != 0 or at.get("I_r_scale") != 1:
        raise ValueError("the text expects the weights and the scale first in the memory")
    same = " && ".join(f"{resolve('{p:%s}' % n)} == {c_double(getattr(core, n))}"
                       for n in ("r", "f_low", "T_in", "rate_ratio") if n in param_index)
    head = "const char *fracimp_text(const ModelData *d, const VarInfo *v, char *buf, size_t size) {"
    rate = f"    const int64_t gl_m = {resolve('(int64_t){v:rate_ratio}')};"  # the denominator's zeros: gl_m gl_L
    body = [head, *(f"    {line}" for line in prelude), rate, "    char number[32];", "    size_t used = 0;",
            "    int64_t i;",
            f"    if (!d->prepared || ({same})) return v->text;",
            "    used = fracimp_append(buf, size, used, text_0);",
            "    used = fracimp_append(buf, size, used, \"[\");",
            "    for (i = 0; i <= gl_L; i++) {",
            "        fracimp_repr(d->dyn[i], number);",
            "        if (i) used = fracimp_append(buf, size, used, \", \");",
            "        used = fracimp_append(buf, size, used, number);", "    }",
            "    used = fracimp_append(buf, size, used, \"]\");",
            "    used = fracimp_append(buf, size, used, text_1);",
            "    used = fracimp_append(buf, size, used, \"[1.0\");",
            "    for (i = 0; i < gl_m * gl_L; i++) used = fracimp_append(buf, size, used, \", 0.0\");",
            "    used = fracimp_append(buf, size, used, \"]\");",
            "    used = fracimp_append(buf, size, used, text_2);",
            "    sprintf(number, \"%ld\", (long)gl_m);",
            "    used = fracimp_append(buf, size, used, number);",
            "    used = fracimp_append(buf, size, used, text_3);",
            f"    fracimp_repr({resolve('{v:T_in}')}, number);",
            "    used = fracimp_append(buf, size, used, number);",
            "    used = fracimp_append(buf, size, used, text_4);",
            "    fracimp_repr(d->dyn[gl_L + 1], number);",
            "    used = fracimp_append(buf, size, used, number);",
            "    used = fracimp_append(buf, size, used, text_5);",
            "    sprintf(number, \"%ld\", (long)gl_L);",
            "    used = fracimp_append(buf, size, used, number);",
            "    used = fracimp_append(buf, size, used, text_6);",
            f"    sprintf(number, \"%g\", {resolve('{p:r}')});",
            "    used = fracimp_append(buf, size, used, number);",
            "    fracimp_append(buf, size, used, text_7);", "    return buf;", "}", "",
            "size_t fracimp_text_size(const ModelData *d) {", *(f"    {line}" for line in prelude), rate,
            "    return TEXT_SIZE + (size_t)((gl_L + 1) * 34 + gl_m * gl_L * 5);", "}", ""]
    return "\n".join(body), sum(len(part.encode()) for part in parts) + 5 * 32 + 8


def _core(name, params):
    slave = load_slave_class(SCRIPTS_DIR / f"{name}.py")
    return slave, slave.core(**params)


def _state_layout(core, capacity=None, skip=()):
    """Offsets of a core's state keys in ``d->fs`` (floats) and ``d->is`` (counters; ``k`` first); a key
    in ``capacity`` (key -> length) takes that many elements (its largest length at any settable value);
    the keys in ``skip`` lie elsewhere (``d->dyn``)."""
    capacity = capacity or {}
    ints = [key for key in core.state if key in getattr(core, "INTEGER_STATE", ())]
    ints.sort(key=lambda key: key != "k")
    floats = [key for key in core.state if key not in ints and key not in ("u", "y") and key not in skip]
    offsets, nf, ni = {}, 0, 0
    for key in ints:
        offsets[key] = f"d->is + {ni}"
        ni += len(core.state[key])
    for key in floats:
        offsets[key] = f"d->fs + {nf}"
        nf += capacity.get(key, len(core.state[key]))
    return offsets, nf, ni


def generate_sources(name, params=None, fmi_version=2, clocks=False):
    """The generated sources of one model built with ``params`` (name -> value over the defaults):
    ``({file name: text}, slave class, core, parameter values)`` with ``model.c`` and ``model_config.h``.
    ``model.c`` is the same for every FMI version but with clocks (the tick grid is then a constant);
    ``model_config.h`` of an FMI 3.0 build (``fmi_version = 3``) says so, and whether the FMU has its
    clocks (``clocks``: tick cores only)."""
    params = dict(params or {})
    slave, core = _core(name, params)
    spec = MODELS[name]
    multirate = is_multirate(slave.core)
    variables = core_variables(slave.core)
    values = {p.name: getattr(core, p.name) for p in slave.core.PARAMETERS}
    tunable = tunable_parameters(name, core, clocks and multirate)
    param_index = {n: i for i, n in enumerate(tunable)}
    sized = {key: spec for key, spec in MODELS[name].sized(core).items() if spec[0] in param_index}
    dynamic = spec.dynamic(core)
    shaped = _core(name, {**params, **dynamic.shape})[1] if dynamic is not None and dynamic.shape else core
    program = core.program() if not multirate else shaped.tick_program()
    dyn_names = {n for n, _ in dynamic.layout} if dynamic is not None else set()
    offsets, nf, ni = _state_layout(core, {key: capacity for key, (_, capacity, _) in sized.items()},
                                    {key for alias, (key, _, _) in program.states.items() if alias in dyn_names})
    # {v:NAME}: the parameter where it is settable, else the build's value
    settable = lambda text: re.sub(r"\{v:(\w+)\}", lambda m: "{%s:%s}" % ("p" if m.group(1) in param_index else "c",
                                                                          m.group(1)), text)

    def resolve(text):  # {v:..}, {c:..}, {p:..} as C
        text = re.sub(r"\{c:(\w+)\}", lambda m: c_double(getattr(core, m.group(1))), settable(text))
        return re.sub(r"\{p:(\w+)\}", lambda m: f"d->params[{param_index[m.group(1)]}]", text)

    # the memory the parameters size (Model.dynamic): where each name lies, its bindings and lengths
    prelude, dyn_at, dyn_bound, dyn_lengths, dyn_total = [], {}, {}, {}, "0"
    if dynamic is not None:
        prelude = [f"const int64_t {n} = {resolve(expr)};" for n, expr in dynamic.locals]
        for n, length in dynamic.layout:
            dyn_at[n] = f"d->dyn + {dyn_total}"
            if n in program.states:
                dyn_lengths[n] = f"({length})"
            elif isinstance(program.consts[n], (list, tuple)):
                dyn_bound[n] = ("const double *const", dyn_at[n])
            else:
                dyn_bound[n] = f"d->dyn[{dyn_total}]"
            dyn_total = f"({length})" if dyn_total == "0" else f"{dyn_total} + ({length})"
    derived_index, n_derived, groups = _derived_layout(spec, core, program, param_index, settable)
    calls, file_consts = [], []
    for g, start, baked, call, used_params in groups:
        text = re.sub(r"\{p:(\w+)\}", lambda m: f"d->params[{param_index[m.group(1)]}]", call)
        text = re.sub(r"\{c:(\w+)\}", lambda m: c_double(getattr(core, m.group(1))), text)
        same = " && ".join(f"d->params[{param_index[p]}] == {c_double(values[p])}" for p in used_params)
        file_consts.append(f"static const double built_{g}[{len(baked)}] = {c_array(baked)};")
        calls += [f"if ({same})", f"    memcpy(d->derived + {start}, built_{g}, sizeof built_{g});", "else",
                  f"    {text.replace('{out}', f'd->derived + {start}')};"]

    checks = []  # in the order given (the core's order), before the coefficients
    for cond, message in spec.checks(core):
        cond = resolve(cond)
        checks += [f"if ({cond}) {{", f"    snprintf(msg, size, \"%s\", {_c_string(message)});", "    return 1;", "}"]
    calls = checks + calls
    if dynamic is not None:  # after the checks: the coefficients in the memory (sized before this)
        call = re.sub(r"\{at:(\w+)\}", lambda m: dyn_at[m.group(1)], resolve(dynamic.prepare))
        calls += ["{", *(f"    {line}" for line in prelude), *(f"    (void){n};" for n, _ in dynamic.locals),
                  f"    {call};", "}"]
        size_function = ["size_t fracimp_dynamic_size(const ModelData *d) {", *(f"    {line}" for line in prelude),
                         f"    return (size_t)({dyn_total});", "}"]
    else:
        size_function = ["size_t fracimp_dynamic_size(const ModelData *d) {", "    (void)d;", "    return 0;", "}"]

    rows = []
    counts = {"input": 0, "output": 0}
    decls = {p.name: p for p in (*slave.core.INPUTS, *slave.core.PARAMETERS)}
    for v in variables:
        kind, index, lo, hi, loc, hic, value, text = "K_CONST", 0, 0.0, 0.0, 0, 0, 0.0, None
        if v.causality in ("input", "output"):
            kind = "K_INPUT" if v.causality == "input" else "K_OUTPUT"
            index = counts[v.causality]
            counts[v.causality] += 1
            value = v.start or 0.0
            if v.causality == "input":
                lo, hi, loc, hic = _range(decls[v.name], core, tunable)
        elif v.causality == "calculatedParameter":
            file_consts.append(_c_text(f"text_{v.name}", filters_json(core)))
            kind, text = "K_CALCULATED", f"text_{v.name}"
        elif v.name in param_index and v.type == "String":  # one of its choices, by index
            kind, index, choices = "K_PARAM", param_index[v.name], decls[v.name].choices
            value = choices.index(values[v.name])
            file_consts.append(f"static const char *const choices_{v.name}[] = "
                               f"{{{', '.join(map(_c_string, choices))}, NULL}};")
        elif v.name in param_index:
            kind, index = "K_PARAM", param_index[v.name]
            lo, hi, loc, hic = _range(decls[v.name], core, tunable)
            value = values[v.name]
        elif v.type == "String":
            text = str(values[v.name])
        else:
            value = values[v.name]
        rows.append(f"    {{{_c_string(v.name)}, V_{v.type.upper()}, {kind}, {index}, {_c_string(v.unit)}, "
                    f"{_c_bound(lo)}, {_c_bound(hi)}, {int(loc)}, {int(hic)}, {c_double(value)}, "
                    f"{'NULL' if text is None else text if kind == 'K_CALCULATED' else _c_string(text)}, "
                    f"{f'choices_{v.name}' if kind == 'K_PARAM' and v.type == 'String' else 'NULL'}}},")

    states = {alias: dyn_at[alias] if alias in dyn_at else offsets[key] for alias, (key, _, _) in program.states.items()}
    if multirate:
        if any(any(x != 0 for x in values_) for values_ in core.state.values()):
            raise ValueError(f"{name}: the initial core state is not all zeros; the standalone reset assumes it")
        signature = "void fracimp_tick(ModelData *d, int sample, const double *u, double *y)"
        reset = ["void fracimp_reset_state(ModelData *d) {", "    memset(d->fs, 0, sizeof d->fs);",
                 "    memset(d->is, 0, sizeof d->is);", "    memset(d->held, 0, sizeof d->held);",
                 "    memset(d->outputs, 0, sizeof d->outputs);",
                 "    if (d->n_dyn) memset(d->dyn, 0, d->n_dyn * sizeof d->dyn[0]);", "}"]
    else:
        signature = "void fracimp_step(ModelData *d, double h, const double *u, double *y)"
        rp = core.reset_program()
        reset = [c_function(rp, "static void reset_program(ModelData *d, double *y)", states,
                            {c: f"d->params[{param_index[c]}]" for c in rp.consts}, "y"),
                 "void fracimp_reset_state(ModelData *d) {", "    reset_program(d, d->outputs);", "}"]
    lengths = {alias: sized[key][2] for alias, (key, _, _) in program.states.items()
               if key in sized and sized[key][2] is not None} | dyn_lengths
    varied = spec.variants(core, tuple(param_index))
    if varied is None:
        runtime = _bindings(program, param_index, derived_index, file_consts, bound=dyn_bound)
        if not multirate:
            runtime.update({a: f"u[{i}]" for i, a in enumerate(program.args[1:])})
        step = c_function(program, signature, states, runtime, "y", lengths, prelude)
    else:  # one tick per value of the parameters that shape it (each from the core built with those values)
        overrides, which = varied
        step, cases = "", []
        for tag, override in enumerate(overrides):
            _, core_v = _core(name, {**params, **override})
            program_v = core_v.tick_program()
            index_v, size_v, _ = _derived_layout(spec, core_v, program_v, param_index, settable)
            n_derived = max(n_derived, size_v)
            step += c_function(program_v, f"static {signature.replace('fracimp_tick', f'tick_{tag}')}", states,
                               _bindings(program_v, param_index, index_v, file_consts, f"_{tag}", dyn_bound), "y",
                               lengths, prelude)
            step += "\n"
            cases += [f"    {'default' if tag == len(overrides) - 1 else f'case {tag}'}:",
                      f"        tick_{tag}(d, sample, u, y);", "        break;"]
        which = re.sub(r"\{p:(\w+)\}", lambda m: f"d->params[{param_index[m.group(1)]}]", which)
        step += "\n".join([f"{signature} {{", f"    switch ({which}) {{", *cases, "    }", "}", ""])
    text_function, text_size = _text_function(core, param_index, file_consts, (dynamic, prelude, resolve))
    lines = [
        f"/* {name}: generated by fracimp-fmu from the core's tick description; do not edit. */",
        "#include <math.h>", "#include <stdio.h>", "#include <string.h>", '#include "fracimp_model.h"',
        '#include "blocks.h"', '#include "maths.h"', "",
        *file_consts, "",
        "const VarInfo fracimp_variables[] = {", *rows, "};",
        f"const size_t fracimp_n_variables = {len(rows)};", "", *size_function, "", *reset, "",
    ]
    lines += ["int fracimp_prepare(ModelData *d, char *msg, size_t size) {", "    (void)msg;", "    (void)size;",
              *("    " + c for c in calls), "    return 0;", "}", "", step]
    model_c = "\n".join(lines)

    config = [f"/* {name}: generated by fracimp-fmu; sizes and facts of the model. */",
              "#ifndef FRACIMP_MODEL_CONFIG_H", "#define FRACIMP_MODEL_CONFIG_H",
              f"#define MODEL_NAME {_c_string(name)}",
              "#define MODEL_GUID FRACIMP_GUID",
              f"#define N_INPUTS {len(slave.core.INPUTS)}", f"#define N_OUTPUTS {len(slave.core.OUTPUTS)}",
              f"#define N_PARAMS {len(tunable)}", f"#define N_FSTATE {nf}", f"#define N_ISTATE {ni}",
              f"#define N_DERIVED {n_derived}", f"#define MULTIRATE {int(multirate)}"]
    if multirate:
        from ...control import ticks

        # the tick grid, read from the parameters where they are settable (the plumbing has d in scope)
        grid = {p: f"d->params[{param_index[p]}]" for p in GRID if p in param_index}
        config += [f"#define FAST_PERIOD {c_double(core.fast_period)}" if not grid else
                   f"#define FAST_PERIOD ({grid.get('T_in', c_double(core.T_in))} / (double)RATE_RATIO)",
                   f"#define RATE_RATIO {core.rate_ratio}" if "rate_ratio" not in grid else
                   f"#define RATE_RATIO ((int64_t){grid['rate_ratio']})",
                   f"#define TICK_TOL {c_double(ticks.TICK_TOL)}",
                   f"#define MAX_TICKS_PER_STEP {getattr(ticks, 'MAX_TICKS_PER_STEP', MAX_TICKS_PER_STEP)}"]
    else:
        config += [f"#define MAX_STEP {c_double(PLANT_MAX_STEP)}", f"#define CONTINUITY_TOL {c_double(_CONTINUITY_TOL)}"]
    if fmi_version == 3:
        config += ["#define FRACIMP_FMI3 1", f"#define FMI3_CLOCKS {int(clocks and multirate)}",
                   f"#define REBUILD_OPTIONS \"--standalone --fmi-version 3{' --clocks' if clocks else ''}\""]
        if clocks and multirate:
            config.append(f"#define INPUT_PERIOD {c_double(core.T_in)}")
    model_c += "\n" + text_function
    config.append(f"#define TEXT_SIZE {text_size}")
    if dynamic is not None:
        config.append(f"#define DYNAMIC_WHAT {_c_string(dynamic.what)}")
    config.append("#endif")
    return ({"model.c": model_c, "model_config.h": "\n".join(config) + "\n", **c_maths()}, slave, core, values)


def c_compiler():
    """``$CC`` if set, else ``gcc`` or ``cc`` (None if there is none)."""
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


def compile_sources(source_dir, output, guid, cc=None, extra=()):
    """Compile the C files in ``source_dir`` into the shared library ``output`` (C99, no other library
    than the C runtime and libm); raises RuntimeError with the compiler's output."""
    cc = cc or c_compiler()
    if cc is None:
        raise RuntimeError("no C compiler (set CC, or install gcc or cc): the standalone FMUs are compiled here")
    sources = sorted(str(p) for p in Path(source_dir).glob("*.c"))
    cmd = [cc, "-std=c99", "-pedantic", "-Wall", "-Werror", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
           f"-DFRACIMP_GUID={_c_string(guid)}", "-I", str(source_dir), *extra, *sources, "-o", str(output), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"compiling {Path(output).name} failed:\n{' '.join(cmd)}\n{done.stderr[-4000:]}")
    return output


def _guid(texts):
    import hashlib
    import uuid

    digest = hashlib.sha256()
    for name in sorted(texts):
        digest.update(name.encode() + b"\0" + texts[name].encode() + b"\0")
    return "{" + str(uuid.UUID(hex=digest.hexdigest()[:32])) + "}"


def build_model(name, out_dir, params=None, fmi_version=2, clocks=False):
    """Build ``<out_dir>/<name>.fmu`` (standalone) with ``params`` over the defaults; returns its path.

    ``fmi_version``: 2 (FMI 2.0) or 3 (FMI 3.0, the same model code; ``clocks``: the controllers with
    their input and output clocks and Event Mode; the plant has none)."""
    if fmi_version not in PLATFORM:
        raise ValueError(f"fmi_version = {fmi_version!r}: choose 2 or 3")
    generated, slave, core, values = generate_sources(name, params, fmi_version, clocks)
    clocks = clocks and is_multirate(slave.core)
    texts = dict(generated)
    for f in (PLUMBING if fmi_version == 2 else PLUMBING3):
        texts[f] = (C_DIR / f).read_text()
    guid = _guid(texts)
    # The GUID is a macro of the compile command, and also in the shipped config: a rebuild elsewhere
    # from sources/ needs no flag.
    texts["model_config.h"] = texts["model_config.h"].replace(
        "#define MODEL_GUID FRACIMP_GUID", f"#define MODEL_GUID {_c_string(guid)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"fracimp_standalone_{name}_") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for f, text in texts.items():
            (src / f).write_text(text)
        binary = compile_sources(src, Path(tmp) / f"{name}.so", guid)
        c_files = sorted(f for f in texts if f.endswith(".c"))
        if fmi_version == 2:
            xml = model_description(name, slave, core, values, tunable_parameters(name, core), guid, c_files)
        else:
            xml = model_description3(name, slave, core, values, tunable_parameters(name, core, clocks), guid,
                                     clocks)
            texts["buildDescription.xml"] = build_description(name, c_files)
        final = out_dir / f"{name}.fmu"
        partial = final.with_suffix(".fmu.part")
        try:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("modelDescription.xml", xml)
                z.write(binary, f"binaries/{PLATFORM[fmi_version]}/{name}.so")
                for f in sorted(texts):
                    z.writestr(f"sources/{f}", texts[f])
            os.replace(partial, final)
        finally:
            partial.unlink(missing_ok=True)
    return final


def build_standalone(out_dir, names=FMU_NAMES, overrides=None, progress=None, fmi_version=2, clocks=False):
    """Build the named standalone FMUs into ``out_dir``; ``overrides``: model -> {parameter: value}
    (``--set``); ``fmi_version``, ``clocks``: as :func:`build_model`. Returns their paths. FMI 2.0 builds
    get the FMI Cross-Check files as ``fracimp build`` writes them (``out_dir/cross-check``), computed at
    their start values; FMI 3.0 builds in the Cross-Check's FMI 3.0 layout (``fmus/3.0/cs/x86_64-linux``)."""
    from ..crosscheck import write_crosscheck

    overrides = overrides or {}
    paths = []
    for name in names:
        t = time.perf_counter()
        paths.append(build_model(name, out_dir, overrides.get(name), fmi_version, clocks))
        if progress:
            clocked = clocks and is_multirate(load_slave_class(SCRIPTS_DIR / f"{name}.py").core)
            kind = "standalone" if fmi_version == 2 else "standalone, FMI 3.0" + (", clocks" if clocked else "")
            progress(f"built {paths[-1]} ({kind}) in {time.perf_counter() - t:.1f} s")
    # FMI Cross-Check artefacts: reference results of the cores at the FMUs' start values
    for folder in write_crosscheck(paths, out_dir, starts=overrides, fmi_version=fmi_version):
        if progress:
            progress(f"wrote cross-check files {folder}")
    return paths
