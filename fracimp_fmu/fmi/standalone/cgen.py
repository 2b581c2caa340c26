"""C99 text of a :class:`~fracimp_fmu.control.program.Program` (the cores' one description of a tick).

The expressions of a program are in the common subset of Python and C, so they are written out as they
are; this module adds the declarations, the state and coefficient bindings, the braces and the history
shifts. Floats are written as C99 hexadecimal literals (``float.hex``): exact.
"""

import re

__all__ = ["c_array", "c_double", "c_function", "c_maths", "locals_of", "used_names"]

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def c_double(value):
    """Exact C literal of a float (C99 hexadecimal; ``0.0``/``-0.0`` as such)."""
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError(f"coefficient {value!r} is not finite")
    return value.hex() if value != 0.0 else ("-0.0" if str(value).startswith("-") else "0.0")


def c_array(values):
    return "{" + ", ".join(c_double(v) for v in values) + "}"


def locals_of(body):
    """Names the statements assign as locals (targets without an index), in order of first assignment."""
    found = []
    for stmt in body:
        kind = stmt[0]
        if kind in ("=", "longdot") and "[" not in stmt[1]:
            found.append(stmt[1])
        elif kind == "if":
            found += locals_of(stmt[2]) + locals_of(stmt[3])
        elif kind == "cached":
            found += locals_of(stmt[3])
    return list(dict.fromkeys(found))


def _statement_text(body):
    out = []
    for stmt in body:
        if stmt[0] == "if":
            out += [stmt[1]] + _statement_text(stmt[2]) + _statement_text(stmt[3])
        elif stmt[0] == "cached":
            out += [stmt[1]] + _statement_text(stmt[3])
        else:
            out += [str(part) for part in stmt[1:]]
    return out


def used_names(program):
    """The names a program's statements and results mention."""
    result = [program.result] if isinstance(program.result, str) else list(program.result)
    return set(_NAME.findall(" ".join(_statement_text(program.body) + result)))


def _lines(body, lengths, indent):
    pad = "    " * indent
    out = []
    for stmt in body:
        kind = stmt[0]
        if kind == "=":
            out.append(f"{pad}{stmt[1]} = {stmt[2]};")
        elif kind == "if":
            _, cond, then, orelse = stmt
            out.append(f"{pad}if ({cond}) {{")
            out += _lines(then, lengths, indent + 1)
            if orelse:
                out.append(f"{pad}}} else {{")
                out += _lines(orelse, lengths, indent + 1)
            out.append(f"{pad}}}")
        elif kind == "shift":
            _, alias, expr = stmt
            n = lengths[alias]
            out.append(f"{pad}{{")
            out.append(f"{pad}    const double shifted_in = {expr};")
            if isinstance(n, str):  # a length known at run time
                out.append(f"{pad}    memmove({alias} + 1, {alias}, (size_t)({n} - 1) * sizeof {alias}[0]);")
            elif n > 1:
                out.append(f"{pad}    memmove({alias} + 1, {alias}, {n - 1} * sizeof {alias}[0]);")
            out.append(f"{pad}    {alias}[0] = shifted_in;")
            out.append(f"{pad}}}")
        elif kind == "longdot":
            _, target, coefs, alias = stmt
            n = lengths[alias]
            out.append(f"{pad}{{")
            out.append(f"{pad}    int i_;")
            out.append(f"{pad}    {target} = {coefs}[0] * {alias}[0];")
            out.append(f"{pad}    for (i_ = 1; i_ < {n}; i_++) {target} = {target} + {coefs}[i_] * {alias}[i_];")
            out.append(f"{pad}}}")
        elif kind == "cached":
            out += _lines(stmt[3], lengths, indent)
        else:
            raise ValueError(f"unknown statement {kind!r}")
    return out


def c_function(program, signature, states, consts, outputs, lengths=None, prelude=()):
    """C text of ``program`` as the function ``signature``.

    Parameters
    ----------
    program : Program
    signature : str
        The C function head, e.g. ``void fracimp_tick(ModelData *d, int sample, const double *u,
        double *y)``; the program's arguments must be in scope (as parameters or via ``consts``).
    states : dict
        alias -> C pointer expression of the state array (``"d->fs + 3"``).
    consts : dict
        name -> C expression for the coefficients read at run time (``"d->params[0]"``, a double), or
        ``(C type, expression)`` (a row: ``("const double *const", "d->derived + 4")``); the others must
        be declared at file scope (:func:`c_array`, :func:`c_double`).
    outputs : str or None
        C array the results are written to (``"y"``); None: the function returns its one result.
    lengths : dict, optional
        alias -> C expression of a history's length where it is known at run time only (its shifts
        move that many elements; the array behind ``states[alias]`` has room for the longest).
    prelude : sequence of str, optional
        C declarations before the state bindings (names that they and the lengths use).
    """
    used = used_names(program)
    consts = {name: expr for name, expr in consts.items() if name in used}
    body = [f"{signature} {{", *(f"    {line}" for line in prelude)]
    lengths = {alias: spec[1] for alias, spec in program.states.items()} | dict(lengths or {})
    for alias, (key, _, kind) in program.states.items():
        ctype = "int64_t" if kind == "int" else "double"
        body.append(f"    {ctype} *const {alias} = {states[alias]}; /* {key}[{lengths[alias]}] */")
    for name, expr in consts.items():
        ctype, expr = expr if isinstance(expr, tuple) else ("const double", expr)
        body.append(f"    {ctype} {name} = {expr};")
    names = locals_of(program.body)
    if names:
        body.append(f"    double {', '.join(names)};")
    body += _lines(program.body, lengths, 1)
    if outputs is None:
        body.append(f"    return {program.result};")
    for i, expr in enumerate(program.result if outputs is not None else ()):
        body.append(f"    {outputs}[{i}] = {expr};")
    body.append("}")
    return "\n".join(body) + "\n"


def c_maths():
    """``maths.h`` and ``maths.c`` of the standalone sources: the functions of
    :mod:`fracimp_fmu.control.maths` (programs of basic IEEE operations) as C, ``double NAME(double ...)``."""
    from ...control.maths import PROGRAMS

    heads = {name: f"double {name}({', '.join(f'double {a}' for a in p.args)})" for name, p in PROGRAMS.items()}
    header = ["/* Elementary functions of basic IEEE operations only, the same bits as fracimp_fmu.control.maths "
              "(generated). */", "#ifndef FRACIMP_MATHS_H", "#define FRACIMP_MATHS_H",
              *(f"{head};" for head in heads.values()), "#endif", ""]
    source = ["/* Generated by fracimp-fmu from fracimp_fmu.control.maths; do not edit. */",
              '#include "fracimp_fp.h" /* first: no fused multiply-adds */', "#include <math.h>",
              '#include "maths.h"', ""]
    for name, program in PROGRAMS.items():
        consts = {c: c_double(v) for c, v in program.consts.items()}
        source.append(c_function(program, heads[name], {}, consts, None))
    return {"maths.h": "\n".join(header), "maths.c": "\n".join(source)}
