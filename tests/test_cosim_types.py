"""The master on FMI 2.0 Integer, Enumeration, Boolean and String variables (tests/cfmu/legal.c, variant CTypes).

Each FMI 2.0 type is got and set through its own function; the truth is what legal.c does in a step
(``n`` counts steps, ``mode_out``/``on_out`` copy the inputs ``mode``/``on``, ``label_len`` is the length of
``label``, ``y`` lags ``g u`` while ``on``) under the documented Jacobi transfer. The C FMU does not embed
Python, so these tests run in-process.
"""

import math
import warnings

import numpy as np
import pytest
from cfmu.build import build_legal_fmu

from fracimp_fmu.cosim import System, ValidationError, run_system
from fracimp_fmu.cosim.master import UndrivenInputWarning

H, TAU = 1e-3, 0.1  # the step and legal.c's default tau


@pytest.fixture(scope="module")
def ctypes_fmu(tmp_path_factory):
    return build_legal_fmu(tmp_path_factory.mktemp("ctypes"), "CTypes")


def typed(fmu, record):
    """``a`` with mode, on and label set through its parameters feeds ``b``'s Enumeration and Boolean."""
    system = (System(stop_time=5 * H, record=record)
              .add("a", fmu, H, mode=2, on=False, label="hello").add("b", fmu, H))
    system.connect("a.mode_out", "b.mode").connect("a.on_out", "b.on")
    system.drive("a.u", 1.0).drive("b.u", 1.0)
    return system


def test_integer_enumeration_and_boolean_outputs_are_recorded_and_connected_by_their_type(ctypes_fmu):
    names = ["a.n", "a.mode_out", "a.on_out", "a.label_len", "a.y", "b.mode_out", "b.on_out", "b.y"]
    system = typed(ctypes_fmu, names)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UndrivenInputWarning)
        results = [run_system(system, use_native=use_native) for use_native in (True, False)]
    r = results[0]
    np.testing.assert_array_equal(r["a.n"][0], np.arange(6) * H)
    np.testing.assert_array_equal(r["a.n"][1], np.arange(6))
    np.testing.assert_array_equal(r["a.mode_out"][1], [1, 2, 2, 2, 2, 2])
    np.testing.assert_array_equal(r["a.on_out"][1], [1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(r["a.label_len"][1], [3, 5, 5, 5, 5, 5])
    np.testing.assert_array_equal(r["a.y"][1], np.zeros(6))  # off from the start
    # b reads a's outputs published at the end of a's first step: at its own second step.
    np.testing.assert_array_equal(r["b.mode_out"][1], [1, 1, 2, 2, 2, 2])
    np.testing.assert_array_equal(r["b.on_out"][1], [1, 1, 0, 0, 0, 0])
    lag = 1 - math.exp(-H / TAU)
    np.testing.assert_allclose(r["b.y"][1], [0] + [lag] * 5, rtol=1e-15, atol=0)
    # Non-Real exchanges step in the Python loop whatever is asked, with the same results.
    assert [x.timing["native"] for x in results] == [False, False]
    for name in names:
        np.testing.assert_array_equal(results[1][name][1], r[name][1])


def test_a_real_only_system_still_steps_natively_with_the_values_of_the_typed_run(ctypes_fmu):
    from fracimp_fmu.cosim import native

    system = (System(stop_time=5 * H, record=["a.y", "a.n"]).add("a", ctypes_fmu, H).drive("a.u", 1.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UndrivenInputWarning)
        with_n = run_system(system)
        system.record = ["a.y"]
        reals = run_system(system)
    assert reals.timing["native"] is (native.load() is not None)
    assert with_n.timing["native"] is False
    lag = 1 - math.exp(-H / TAU)
    np.testing.assert_allclose(reals["a.y"][1], 1 - (1 - lag) ** np.arange(6), rtol=1e-13, atol=0)
    np.testing.assert_array_equal(with_n["a.y"][1], reals["a.y"][1])


def test_strings_and_integer_to_real_are_refused_at_validation_by_name(ctypes_fmu):
    system = typed(ctypes_fmu, ["a.label", "a.y"])
    system.connect("a.n", "b.u")
    del system.inputs["b.u"]
    with pytest.raises(ValidationError) as e:
        run_system(system)
    assert e.value.problems == ["connection a.n -> b.u: type mismatch Integer -> Real"]
    system = typed(ctypes_fmu, ["a.label", "a.y"])
    with pytest.raises(ValidationError) as e:
        run_system(system)
    assert e.value.problems == ["record 'a.label': type String; the master exchanges numbers and Booleans only"]


def test_inputs_set_through_parameters_are_not_undriven(ctypes_fmu):
    system = typed(ctypes_fmu, ["b.y"])
    connections = list(system.connections)
    system.connections.clear()  # b's mode and on are held at their start values; a's at the values set
    with pytest.warns(UndrivenInputWarning) as caught:
        run_system(system)
    assert [str(w.message) for w in caught] == [
        "input(s) neither connected, driven nor set, held at their start values for the whole run: b.mode = 1, "
        "b.on = true, b.label = abc"]
    system.connections[:] = connections
    with pytest.warns(UndrivenInputWarning) as caught:
        run_system(system)
    assert [str(w.message) for w in caught] == [
        "input(s) neither connected, driven nor set, held at their start values for the whole run: b.label = abc"]



def test_an_integer_parameter_that_does_not_fit_the_receiving_type_stops_the_run_naming_it(ctypes_fmu):
    """ctypes wraps an int silently (2**31 became -2**31 in a 32-bit fmi2Integer): the master refuses it."""
    from fracimp_fmu.cosim.fmi3 import TransferError
    from fracimp_fmu.errors import RunError

    system = System(stop_time=5 * H).add("a", ctypes_fmu, H, mode=2**31).drive("a.u", 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UndrivenInputWarning)
        with pytest.raises(TransferError) as e:
            run_system(system)
    assert isinstance(e.value, RunError)
    assert str(e.value) == ("instance 'a': input 'mode' (signed 32-bit integer, -2147483648..2147483647) cannot "
                            "take 2147483648 at t = 0.0 s")


@pytest.mark.parametrize("typ", ["Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64"])
def test_values_passed_to_integer_variables_are_whole_and_inside_the_type_range(typ):
    """The conversion every integer set goes through (an FMI 3.0 Int64 output into an FMI 2.0 Integer
    input, a Float64 buffer value into an Int8): the range is numpy's of the same type."""
    from fracimp_fmu.cosim.fmi3 import TYPES, TransferError, integer_of

    info = np.iinfo(typ.lower())
    ctype = TYPES[typ]
    for ok in (info.min, info.max, 0):
        assert integer_of(ok, ctype, "c", "k", 0.0) == ok
    assert integer_of(float(info.max // 2), ctype, "c", "k", 0.0) == float(info.max // 2)
    for bad in (info.min - 1, info.max + 1, 0.5, math.nan, math.inf):
        with pytest.raises(TransferError, match=f"input 'k' .*{info.min}..{info.max}"):
            integer_of(bad, ctype, "c", "k", 0.0)
