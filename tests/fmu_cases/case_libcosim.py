"""A controller FMU and the plant FMU in a closed loop, run by libcosim (libcosimpy) or by an fmpy loop
with libcosim's semantics and time arithmetic.

libcosim's fixed-step algorithm: in initialisation it iterates (set inputs from the connections, read
outputs) once per slave, exits initialisation, transfers; then every step runs all slaves from ``t``
over ``h`` (they read the inputs transferred after the previous step: Jacobi) and transfers their new
outputs. Time is integer nanoseconds: a slave gets ``t = n*h_ns / 1e9`` and ``dt = t_(n+1) - t_n``.

Args: mode ("libcosim" or "fmpy"), controller and plant FMU paths, their parameters, the plant's
constant human force F_h, step_ns, n. Result: per step (after it) the controller's F_m and the plant's
x and v, and the step times [ns] libcosim reports.
"""

import harness

a = harness.args()
ctrl_path, plant_path = a["controller"], a["plant"]
md_c, dir_c = harness.load(ctrl_path)
md_p, dir_p = harness.load(plant_path)
vr_c = {v.name: v for v in md_c.modelVariables}
vr_p = {v.name: v for v in md_p.modelVariables}
step_ns, n = a["step_ns"], a["n"]
plant_inputs = {"F_h": a["F_h"]}


def typed(vars_, params):
    return [(vars_[k].valueReference, vars_[k].type, v) for k, v in params.items()]


if a["mode"] == "libcosim":
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_step_size(step_size=step_ns)
    ic = execution.add_local_slave(CosimLocalSlave(fmu_path=ctrl_path, instance_name="controller"))
    ip = execution.add_local_slave(CosimLocalSlave(fmu_path=plant_path, instance_name="plant"))
    for index, vars_, params in ((ic, vr_c, a["controller_params"]), (ip, vr_p, {**a["plant_params"], **plant_inputs})):
        for vr, kind, value in typed(vars_, params):
            ok = {"Real": execution.real_initial_value, "Integer": execution.integer_initial_value,
                  "String": execution.string_initial_value}[kind](index, vr, value)
            assert ok, (kind, vr, value)
    assert execution.connect_real_variables(ic, vr_c["F_m"].valueReference, ip, vr_p["F_m"].valueReference) == 0
    assert execution.connect_real_variables(ip, vr_p["x"].valueReference, ic, vr_c["x"].valueReference) == 0
    observer = CosimObserver.create_time_series()
    execution.add_observer(observer)
    probes = {"F_m": (ic, vr_c["F_m"].valueReference), "x": (ip, vr_p["x"].valueReference),
              "v": (ip, vr_p["v"].valueReference)}
    for index, vr in probes.values():
        assert observer.start_time_series(index, vr, CosimVariableType.REAL)
    ok = execution.step(n)
    out = {"ok": ok}
    for name, (index, vr) in probes.items():
        times, steps, values = observer.time_series_real_samples(index, vr, from_step=1, sample_count=n)
        out[name] = list(values)
        out["steps"], out["times_ns"] = list(steps), list(times)
    harness.emit(out)
else:
    log = harness.Log()
    ctrl = harness.Instance(md_c, dir_c, "controller", log)
    plant = harness.Instance(md_p, dir_p, "plant", log)
    for inst, params in ((ctrl, a["controller_params"]), (plant, {**a["plant_params"], **plant_inputs})):
        assert inst.call("setupExperiment", startTime=0.0)[0] == 0
        assert inst.call("enterInitializationMode")[0] == 0
        assert inst.set(**params) == 0

    def transfer():
        f_m, (x,) = ctrl.get("F_m")[0], plant.get("x")
        plant.set(F_m=f_m)
        ctrl.set(x=x)

    for _ in range(2):  # libcosim: one initialisation iteration per slave
        transfer()
    for inst in (ctrl, plant):
        assert inst.call("exitInitializationMode")[0] == 0
    transfer()
    out = {"F_m": [], "x": [], "v": [], "status": 0}
    for k in range(n):
        t = (k * step_ns) / 1e9
        dt = ((k + 1) * step_ns) / 1e9 - t
        out["status"] = max(out["status"], ctrl.step(t, dt), plant.step(t, dt))
        transfer()
        out["F_m"].append(ctrl.get("F_m")[0])
        x, v = plant.get("x", "v")
        out["x"].append(x)
        out["v"].append(v)
    out["log"] = log.take()
    harness.emit(out)
