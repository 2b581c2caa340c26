"""A short run of the FMUs in fmpy or libcosimpy that ends the process normally: its exit status is the
result (tests/test_fmu_loader.py runs it many times). Unlike the other cases it does not use
``harness.load``, which works around pythonfmu's exit-time use-after-free itself: here the FMU must.

usage: case_exit.py fmpy|libcosim CONTROLLER_FMU PLANT_FMU [OTHER_FMU ...]
fmpy: every FMU instantiated, initialised, stepped 20 times (0.5 ms), terminated and freed.
libcosim: controller and plant in a closed loop (F_m, x), 20 steps of 0.5 ms on libcosim's worker threads.
Prints "steps done" and the last plant position.
"""

import sys
import tempfile

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

mode, paths = sys.argv[1], sys.argv[2:]
if mode == "fmpy":
    tmp = tempfile.TemporaryDirectory(prefix="case_exit_")
    for n, path in enumerate(paths):
        md = read_model_description(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, unzipdir=f"{tmp.name}/{n}"),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="exit-check")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
        outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
        for k in range(20):
            fmu.setReal(inputs, [1e-3 * (k + 1)] * len(inputs))
            fmu.doStep(currentCommunicationPoint=k * 5e-4, communicationStepSize=5e-4)
            last = fmu.getReal(outputs)
        fmu.terminate()
        fmu.freeInstance()
    print("steps done", last[0], flush=True)
elif mode == "libcosim":
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    ctrl, plant = paths[:2]
    vr_c = {v.name: v.valueReference for v in read_model_description(ctrl).modelVariables}
    vr_p = {v.name: v.valueReference for v in read_model_description(plant).modelVariables}
    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_step_size(step_size=500_000)
    ic = execution.add_local_slave(CosimLocalSlave(fmu_path=ctrl, instance_name="controller"))
    ip = execution.add_local_slave(CosimLocalSlave(fmu_path=plant, instance_name="plant"))
    assert execution.real_initial_value(ip, vr_p["F_h"], 1.0)
    assert execution.connect_real_variables(ic, vr_c["F_m"], ip, vr_p["F_m"]) == 0
    assert execution.connect_real_variables(ip, vr_p["x"], ic, vr_c["x"]) == 0
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    assert execution.step(20)
    print("steps done", observer.last_real_values(ip, [vr_p["x"]])[0], flush=True)
else:
    sys.exit(f"unknown mode {mode}")
