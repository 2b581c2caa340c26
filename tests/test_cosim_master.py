"""The master on a third-party-style FMU written in C (tests/cfmu): semantics, failures, validation.

The C FMU does not embed Python, so these tests run in-process. The truth is the exact discrete
solution of the lag chain under the documented Jacobi / Gauss-Seidel transfer, and libcosim.
"""

import math

import numpy as np
import pytest
from cfmu.build import build_c_fmu
from fmpy.ssp.ssd import read_ssd
from fmpy.util import create_plotly_figure

from fracimp_fmu.cosim import CosimError, Signal, System, ValidationError, run_system
from fracimp_fmu.cosim.export import to_osp, to_ssp
from fracimp_fmu.cosim.libcosim import run_libcosim


@pytest.fixture(scope="module")
def cfmu(tmp_path_factory):
    return build_c_fmu(tmp_path_factory.mktemp("cfmu"))


def chain(cfmu, algorithm="jacobi", swap=False):
    """a: lag tau=0.05 driven by a step; b: lag with gain 2 fed by a.y at 5x a's step."""
    system = System(start_time=0.0, stop_time=0.2, algorithm=algorithm)
    entries = [("a", 1e-3, {"tau": 0.05}), ("b", 5e-3, {"k": 2.0})]
    for name, step, params in reversed(entries) if swap else entries:
        system.add(name, cfmu, step, **params)
    system.connect("a.y", "b.u").drive("a.u", Signal("step", {"time": 0.0, "after": 1.0}))
    return system


def lag_step(y, u, h, tau, k=1.0):
    a = math.exp(-h / tau)
    return a * y + (1 - a) * k * u


def test_jacobi_matches_the_exact_discrete_solution_and_not_the_listing_order(cfmu):
    result = run_system(chain(cfmu))
    t_a, y_a = result["a.y"]
    t_b, y_b = result["b.y"]
    assert t_a.size == 201 and t_b.size == 41
    ya, expect_a = 0.0, [0.0]
    for _ in range(200):
        ya = lag_step(ya, 1.0, 1e-3, 0.05)
        expect_a.append(ya)
    np.testing.assert_allclose(y_a, expect_a, rtol=1e-14, atol=1e-15)
    # Jacobi: b steps at t_j reading a.y(t_j) (a's output after its step that ended at t_j).
    yb, expect_b = 0.0, [0.0]
    for j in range(40):
        yb = lag_step(yb, expect_a[5 * j], 5e-3, 0.1, 2.0)
        expect_b.append(yb)
    np.testing.assert_allclose(y_b, expect_b, rtol=1e-14, atol=1e-15)
    swapped = run_system(chain(cfmu, swap=True))
    assert np.array_equal(swapped["b.y"][1], y_b) and np.array_equal(swapped["a.y"][1], y_a)


def test_gauss_seidel_reads_the_freshest_outputs_in_order(cfmu):
    system = chain(cfmu, "gauss-seidel")
    system.order = ["b", "a"]  # b first: at t it still sees a.y(t) before a steps -> same as Jacobi
    np.testing.assert_array_equal(run_system(system)["b.y"][1], run_system(chain(cfmu))["b.y"][1])
    # With two lags of equal step, a then b: b at t reads a.y(t + h), one step ahead of Jacobi.
    gs = System(stop_time=0.01, algorithm="gauss-seidel").add("a", cfmu, 1e-3).add("b", cfmu, 1e-3)
    gs.connect("a.y", "b.u").drive("a.u", 1.0)
    y_a = run_system(gs)["a.y"][1]
    yb, expect = 0.0, [0.0]
    for j in range(10):
        yb = lag_step(yb, y_a[j + 1], 1e-3, 0.1)
        expect.append(yb)
    np.testing.assert_allclose(run_system(gs)["b.y"][1], expect, rtol=1e-14, atol=1e-15)


def test_libcosim_gives_bitwise_the_same_values(cfmu):
    # slow (5 ms) -> fast (1 ms) -> slow (5 ms): outputs travel both ways between rates.
    system = System(stop_time=0.1).add("src", cfmu, 5e-3, tau=0.01).add("a", cfmu, 1e-3, tau=0.05)
    system.add("b", cfmu, 5e-3, k=2.0).connect("src.y", "a.u").connect("a.y", "b.u").drive("src.u", 1.0)
    names = ["src.y", "a.y", "b.y"]
    theirs = run_libcosim(system, names)
    for use_native in (True, False):
        ours = run_system(system, use_native=use_native)
        for name in names:
            assert np.array_equal(ours[name][0], theirs[name][0])
            assert np.array_equal(ours[name][1], theirs[name][1])


def test_a_slow_source_publishes_at_the_end_of_its_step(cfmu):
    """src steps [0, 5 ms) from t = 0; the fast target sees its output only from t = 5 ms on."""
    system = System(stop_time=0.02).add("src", cfmu, 5e-3, tau=0.01).add("a", cfmu, 1e-3, tau=0.05)
    system.connect("src.y", "a.u").drive("src.u", 1.0)
    result = run_system(system)
    y_src = result["src.y"][1]
    ya, expect = 0.0, [0.0]
    for i in range(20):
        ya = lag_step(ya, y_src[i // 5], 1e-3, 0.05)
        expect.append(ya)
    np.testing.assert_allclose(result["a.y"][1], expect, rtol=1e-14, atol=1e-15)
    assert np.all(result["a.y"][1][:6] == 0.0) and result["a.y"][1][6] > 0


def test_a_failing_fmu_stops_the_run_with_its_message_instance_and_time(cfmu):
    system = chain(cfmu)
    system.instance("b").parameters["fail_at"] = 0.1
    with pytest.raises(CosimError) as err:
        run_system(system)
    e = err.value
    assert (e.instance, e.call, e.time, e.status) == ("b", "fmi2DoStep", 0.1, 3)
    assert "100% of fail_at (%s %d %n are not format directives)" in str(e)
    # Every instance was freed: the same FMUs run again in this process.
    assert run_system(chain(cfmu))["a.y"][1].size == 201


def test_log_messages_reach_a_file_unformatted(cfmu, tmp_path):
    system = chain(cfmu)
    system.instance("a").parameters["fail_at"] = 0.0
    log = tmp_path / "fmu.log"
    with open(log, "w") as f, pytest.raises(CosimError):
        run_system(system, log=f)
    assert log.read_text() == "[Error] a: step failed at 100% of fail_at (%s %d %n are not format directives)\n"


def test_recording_csv_plot_and_grid(cfmu, tmp_path):
    result = run_system(chain(cfmu))
    combined = result.combined()
    assert combined.dtype.names == ("time", "a.y", "a.y_direct", "b.y", "b.y_direct")
    # b held between its own steps (zero-order hold on a's grid).
    np.testing.assert_array_equal(combined["b.y"][5:10], result["b.y"][1][1])
    result.to_csv(tmp_path / "r.csv")
    header = (tmp_path / "r.csv").read_text().splitlines()[0]
    assert header == "time,a.y,a.y_direct,b.y,b.y_direct"
    data = np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(data[:, 1], combined["a.y"])
    result.plot(tmp_path / "r.png")
    assert (tmp_path / "r.png").stat().st_size > 10000
    # fmpy.util.plot_result draws through this function: it accepts our arrays as its own.
    figure = create_plotly_figure(result.combined())
    assert [trace.name for trace in figure.data] == ["a.y", "a.y_direct", "b.y", "b.y_direct"]
    gridded = run_system(chain(cfmu), output_interval=0.01)
    np.testing.assert_array_equal(gridded["a.y"][0], np.arange(21) / 100)
    np.testing.assert_array_equal(gridded["a.y"][1], result["a.y"][1][::10])
    with pytest.raises(ValueError, match="experiment.output_interval = 0.0015 s: must be a multiple"):
        run_system(chain(cfmu), output_interval=0.0015)


def test_export_to_ssp_validates_against_the_ssp_schema_and_osp_runs(cfmu, tmp_path):
    system = chain(cfmu)
    system.inputs["a.u"] = Signal("constant", {"value": 1.0})
    ssd = read_ssd(str(to_ssp(system, tmp_path / "s.ssp")), validate=True)
    assert [e.name for e in ssd.system.elements] == ["a", "b"]
    assert [(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections] \
        == [("a", "y", "b", "u")]
    osp = to_osp(system, tmp_path / "osp").read_text()
    assert 'stepSize="0.005"' in osp and '<InitialValue variable="tau"><Real value="0.05"/>' in osp
    system.inputs["a.u"] = Signal("sine", {"frequency": 1.0})
    with pytest.raises(ValueError, match="'a.u' is driven by a sine signal"):
        to_ssp(system, tmp_path / "t.ssp")


def problems_of(system):
    with pytest.raises(ValidationError) as err:
        run_system(system)
    return err.value.problems


def test_every_validation_error_names_the_thing(cfmu, tmp_path):
    s = System(stop_time=0.1).add("a", cfmu, 1e-3).add("b", cfmu, 1e-3)
    s.add("c", tmp_path / "missing.fmu", 1e-3)
    s.connect("a.y", "b.u").connect("a.y_direct", "b.u")      # driven twice
    s.connect("a.nope", "b.tau")                                # unknown variable, parameter as target
    s.connect("a.u", "b.y")                                     # input as source, output as target
    s.connect("a.n_steps", "a.u")                               # Integer -> Real
    s.connect("z.y", "a.u")                                     # unknown instance
    s.instances[0].parameters.update(tau="fast", nope=1.0)
    s.drive("b.k", 1.0)
    s.record = ["b.nothing"]
    p = problems_of(s)
    expected = [
        "instance 'c': FMU file",
        "parameter a.tau: value 'fast' does not fit type Real",
        "parameter a.nope: CLinear has no variable 'nope'",
        "connection a.nope -> b.tau: source 'a.nope': instance 'a' has no variable 'nope'",
        "connection a.nope -> b.tau: target 'b.tau' has causality 'parameter', needs 'input'",
        "connection a.u -> b.y: source 'a.u' has causality 'input', needs 'output'",
        "connection a.u -> b.y: target 'b.y' has causality 'output', needs 'input'",
        "connection a.n_steps -> a.u: type mismatch Integer -> Real",
        "connection z.y -> a.u: unknown instance 'z'",
        "input signal 'b.k': causality 'parameter', needs 'input'",
        "input 'b.u' is driven more than once: connection from a.y, connection from a.y_direct",
        "input 'a.u' is driven more than once: connection from a.n_steps, connection from z.y",
        "record 'b.nothing': instance 'b' has no variable 'nothing'",
    ]
    for text in expected:
        assert any(text in m for m in p), f"missing {text!r} in {p}"


def test_steps_that_do_not_fit_the_clock_and_algebraic_loops(cfmu):
    s = System(stop_time=0.1, resolution=1e-6).add("a", cfmu, 1.5e-6 / 2)
    assert problems_of(s) == ["instance 'a': step 7.5e-07 s is not an integer multiple of the clock "
                              "resolution 1e-06 s"]
    loop = System(stop_time=0.1).add("a", cfmu, 1e-3).add("b", cfmu, 1e-3)
    loop.connect("a.y_direct", "b.u").connect("b.y_direct", "a.u")
    assert problems_of(loop) == ["algebraic loop through direct-feedthrough ports: "
                                 "a.u -> a.y_direct -> b.u -> b.y_direct -> a.u"]
    # Through a port without feedthrough (y) there is no loop.
    ok = System(stop_time=0.01).add("a", cfmu, 1e-3).add("b", cfmu, 1e-3)
    ok.connect("a.y_direct", "b.u").connect("b.y", "a.u")
    assert run_system(ok)["a.y"][1].size == 11


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_native_kernel_and_python_loop_agree_bitwise(cfmu, algorithm):
    from fracimp_fmu.cosim import native

    if native.load() is None:
        pytest.skip("no C compiler: only the Python loop exists here")
    system = chain(cfmu, algorithm)
    system.inputs["a.u"] = Signal("chirp", {"f0": 1.0, "f1": 50.0, "duration": 0.2})
    fast, slow = run_system(system), run_system(system, use_native=False)
    for name in fast.names:
        assert np.array_equal(fast[name][1], slow[name][1]), name
    grid_fast = run_system(system, output_interval=0.01)
    grid_slow = run_system(system, output_interval=0.01, use_native=False)
    for name in fast.names:
        assert np.array_equal(grid_fast[name][1], grid_slow[name][1]), name
    system.instance("b").parameters["fail_at"] = 0.1
    for use_native in (True, False):
        with pytest.raises(CosimError) as err:
            run_system(system, use_native=use_native)
        assert (err.value.instance, err.value.call, err.value.time) == ("b", "fmi2DoStep", 0.1)


def test_fmi2_log_messages_are_printf_formats_unescaped_only_where_no_argument_is_needed():
    """FMI 2.0 §2.1.5: the logger's message is a printf format. ``%%`` needs no argument; any other
    conversion needs C varargs the master cannot reach, so that message is shown as it came."""
    from fracimp_fmu.cosim.master import _unescape_percent

    assert _unescape_percent("f_low = 5 Hz: 12.5 %% of the band") == "f_low = 5 Hz: 12.5 % of the band"
    assert _unescape_percent("100%%%%") == "100%%"
    assert _unescape_percent("no percent") == "no percent"
    for raw in ("unknown value reference %u", "%d%% done", "width %5.2f"):
        assert _unescape_percent(raw) == raw
