"""One description of a core's per-tick arithmetic, run as Python and written out as C.

A :class:`Program` is straight-line code in the common subset of Python and C99: assignments of
expressions built from names, numbers, ``[i]`` indexing, ``+ - * /``, ``%`` on integers, parentheses and
calls of the functions of :mod:`.maths` (``fracimp_expm1(...)``: programs themselves, never a C
library's); ``if`` blocks on such conditions; shifts of a history (newest first). Both
languages evaluate such an expression in the same order with the same IEEE double operations, so the
Python function :func:`python_function` makes and the C that :mod:`fracimp_fmu.fmi.standalone` writes
give the same bits (as long as the C compiler does not contract ``a * b + c`` into a fused multiply-add:
C99 mode and MSVC's ``/fp:precise`` do not).

Names in a program are the function's arguments, the state arrays (``states``: alias -> state key), the
locals it assigns, the counter ``k`` (the index of the tick being run) and the coefficients (``consts``:
name -> float or list of floats). Statements:

``("=", target, expr)``
    ``target`` is a local name or ``alias[i]``.
``("if", cond, body, orelse)``
``("shift", alias, expr)``
    ``alias[n-1] .. alias[1] = alias[n-2] .. alias[0]``, then ``alias[0] = expr`` (``expr`` evaluated first).
``("longdot", target, coefs, alias)``
    ``target = coefs[0] * alias[0] + coefs[1] * alias[1] + ...`` left to right, for histories too long to
    write out (a Grünwald-Letnikov memory); Python: ``sum(map(mul, coefs, alias))``.
``("cached", key, names, body)``
    ``body`` computes the locals ``names`` from ``key`` only; Python keeps them per ``key`` (a few keys,
    e.g. step sizes), C computes them each time (same values).
"""

import re
from dataclasses import dataclass, field
from functools import lru_cache
from operator import mul

__all__ = ["Program", "dot", "python_function"]

# Longest history written out term by term (longer ones are ``longdot`` and a loop in C).
UNROLL_MAX = 32


@dataclass
class Program:
    """Per-tick arithmetic of a core (see the module docstring).

    ``name`` names the function; ``args`` are its arguments after the core (``("sample", "u")`` for a
    :class:`~fracimp_fmu.control.core.MultirateCore` tick); ``states`` maps alias -> ``(state key, length,
    "float" | "int")``; ``result`` lists the returned expressions (a list; one expression alone: that
    value); ``consts`` maps each coefficient name to
    its value (float, or list of floats for an array).
    """

    name: str
    args: tuple
    states: dict
    body: list
    result: list
    consts: dict = field(default_factory=dict)


def dot(coefs, operands):
    """``c0 * o0 + c1 * o1 + ...`` as an expression (added left to right, as ``sum(map(mul, ...))`` adds)."""
    return " + ".join(f"{c} * {o}" for c, o in zip(coefs, operands))


def _python_lines(body, indent):
    pad = "    " * indent
    lines = []
    for stmt in body:
        kind = stmt[0]
        if kind == "=":
            lines.append(f"{pad}{stmt[1]} = {stmt[2]}")
        elif kind == "if":
            _, cond, then, orelse = stmt
            lines.append(f"{pad}if {cond}:")
            lines += _python_lines(then, indent + 1) or [pad + "    pass"]
            if orelse:
                lines.append(f"{pad}else:")
                lines += _python_lines(orelse, indent + 1)
        elif kind == "shift":
            _, alias, expr = stmt
            lines += [f"{pad}{alias}.insert(0, {expr})", f"{pad}{alias}.pop()"]
        elif kind == "longdot":
            _, target, coefs, alias = stmt
            lines.append(f"{pad}{target} = sum(map(mul, {coefs}, {alias}))")
        elif kind == "cached":
            _, key, names, inner = stmt
            got = ", ".join(names) + ","
            lines += [f"{pad}_cached = self._program_cache.get({key})",
                      f"{pad}if _cached is None:"]
            lines += _python_lines(inner, indent + 1)
            lines += [f"{pad}    if len(self._program_cache) >= 64:",
                      f"{pad}        self._program_cache.clear()",
                      f"{pad}    _cached = self._program_cache[{key}] = ({got})",
                      f"{pad}{got} = _cached"]
        else:
            raise ValueError(f"unknown statement {kind!r}")
    return lines


def python_source(program, state_argument=False, free=False):
    """The Python source of ``program`` as a function ``name(self, *args)`` reading ``self.state`` (or
    ``name(st, *args)`` on the state dict ``st``, or with ``free`` and no states ``name(*args)``)."""
    if free:
        lines = [f"def {program.name}({', '.join(program.args)}):"]
    elif state_argument:
        lines = [f"def {program.name}(st, {', '.join(program.args)}):"]
    else:
        lines = [f"def {program.name}(self, {', '.join(program.args)}):", "    st = self.state"]
    for alias, (key, _, _) in program.states.items():
        lines.append(f"    {alias} = st[{key!r}]")
    lines += _python_lines(program.body, 1)
    result = program.result
    lines.append(f"    return {result}" if isinstance(result, str) else f"    return [{', '.join(result)}]")
    return "\n".join(lines) + "\n"


@lru_cache(maxsize=256)
def _compiled(source, label):
    return compile(source, f"<program {label}>", "exec")


def python_function(program, state_argument=False, free=None):
    """``program`` as a Python function of ``(core, *args)`` (bind it to the core as a method), or with
    ``state_argument`` of ``(state dict, *args)``; the coefficients are names in its globals, never
    printed floats. ``free``: a function of ``args`` alone that may call these (name -> function) only
    (the functions of :mod:`.maths` themselves); else it may call those of :mod:`.maths`."""
    if free is None:
        from .maths import FUNCTIONS
    namespace = {"mul": mul, "sum": sum, "map": map, **(FUNCTIONS if free is None else free), **program.consts}
    source = python_source(program, state_argument, free is not None)
    arrays = [name for name, value in program.consts.items() if isinstance(value, (list, tuple))]
    if arrays:  # a coefficient read by a constant index is a global name: cheaper than indexing a list
        for name in arrays:
            namespace.update({f"{name}_{i}": v for i, v in enumerate(program.consts[name])})
        source = re.sub(r"\b(" + "|".join(map(re.escape, arrays)) + r")\[(\d+)\]", r"\1_\2", source)
    exec(_compiled(source, program.name), namespace)
    return namespace[program.name]
