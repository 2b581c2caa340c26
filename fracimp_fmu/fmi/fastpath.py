"""How the FMU's native loader (``loader.c``) finds the slave object behind an instance, for its fast path.

pythonfmu 0.7.0's binary reaches a slave's hooks through ``PyObject_CallMethod`` with a format string (a
bound method and an argument tuple built per call) and then scans the log queue with three attribute
names built per call: about 1.1-1.5 us per fmi2DoStep/SetReal/GetReal measured here, as much as a plant
step costs in Python. The loader calls those three hooks itself, one vectorcall each, on the objects
:func:`take` hands it, and forwards the log queue's messages; pythonfmu's binary keeps everything else.
While the instance steps, the loader keeps the inputs and outputs in C and makes one Python call per
step, the fused ``fast_step(t, h, inputs) -> outputs``: fmi2SetReal of inputs and fmi2GetReal then cost
no Python at all.

pythonfmu does not say which Python object an ``fmi2Instantiate`` (or ``fmi2Reset``, which builds a new
one) created, so the loader asks: :func:`begin` on its thread just before the call, :func:`take` just
after; a :class:`~.slave.CoreSlave` built in between on that thread :func:`offer`\\ s itself. One
registry serves every FMU of the process (each FMU bundles its own copy of this module, and the loader
runs one more, compiled in at build time, so that it can open a claim before pythonfmu has imported any
bundle): it lives in ``sys.modules`` under :data:`NAME`, which carries the protocol version (a change of
the registry's layout, ``claims.box``, needs a new NAME).

The FMI 3.0 loader (``loader3.c``) claims the same way around pythonfmu3's ``fmi3InstantiateCoSimulation``
and ``fmi3Reset``, only to find the slave (:class:`~.slave3.CoreSlave3`, through ``do_step.__self__``) and
hand it the start time pythonfmu3 drops; it has no fast path.
"""

import sys
import threading
import types

__all__ = ["NAME", "begin", "offer", "take"]

NAME = "_fracimp_loader_fastpath_v1"


def _registry():
    module = sys.modules.get(NAME)
    if module is None:
        module = types.ModuleType(NAME, "fracimp-fmu: slaves offered to the FMU loader's fast path "
                                        "(fracimp_fmu.fmi.fastpath)")
        module.claims = threading.local()
        module = sys.modules.setdefault(NAME, module)
    return module


def begin():
    """Start a claim on this thread (the loader, before pythonfmu's fmi2Instantiate or fmi2Reset)."""
    _registry().claims.box = []


def take():
    """End this thread's claim: for the one slave offered since :func:`begin` (else None: no slave, more than
    one, or no claim open) ``(do_step, set_real, get_real, log_queue, fast_step, fast_sync, input_vrs,
    output_vrs, input_min, input_max)``: its plain hooks, its fused ones (:meth:`~.slave.CoreSlave.fast_step`,
    :meth:`~.slave.CoreSlave.fast_sync`; None for a slave without them), the value references of the
    inputs and outputs they take and give, in their order, and the inputs' allowed ranges (a value outside
    goes to the slave's ``set_real``, which refuses it)."""
    claims = _registry().claims
    box = getattr(claims, "box", None)
    claims.box = None
    if not box or len(box) != 1:
        return None
    slave = box[0]
    fused = getattr(slave, "fast_step", None), getattr(slave, "fast_sync", None)
    vrs = slave.fast_value_references() if None not in fused else ((), (), (), ())
    return (slave.do_step, slave.set_real, slave.get_real, slave.log_queue, *fused, *vrs)


def offer(slave):
    """Called by a slave at the end of its construction; kept only while a claim is open on this thread."""
    box = getattr(_registry().claims, "box", None)
    if box is not None:
        box.append(slave)
