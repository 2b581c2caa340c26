"""Run a system in OSP libcosim (through libcosimpy): a second, independent master for cross-checks.

The system is exported with :func:`~fracimp_fmu.cosim.export.to_osp` (so only constant input signals
are allowed) and every recorded variable is observed at each step of its instance.
"""

import tempfile
import time

import numpy as np

from .export import to_osp
from .system import split_name

__all__ = ["run_libcosim"]


def run_libcosim(system, variables, stop_time=None, timing=None):
    """Simulate ``system`` in libcosim; ``{'inst.var': (times [s], values)}`` for each of ``variables``.

    A dict passed as ``timing`` receives ``stepping_s``, the wall time of ``simulate_until``.

    Times are libcosim's integer nanoseconds divided by 1e9. Requires the optional package libcosimpy.
    """
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    stop = system.stop_time if stop_time is None else stop_time
    with tempfile.TemporaryDirectory(prefix="fracimp-osp-") as d:
        to_osp(system, d)
        execution = CosimExecution.from_osp_config_file(d)
        observer = CosimObserver.create_time_series(buffer_size=max(1024, int(stop / min(i.step for i in system.instances)) + 16))
        execution.add_observer(observer)
        slaves = {}
        for name in variables:
            inst, var = split_name(name)
            index = execution.slave_index_from_instance_name(inst)
            refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
            slaves[name] = (index, refs[var])
            observer.start_time_series(index, refs[var], CosimVariableType.REAL)
        t0 = time.perf_counter()
        if not execution.simulate_until(round(stop * 1e9)):
            raise RuntimeError(f"libcosim failed before t = {stop!r} s")
        stepping_s = time.perf_counter() - t0
        base = min(i.step for i in system.instances)
        n_steps = int(round(stop / base)) + 2
        result = {name: _samples(observer, index, ref, n_steps) for name, (index, ref) in slaves.items()}
        del execution
    if timing is not None:
        timing["stepping_s"] = stepping_s
    return result


def _samples(observer, slave, ref, count):
    """All samples of a real variable, trimmed by the count libcosim returns.

    (libcosimpy's own ``time_series_real_samples`` trims by counting zero step numbers, which drops a
    real sample whenever step 0 is among them.)
    """
    from ctypes import POINTER, c_double, c_int, c_int64, c_size_t, c_uint32

    from libcosimpy._internal import libcosimc, wrap_function
    from libcosimpy.CosimObserver import CosimObserver

    get = wrap_function(lib=libcosimc(), funcname="cosim_observer_slave_get_real_samples",
                        argtypes=[POINTER(CosimObserver), c_int, c_uint32, c_int64, c_size_t,
                                  POINTER(c_double), POINTER(c_int64), POINTER(c_int64)],
                        restype=c_int64)
    values, steps, times = (c_double * count)(), (c_int64 * count)(), (c_int64 * count)()
    n = get(observer.ptr(), slave, ref, 0, count, values, steps, times)
    if n < 0:
        raise RuntimeError(f"libcosim returned no samples for slave {slave}, reference {ref}")
    return np.array(times[:n], dtype=float) / 1e9, np.array(values[:n])
