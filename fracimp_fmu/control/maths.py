"""The elementary functions the cores need, written once with IEEE basic operations only, for the same bits
everywhere.

C libraries do not round ``expm1`` or ``tan`` alike (MinGW's ``expm1`` is 2.7e-13 off glibc's at -2e-4),
so the cores do not call them: each function here is a :class:`~.program.Program` of ``+ - * /``,
comparisons and the exact operations ``fabs``, ``floor`` and ``ldexp`` (IEEE 754 requires them exact, so
every C library and Python agree), evaluated in a fixed order. Python runs it (:data:`FUNCTIONS`, the names
a core's program calls); the standalone build writes it as C (``sources/maths.c``). Accuracy: within 2
ulps (``expm1``) and 3 ulps (``tan``) of the exact value, mostly correctly rounded (tests/test_maths.py
measures it against 60-digit decimal arithmetic).
"""

import math

from .program import Program, python_function

__all__ = ["FUNCTIONS", "PROGRAMS", "fracimp_expm1", "fracimp_tan"]

_LN2_HI = float.fromhex("0x1.62e42feep-1")  # ln 2 with 21 trailing zero bits: k * _LN2_HI is exact
_LN2_LO = float.fromhex("0x1.a39ef35793c76p-33")  # ln 2 - _LN2_HI
_PIO2_HI = float.fromhex("0x1.921fb54442d18p+0")  # pi/2 rounded
_PIO2_LO = float.fromhex("0x1.1a62633145c07p-54")  # pi/2 - _PIO2_HI


def _horner(z, coefs):
    """``c0 + z (c1 + z (c2 + ...))`` as an expression over the names ``coefs``."""
    text = coefs[-1]
    for c in reversed(coefs[:-1]):
        text = f"{c} + {z} * ({text})"
    return text


def _expm1_program():
    # |r| <= ln2/2 after x = k ln2 + r; expm1(r) = r + r^2 (1/2! + r/3! + ... + r^12/14!): the terms
    # left out are below 2^-60 of r, and r is added last (the polynomial's roundings weigh r^2/2 at most).
    coefs = {f"E{n}": 1.0 / math.factorial(n) for n in range(2, 15)}
    body = [
        ("=", "y", "x"),  # NaN, and 0 with its sign
        ("if", "x != 0.0", [("if", "x == x", [
            ("if", "x < -38.0", [("=", "y", "-1.0")], [  # e^x below half an ulp of 1
                ("if", "x > 709.8", [("=", "y", "x * OVER")], [  # beyond the largest double
                    ("=", "k", "0.0"), ("=", "r", "x"),
                    ("if", "fabs(x) > HALF_LN2", [("=", "k", "floor(x * INV_LN2 + 0.5)"),
                                                  ("=", "r", "(x - k * LN2_HI) - k * LN2_LO")], []),
                    ("=", "e", f"r + r * r * ({_horner('r', list(coefs))})"),
                    ("=", "y", "e"),
                    # 2^k (1 + e) - 1: t e is exact, t - 1 is exact for k <= 53, one rounding in the sum
                    ("if", "k != 0.0", [("=", "t", "ldexp(1.0, k)"), ("=", "y", "(t - 1.0) + t * e")], []),
                ]),
            ]),
        ], [])], []),
    ]
    consts = {"HALF_LN2": 0.5 * math.log(2.0), "INV_LN2": 1.0 / math.log(2.0), "LN2_HI": _LN2_HI,
              "LN2_LO": _LN2_LO, "OVER": float.fromhex("0x1p1023"), **coefs}
    return Program("fracimp_expm1", ("x",), {}, body, "y", consts)


def _tan_program():
    # tan a = sin a / cos a on [0, pi/4], cos w / sin w with w = pi/2 - a above (w from pi/2 in two
    # parts, exact to 2^-107); Taylor series to a^21 / a^20 (the rest below 2^-60 on [0, pi/4]).
    sines = {f"S{n}": (-1.0) ** (n // 2) / math.factorial(n) for n in range(3, 22, 2)}
    cosines = {f"C{n}": (-1.0) ** (n // 2) / math.factorial(n) for n in range(2, 21, 2)}
    body = [("=", "y", "z"), ("if", "z != 0.0", [  # 0 with its sign
        ("=", "a", "fabs(z)"),
        ("=", "w", "a"),
        ("if", "a > QUARTER_PI", [("=", "w", "(PIO2_HI - a) + PIO2_LO")], []),
        ("=", "w2", "w * w"),
        ("=", "s", f"w + w * w2 * ({_horner('w2', list(sines))})"),
        ("=", "c", f"1.0 + w2 * ({_horner('w2', list(cosines))})"),
        ("=", "y", "s / c"),
        ("if", "a > QUARTER_PI", [("=", "y", "c / s")], []),
        ("if", "z < 0.0", [("=", "y", "-y")], []),
    ], [])]
    consts = {"QUARTER_PI": math.pi / 4.0, "PIO2_HI": _PIO2_HI, "PIO2_LO": _PIO2_LO, **sines, **cosines}
    return Program("fracimp_tan", ("z",), {}, body, "y", consts)


PROGRAMS = {"fracimp_expm1": _expm1_program(), "fracimp_tan": _tan_program()}
# Python's floor gives an int, and its ldexp takes one: as C's (a double in, a double out), same values
_BASIC = {"fabs": math.fabs, "floor": lambda v: float(math.floor(v)), "ldexp": lambda v, k: math.ldexp(v, int(k))}
FUNCTIONS = {name: python_function(program, free=_BASIC) for name, program in PROGRAMS.items()}
fracimp_expm1 = FUNCTIONS["fracimp_expm1"]
fracimp_expm1.__doc__ = "``e^x - 1`` of a float, the same bits on every platform (``-inf`` gives -1, ``-0.0`` -0.0)."
fracimp_tan = FUNCTIONS["fracimp_tan"]
fracimp_tan.__doc__ = "``tan z`` of a float with ``|z| < pi/2``, the same bits on every platform."
