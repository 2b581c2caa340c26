"""The standalone FMUs against the pythonfmu FMUs (the reference): every system in orchestration/, and the
bad-input set of the pythonfmu FMUs with the same statuses. The pythonfmu FMUs run in child processes
(tests/conftest.py ``run_case``)."""

from pathlib import Path

import pytest
from fmpy import read_model_description

from fracimp_fmu.cosim import load_system
from fracimp_fmu.fmi.standalone import build_model, build_standalone

ORCHESTRATION = Path(__file__).resolve().parents[1] / "orchestration"
SYSTEMS = sorted(ORCHESTRATION.glob("*.toml"))
PRODUCT = ("FractionalImpedance", "DobPowerAssist", "MotorPlant")


def _experiment_loops(out):
    """The experiments' loops beyond their system files: the felt impedance for every order of
    orchestration/felt_impedance.py (multisine push) and the fractional-q design of power_assist.py."""
    import sys

    from fracimp_fmu.cosim import Signal, save_system

    sys.path.insert(0, str(ORCHESTRATION))
    import felt_impedance
    import power_assist

    paths = []
    for r in felt_impedance.ORDERS:
        system = load_system(ORCHESTRATION / "felt_impedance.toml")
        system.stop_time = 0.5
        system.inputs["plant.F_h"] = Signal("multisine", {"amplitude": 1.0, "frequencies": [1.0, 7.0, 31.0],
                                                          "phases": [0.0, 1.0, 2.0]})
        system.instance("controller").parameters.update(r=r, K_d=felt_impedance.stiffness(r))
        paths.append(out / f"felt_impedance_r{r:g}.toml")
        save_system(system, paths[-1])
    system = load_system(ORCHESTRATION / "power_assist.toml")
    system.stop_time = 0.5
    system.instance("assist").parameters.update(power_assist.designs(system)["q=1.5"])
    paths.append(out / "power_assist_q1.5.toml")
    save_system(system, paths[-1])
    return paths


@pytest.fixture(scope="module")
def system_runs(fmus, case, tmp_path_factory):
    """Each system on both builds; each instance's standalone FMU is built with its parameters (--set)."""
    out = tmp_path_factory.mktemp("standalone_systems")
    built, systems = {}, {}
    for path in SYSTEMS + _experiment_loops(out):
        spec = {"path": str(path), "fmus": {}, "parameters": {}}
        for inst in load_system(path).instances:
            model = Path(inst.fmu).stem
            key = (model, tuple(sorted(inst.parameters.items())))
            if key not in built:
                built[key] = build_model(model, out / f"b{len(built)}", inst.parameters)
            spec["fmus"][inst.name] = str(built[key])
            settable = {v.name for v in read_model_description(str(built[key])).modelVariables
                        if v.causality == "parameter"}
            spec["parameters"][inst.name] = {k: v for k, v in inst.parameters.items() if k in settable}
        systems[path.stem] = spec
    result = case("case_standalone.py", {"systems": systems, "pythonfmu": {n: str(fmus[n]) for n in PRODUCT}})
    return result["systems"]


@pytest.mark.parametrize("system", [p.stem for p in SYSTEMS] + [
    "felt_impedance_r0", "felt_impedance_r0.5", "felt_impedance_r1", "power_assist_q1.5"])
def test_systems_run_the_same_on_standalone_and_pythonfmu_fmus(system_runs, system):
    """Bit for bit: the generated C keeps every operation of the Python cores in order."""
    table = system_runs[system]
    assert table
    for name, row in table.items():
        assert row["rows"] > 100 and row["same_times"], (name, row)
        assert row["scale"] > 0, (name, row)
        assert row["max_rel"] <= 1e-12, (name, row)
        assert row["bitwise"], (name, row)


# Loops with the tick grid changed at run time on standalone FMUs built without it: (label, system, instance,
# step of the instance, build parameters, parameters set at run time)
RUNTIME_GRID = (("impedance_loop", "impedance_loop", "controller", 5e-4, {"r": 1.0},
                 {"T_in": 2e-3, "rate_ratio": 4, "f_d": 150.0}),
                # a Grünwald-Letnikov memory sized at initialisation: L = 25 samples in 100 fast delays
                ("impedance_gl", "impedance_loop", "controller", 5e-4, {"method": "gl"},
                 {"f_low": 20.0, "T_in": 2e-3, "rate_ratio": 4, "f_d": 150.0, "r": 0.7}),
                ("power_assist", "power_assist", "assist", 1e-3, {}, {"T_in": 2e-3, "tau_q": 0.02}),
                ("power_assist_rate_ratio", "power_assist", "assist", 2.5e-4, {}, {"rate_ratio": 8}),
                # P_M's number of states chosen at initialisation: a spring added, and one dropped
                ("power_assist_spring", "power_assist", "assist", 5e-4, {}, {"K_m": 20.0, "r_m": 1.0}),
                ("power_assist_no_spring", "power_assist", "assist", 5e-4, {"K_m": 20.0, "r_m": 1.0},
                 {"r_m": 0.0}))


@pytest.fixture(scope="module")
def runtime_grid_runs(fmus, case, tmp_path_factory):
    """Each loop of :data:`RUNTIME_GRID` on the pythonfmu FMUs and on standalone FMUs given the grid only at
    run time (their modelDescription declares T_in settable)."""
    from fracimp_fmu.cosim import save_system

    out = tmp_path_factory.mktemp("standalone_grid")
    systems = {}
    for label, stem, name, step, build, runtime in RUNTIME_GRID:
        system = load_system(ORCHESTRATION / f"{stem}.toml")
        system.stop_time = 0.5
        inst = system.instance(name)
        inst.step = step
        inst.parameters.update(build, **runtime)
        path = out / f"{label}.toml"
        save_system(system, path)
        spec = {"path": str(path), "fmus": {}, "parameters": {}}
        for i in system.instances:
            model = Path(i.fmu).stem
            fmu = build_model(model, out / label / i.name, build if i.name == name else {})
            settable = {v.name for v in read_model_description(str(fmu)).modelVariables
                        if v.causality == "parameter"}
            assert i.name != name or set(runtime) <= settable, settable
            spec["fmus"][i.name] = str(fmu)
            spec["parameters"][i.name] = {k: v for k, v in i.parameters.items() if k in settable}
        systems[label] = spec
    result = case("case_standalone.py", {"systems": systems, "pythonfmu": {n: str(fmus[n]) for n in PRODUCT}})
    return result["systems"]


@pytest.mark.parametrize("system", [g[0] for g in RUNTIME_GRID])
def test_a_tick_grid_set_at_run_time_runs_as_the_pythonfmu_fmus(runtime_grid_runs, system):
    """T_in (and the impedance's rate_ratio) set at run time: the spring impedance bit for bit (derivative
    filter computed in C operation by operation), the DOB to 1e-12 relative (its matrix exponentials in C
    add in another order than numpy's matrix products); the DOB's P_M with a spring added or dropped at
    run time, and a Grünwald-Letnikov memory sized at run time, bit for bit too."""
    table = runtime_grid_runs[system]
    assert table
    for name, row in table.items():
        print(f"{system} {name}: max_rel {row['max_rel']:.3g}, bitwise {row['bitwise']}")
        assert row["rows"] > 100 and row["same_times"], (name, row)
        assert row["max_rel"] <= 1e-12, (name, row)
        if system in ("impedance_loop", "impedance_gl", "power_assist_spring", "power_assist_no_spring"):
            assert row["bitwise"], (name, row)


@pytest.fixture(scope="module")
def bad_input_runs(fmus, case, tmp_path_factory):
    """The pythonfmu FMUs' bad-input set (tests/test_fmu_bad_input.py) on both builds, one child each."""
    from test_fmu_bad_input import BAD_INPUT, PERCENT, SILENT

    standalone = {p.stem: str(p) for p in build_standalone(tmp_path_factory.mktemp("standalone_bad"))}
    cases = [{"name": name, "fmu": fmu, "actions": actions} for name, fmu, actions, _ in BAD_INPUT]
    cases += [PERCENT, *SILENT]
    return {kind: {c["name"]: c for c in case("case_actions.py", {"fmus": paths, "cases": cases})["cases"]}
            for kind, paths in (("pythonfmu", {n: str(fmus[n]) for n in PRODUCT}), ("standalone", standalone))}


def test_bad_input_set_gives_the_statuses_of_the_pythonfmu_fmus(bad_input_runs):
    """Data-driven: the statuses follow whatever the pythonfmu FMUs answer; every error is logged."""
    differ = []
    for name, ref in bad_input_runs["pythonfmu"].items():
        got = bad_input_runs["standalone"][name]
        want, have = [a["status"] for a in ref["actions"]], [a["status"] for a in got["actions"]]
        if want != have:
            differ.append(f"{name}: pythonfmu {want}, standalone {have}")
        for action in got["actions"]:
            if action["status"] == "Error":
                assert any(m["status"] == "Error" for m in action["log"]), (name, action)
    assert len(bad_input_runs["pythonfmu"]) > 80
    assert not differ, "\n".join(differ)


def test_messages_reach_printf_loggers_intact_and_errors_come_with_logging_off(bad_input_runs):
    """A '%' in a value reaches fmpy's printf-style logger as it is; with logging off the errors still come."""
    [action] = bad_input_runs["standalone"]["percent"]["actions"]
    assert action["status"] == "Error"
    assert any("method = '50% %s %d %n'" in m["message"] for m in action["log"]), action["log"]
    for fmu in PRODUCT:
        actions = bad_input_runs["standalone"][f"logging off: {fmu}"]["actions"]
        assert actions[0]["log"] == [] and all(m["status"] == "Error" for a in actions for m in a["log"])
        assert any(a["status"] == "Error" and a["log"] for a in actions), actions
