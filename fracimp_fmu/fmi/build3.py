"""Build the FMI 3.0 pythonfmu FMUs (``fracimp build --fmi-version 3``): variant A, built with pythonfmu3.

Co-Simulation without clocks (``hasEventMode="false"``): the FMI 2.0 pythonfmu FMUs' variables, tick
contract, FMU state and errors, from the same entry scripts (``fmus/``) and the same logic
(:class:`~.adapter.CoreAdapter`, FMI 3.0 layer :mod:`.slave3`). For each script, :func:`build_fmu3`

1. writes the FMI 3.0 entry script: the entry class's core and settings on :class:`~.slave3.CoreSlave3`
   (:func:`entry_script3`; ``--set`` start values baked in as for FMI 2.0);
2. bundles it under a unique name (:mod:`.bundle`), with pythonfmu3's runtime inside the bundle
   (``<bundle>/_pythonfmu3``) and the fits the start values need;
3. lets pythonfmu3 0.3.4 build the FMU, then rewrites the archive: the modelDescription of
   :mod:`.model_description3` (the instantiation token derived from the bundle hash), pythonfmu3's binary
   ``binaries/x86_64-linux/<id>.pythonfmu3.so`` behind the loader (``loader3.c``, which every call goes
   through: hosts without Python, checked arguments, statuses; without a C compiler the build refuses),
   pythonfmu3's C++ sources left out (they cannot build this FMU without the loader; FMI 3.0 would want a
   buildDescription for them), the filter coefficients as for FMI 2.0.

pythonfmu3 0.3.4 implements no clocks: the clocked build (variant B) is the standalone one (``fracimp build
--standalone --fmi-version 3 --clocks``).
"""

import json
import tempfile
import zipfile
from pathlib import Path

from .build import DEFAULT_OUT, _isolated_imports, bundled, load_slave_class, vendor_facts, write_fmu, write_resources
from .bundle import PACKAGE
from .loader import PLATFORM3, binary_entries, compile_loader
from .model_description3 import complete_model_description3

__all__ = ["build_fmu3", "entry_script3", "pythonfmu3_runtime_files"]

# What an FMI 3.0 entry class takes over from the FMI 2.0 one (CoreAdapter's class attributes).
_SETTINGS = ("core", "step_size", "stop_time", "initial_dependencies")
_CLASS_NAMES = {"__module__", "__qualname__", "__doc__", "__firstlineno__", "__static_attributes__",
                "__abstractmethods__", "_abc_impl"}  # set by Python (and abc, pythonfmu's base is an ABC)
_PYTHONFMU3_RUNTIME = ("_version.py", "cosimulation.py", "default_experiment.py", "enums.py",
                       "fmi3slave.py", "logmsg.py", "modelexchange.py", "unit.py", "variable_types.py",
                       "variables.py")


def pythonfmu3_runtime_files():
    """The pure-Python runtime files of the installed pythonfmu3 (what an FMU needs of it)."""
    import pythonfmu3

    here = Path(pythonfmu3.__file__).parent
    return [here / name for name in _PYTHONFMU3_RUNTIME]


def entry_script3(slave):
    """The FMI 3.0 entry script (text) of the FMI 2.0 entry class ``slave``: its core and settings on
    :class:`~.slave3.CoreSlave3`. An entry class that defines more than the settings is refused."""
    extra = sorted(set(vars(slave)) - set(_SETTINGS) - _CLASS_NAMES)
    if extra:
        raise ValueError(f"{slave.__name__}: the FMI 3.0 build takes over {', '.join(_SETTINGS)} of an entry class, "
                         f"not {', '.join(extra)}")
    core = slave.core
    if core.__module__.split(".")[0] != PACKAGE:
        raise ValueError(f"{slave.__name__}.core is {core.__module__}.{core.__qualname__}, not in {PACKAGE}")
    settings = "".join(f"    {name} = {getattr(slave, name)!r}\n" for name in _SETTINGS[1:])
    return (f'"""FMU entry script, FMI 3.0: written by fracimp build --fmi-version 3 from {slave.__name__}'
            f'.py."""\n\n'
            f"from {core.__module__} import {core.__qualname__} as Core\n"
            f"from {PACKAGE}.fmi.slave3 import CoreSlave3, Fmi3Slave\n\n\n"
            f"class {slave.__name__}(CoreSlave3, Fmi3Slave):\n"
            f"    {json.dumps(slave.model_description_text())}\n\n"
            f"    core = Core\n{settings}")


def build_fmu3(script, out_dir=DEFAULT_OUT, starts=None):
    """Build the FMI 3.0 FMU of one entry script into ``out_dir``; returns the path of ``<Model>.fmu``.

    ``starts`` as for :func:`~.build.build_fmu`. Raises RuntimeError without a C compiler (the FMU would
    get pythonfmu3's binary alone, which aborts the host on a bad call).
    """
    from pythonfmu3 import FmuBuilder

    if compile_loader(3) is None:
        raise RuntimeError("the FMI 3.0 pythonfmu FMUs need their loader (loader3.c) and so a C compiler "
                           "($CC, gcc or cc); the standalone FMI 3.0 build needs none at build time")
    script = Path(script).resolve()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"fracimp_build3_{script.stem}_") as tmp:
        entry = Path(tmp) / "fmi3" / script.name
        entry.parent.mkdir()
        entry.write_text(entry_script3(load_slave_class(script)))
        slave, bundle, coefficients = bundled(entry, starts, tmp, runtime=pythonfmu3_runtime_files())
        with _isolated_imports(bundle.name, bundle.script_module):
            raw = FmuBuilder.build_FMU(bundle.script, dest=Path(tmp) / "raw", project_files=[bundle.package_dir])
        vendor = {"kind": "pythonfmu3", **vendor_facts(bundle)}
        return write_fmu(out_dir / f"{slave.__name__}.fmu", lambda part: _rewrite_archive3(
            raw, part, slave, bundle.guid, vendor, bundle.name, coefficients, starts or {}))


def _rewrite_archive3(raw, dest, slave, token, vendor, package, coefficients, starts):
    with zipfile.ZipFile(raw) as src, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            name = item.filename
            if name.startswith(("resources/pythonfmu3/", "sources/")) or item.is_dir():
                continue  # the runtime moves into the bundle (below); the C++ sources are left out
            if name.startswith("binaries/") and not name.startswith(f"binaries/{PLATFORM3}/"):
                continue  # pythonfmu3's other platforms' binaries: untested, without the loader
            data = src.read(item)
            if name == "modelDescription.xml":
                data = complete_model_description3(data, slave, token, vendor)
            for entry, blob in binary_entries(name, data, fmi_version=3):
                dst.writestr(entry, blob)
        write_resources(dst, package, "pythonfmu3", pythonfmu3_runtime_files(), coefficients, starts)
