"""The slave plumbing in-process, without an FMU binary: state bytes, printf safety, units, hooks that
never raise (a Python exception in a pythonfmu hook would be fmi2Fatal).

The slave classes are plain Python objects here (pythonfmu's C++ wrapper is not involved), so these
tests run in the test process.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from fracimp_fmu.fmi.build import SCRIPTS_DIR, load_slave_class
from fracimp_fmu.fmi.model_description import base_unit
from fracimp_fmu.fmi.slave import printf_safe
from fracimp_fmu.fmi.state import StateFormatError, from_bytes, to_bytes

SCRIPTS = {name: SCRIPTS_DIR / f"{name}.py" for name in ("FractionalImpedance", "DobPowerAssist", "MotorPlant")}
SCRIPTS["TickProbe"] = Path(__file__).parent / "fmu_cases" / "TickProbe.py"


def _slave(name):
    slave = load_slave_class(SCRIPTS[name])(instance_name="test", resources=".")
    slave.log_queue.clear()
    return slave


def test_state_bytes_round_trip_bit_exactly():
    info = {"model": "M", "values": {"a": -0.0, "b": math.nan, "c": math.inf, "d": 0.1 + 0.2, "s": "x%s"},
            "t_next": 1e-300}
    arrays = {"u": np.array([0.1, -0.0, np.nan, 5e-324]), "k": np.array([2**62], dtype=np.int64),
              "empty": np.zeros(0), "m": np.arange(6.0).reshape(2, 3), "flag": np.array([True, False])}
    info2, arrays2 = from_bytes(to_bytes(info, arrays))
    assert math.copysign(1, info2["values"]["a"]) == -1 and math.isnan(info2["values"]["b"])
    assert info2["values"]["d"] == 0.1 + 0.2 and info2["t_next"] == 1e-300
    for key, a in arrays.items():
        assert arrays2[key].dtype == a.dtype and arrays2[key].shape == a.shape
        assert arrays2[key].tobytes() == a.tobytes(), key


@pytest.mark.parametrize("blob", [b"", b"garbage", b"fracimp-fmu state 1\n", b"fracimp-fmu state 1\n\xff\xff\xff\xff{}",
                                  to_bytes({}, {"a": np.zeros(2)})[:-3], to_bytes({}, {"a": np.zeros(2)}) + b"x"])
def test_bad_state_bytes_are_refused(blob):
    with pytest.raises(StateFormatError):
        from_bytes(blob)


def test_object_arrays_are_never_serialised():
    with pytest.raises(StateFormatError):
        to_bytes({}, {"o": np.array([object()])})


def test_printf_safe():
    assert printf_safe("100% of %s and %d\x00é") == "100%% of %%s and %%d\\x00é"
    assert printf_safe("\ud800") == "\\ud800"  # a lone surrogate cannot be encoded: escaped, not raised


def test_base_units():
    assert base_unit("N") == ({"kg": 1, "m": 1, "s": -2}, 1.0)
    assert base_unit("m/s2") == ({"m": 1, "s": -2}, 1.0)
    assert base_unit("1") == ({}, 1.0)
    assert base_unit("Hz") == ({"s": -1}, 1.0)
    assert base_unit("N.s^(1-r_m)/m") is None and base_unit("furlong") is None


@pytest.mark.parametrize("name", SCRIPTS)
def test_no_hook_raises_whatever_it_is_given(name):
    """Garbage in every hook: no exception escapes (each becomes a logged error, never fmi2Fatal)."""
    s = _slave(name)
    junk = [None, "abc", float("nan"), -1, 10**30, [1, 2], object()]
    for value in junk:
        s.set_real([0, 999, None], [value, value, value])
        s.set_integer([0, 999], [value, value])
        s.set_string([0], [value])
        s.set_boolean([0], [value])
        assert len(s.get_real([0, 999, value])) == 3
        assert len(s.get_integer([value])) == 1
        assert all(isinstance(v, str) for v in s.get_string([value, 0]))
        s.setup_experiment(value, value, value)
        s._set_fmu_state(value)
        s._set_fmu_state({"info": value, "arrays": value})
        assert isinstance(s._fmu_state_to_bytes(value), bytes)
        assert "invalid" in s._fmu_state_from_bytes(value if isinstance(value, bytes) else b"junk")
        assert s.do_step(value, value) is False
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    s.terminate()
    s.terminate()
    assert s.log_queue, "every refusal is logged"
    assert all(m.status == 3 for m in s.log_queue)  # fmi2Error, category logStatusError


@pytest.mark.parametrize("name", SCRIPTS)
def test_slave_steps_like_its_core_in_process(name):
    """The slave class itself (no binary): doStep(t, h) runs core.step(t, h, inputs)."""
    from fmu_cases import reference as ref

    s = _slave(name)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    core = ref.new_core(name, {})
    inputs = [p.name for p in core.INPUTS]
    vr = {spec.name: i for i, spec in enumerate(s.variables())}
    h = 7e-4
    for k in range(40):
        u = [float(ref.signal(n, k * h)) for n in inputs]
        s.set_real([vr[n] for n in inputs], u)
        assert s.do_step(k * h, h) is True
        ref.step(core, k * h, h, u)
        assert s.get_real([vr[p.name] for p in core.OUTPUTS]) == ref.outputs_of(core)
    assert s.log_queue == []


@pytest.mark.parametrize("name", SCRIPTS)
def test_fused_hooks_of_the_loader_match_the_plain_hooks(name):
    """fast_step(t, h, u) (the loader's fused doStep) gives the outputs, state and log of set_real + do_step;
    fast_sync says when the loader may use it (step mode, no kept error) and what the inputs/outputs are."""
    from fmu_cases import reference as ref

    plain, fused = _slave(name), _slave(name)
    assert fused.fast_sync() is None  # not in step mode
    for s in (plain, fused):
        s.setup_experiment(0.0)
        s.enter_initialization_mode()
        assert s.fast_sync() is None
        s.exit_initialization_mode()
    core = ref.new_core(name, {})
    vr = {spec.name: i for i, spec in enumerate(plain.variables())}
    in_vr = [vr[p.name] for p in core.INPUTS]
    out_vr = [vr[p.name] for p in core.OUTPUTS]
    assert fused.fast_sync() == ([p.start for p in core.INPUTS], plain.get_real(out_vr))
    h = 3e-4
    for k in range(60):
        u = [float(ref.signal(p.name, k * h)) for p in core.INPUTS]
        plain.set_real(in_vr, u)
        assert plain.do_step(k * h, h) is True
        assert fused.fast_step(k * h, h, tuple(u)) == plain.get_real(out_vr)
        assert fused.get_real(in_vr) == u
    assert fused.fast_sync() == (plain.get_real(in_vr), plain.get_real(out_vr))
    assert fused._fmu_state_to_bytes(fused._get_fmu_state()) == plain._fmu_state_to_bytes(plain._get_fmu_state())
    # A refused step (not where the last one ended) is None, logged, and changes nothing.
    assert fused.fast_step(1.0, h, tuple(u)) is None and plain.do_step(1.0, h) is False
    assert [m.msg for m in fused.log_queue] == [m.msg for m in plain.log_queue] and fused.log_queue
    assert fused.fast_sync() is not None
    # Inputs the loader got wrong are an internal error, kept: no more fused calls.
    assert fused.fast_step(60 * h, h, tuple(u) + (0.0,)) is None
    assert fused.fast_sync() is None and "internal error" in fused.log_queue[-1].msg
