"""fracimp_fmu.control.maths: within a few ulps of the exact values (50-digit decimal arithmetic), and the
same bits in Python and in its generated C under GCC, Clang, TCC and MinGW-w64 (under wine), where C
libraries' own expm1 and tan are not."""

import math
import random
import shutil
import struct
import subprocess
from decimal import Decimal, localcontext

import pytest

from fracimp_fmu.control.maths import FUNCTIONS, fracimp_expm1, fracimp_tan
from fracimp_fmu.fmi.standalone import C_DIR
from fracimp_fmu.fmi.standalone.cgen import c_double, c_maths

TINY = Decimal(10) ** -60


def _series(terms):
    total, n = Decimal(0), 0
    for n, term in enumerate(terms):
        total += term
        if abs(term) < TINY and n > 2:
            return total
    raise AssertionError("no convergence")


def exact_expm1(x):
    with localcontext() as ctx:
        ctx.prec = 60
        d = Decimal(x)
        if abs(x) > 1e-3:
            return float(d.exp() - 1)

        def terms():
            term, n = d, 1
            while True:
                yield term
                n += 1
                term = term * d / n

        return float(_series(terms()))


def exact_tan(z):
    with localcontext() as ctx:
        ctx.prec = 60
        d = Decimal(z)

        def terms(first, n):
            term = first
            while True:
                yield term
                term = -term * d * d / ((n + 1) * (n + 2))
                n += 2

        return float(_series(terms(d, 1)) / _series(terms(Decimal(1), 0)))


def _inputs():
    rng = random.Random(7)
    expm1 = [rng.choice((-1.0, 1.0)) * 10 ** rng.uniform(-12, 2.8) for _ in range(3000)]
    expm1 += [-2e-4, -1e-4 * 1.0 / 0.5, 0.0, -0.0, -0.3465, 0.3466, -0.5, 0.7, -37.9, -38.1, -745.0, 709.0, -1e300]
    tan = [rng.uniform(-1.5707963, 1.5707963) for _ in range(3000)] + [10 ** rng.uniform(-12, 0) for _ in range(500)]
    tan += [0.0, -0.0, math.pi / 4, math.nextafter(math.pi / 4, 1.0), math.pi * 250.0 * 1e-3, 1.5707963267948]
    return {"fracimp_expm1": expm1, "fracimp_tan": tan}


INPUTS = _inputs()


def _ulps(got, want):
    return abs(got - want) / math.ulp(want) if want else abs(got)


@pytest.mark.parametrize("name, function, exact, bound", [("expm1", fracimp_expm1, exact_expm1, 2.0),
                                                          ("tan", fracimp_tan, exact_tan, 3.0)])
def test_within_a_few_ulps_of_the_exact_value(name, function, exact, bound):
    args = INPUTS[f"fracimp_{name}"]
    errors = [_ulps(function(x), exact(x)) for x in args]
    assert max(errors) <= bound, (name, max(errors))
    assert sum(e == 0.0 for e in errors) > 0.6 * len(errors)  # mostly correctly rounded


def test_special_values():
    assert fracimp_expm1(float("-inf")) == -1.0 and fracimp_expm1(-1e300) == -1.0
    assert fracimp_expm1(800.0) == math.inf and math.isnan(fracimp_expm1(math.nan))
    assert fracimp_expm1(0.0) == 0.0 and fracimp_tan(0.0) == 0.0
    assert math.copysign(1.0, fracimp_expm1(-0.0)) == math.copysign(1.0, fracimp_tan(-0.0)) == -1.0
    assert fracimp_tan(-0.3) == -fracimp_tan(0.3)


def _driver():
    """C that prints each function of the inputs as hexadecimal bytes (exact, the same in every C library)."""
    lines = ['#include <stdio.h>', '#include <string.h>', '#include "maths.h"',
             "static void show(double y) {", "    unsigned char b[8];", "    int i;", "    memcpy(b, &y, 8);",
             '    for (i = 0; i < 8; i++) printf("%02x", b[i]);', '    printf("\\n");', "}", "int main(void) {",
             "    int i;"]
    for name, args in INPUTS.items():
        lines.append(f"    static const double {name}_in[{len(args)}] = {{{', '.join(map(c_double, args))}}};")
        lines.append(f"    for (i = 0; i < {len(args)}; i++) show({name}({name}_in[i]));")
    return "\n".join(lines + ["    return 0;", "}", ""])


def _python_bits():
    return [struct.pack("<d", FUNCTIONS[name](x)).hex() for name, args in INPUTS.items() for x in args]


COMPILERS = {"gcc": ["gcc", "-std=c99", "-pedantic", "-Wall", "-Werror", "-O2"],
             "clang, fma": ["clang", "-std=c99", "-pedantic", "-Wall", "-Werror", "-O2", "-march=haswell"],
             "tcc": ["tcc", "-std=c99", "-Wall", "-Werror"],
             "mingw-w64, wine": ["x86_64-w64-mingw32-gcc", "-std=c99", "-pedantic", "-Wall", "-Werror", "-O2"]}


@pytest.mark.parametrize("compiler", COMPILERS)
def test_the_generated_c_gives_the_python_bits(compiler, tmp_path):
    command = COMPILERS[compiler]
    runner = []
    if shutil.which(command[0]) is None:
        pytest.skip(f"needs {command[0]}")
    if "wine" in compiler:
        runner = [shutil.which("wine") or shutil.which("wine64") or pytest.skip("needs wine")]
    if "-march=haswell" in command and " fma " not in open("/proc/cpuinfo").read():
        pytest.skip("needs a CPU with fused multiply-add")
    for name, text in c_maths().items():
        (tmp_path / name).write_text(text)
    shutil.copy(C_DIR / "fracimp_fp.h", tmp_path)  # maths.c includes it first: no fused multiply-adds
    (tmp_path / "main.c").write_text(_driver())
    exe = tmp_path / ("main.exe" if runner else "main")
    built = subprocess.run([*command, "-I", str(tmp_path), str(tmp_path / "main.c"), str(tmp_path / "maths.c"),
                            "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert built.returncode == 0, built.stderr[-3000:]
    got = subprocess.run([*runner, str(exe)], check=True, capture_output=True, text=True, timeout=120).stdout.split()
    assert got == _python_bits()
