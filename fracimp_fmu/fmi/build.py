"""Build the FMUs: pythonfmu's builder, then the bundle, the completed modelDescription and the GUID.

``build_fmus(out)`` builds ``FractionalImpedance.fmu``, ``DobPowerAssist.fmu`` and ``MotorPlant.fmu`` from
the entry scripts in ``fmus/``. For each script:

1. load its slave class (a :class:`~.slave.CoreSlave` subclass) and bundle the modules it needs under a
   unique name (:mod:`.bundle`);
2. let pythonfmu 0.7.0 build the FMU from the renamed entry script and the bundled package;
3. rewrite the archive: the completed ``modelDescription.xml`` (:mod:`.model_description`) with a GUID
   derived from the bundle hash, pythonfmu's runtime moved inside the bundle (``<bundle>/_pythonfmu``,
   so no FMU provides or uses a process-wide ``pythonfmu`` module), and the filter coefficients the
   default parameters use (``resources/<bundle>.coefficients.json``, also shown by the calculated
   parameter ``filter_coefficients``), and the native loader as the Linux binary, pythonfmu's beside it
   (:mod:`.loader`: the FMU then also runs in hosts that are not Python programs).

Fits happen here, at build time: the core with the FMU's start values is built once, and every fit it
used that is not in the shipped table (:mod:`fracimp_fmu.fractional.cache`) is baked into the bundle
(``data/baked_fits.json``), so an instance with the start values never fits. ``starts`` (``fracimp build
--set MODEL.NAME=VALUE``, :mod:`.overrides`) changes the start values (:mod:`.baked`). Other parameters
set in a host (a new band, order, ``r``, fractional ``q``) are looked up in the user's fit cache, else
fitted at start-up by the fast fit (numpy only) and cached for the next process.
"""

import contextlib
import importlib.util
import inspect
import json
import os
import sys
import tempfile
import time
import warnings
import zipfile
from pathlib import Path

from .. import __version__
from .adapter import CoreAdapter
from .bundle import PACKAGE_DIR, make_bundle, pythonfmu_runtime_files
from .loader import PLATFORM, binary_entries
from .model_description import complete_model_description
from .slave import filters_json

__all__ = ["DEFAULT_OUT", "FMU_NAMES", "SCRIPTS_DIR", "RuntimeImportWarning", "build_fmu", "build_fmus",
           "load_slave_class"]

FMU_NAMES = ("FractionalImpedance", "DobPowerAssist", "MotorPlant")
SCRIPTS_DIR = PACKAGE_DIR.parent / "fmus"
DEFAULT_OUT = SCRIPTS_DIR / "dist"
_PYTHONFMU_OPTIONS = {
    "needsExecutionTool": False,
    "canHandleVariableCommunicationStepSize": True,
    "canGetAndSetFMUstate": True,
    "canSerializeFMUstate": True,
}


class RuntimeImportWarning(UserWarning):
    """A bundled module imports more than numpy and pythonfmu when the FMU loads."""


@contextlib.contextmanager
def _isolated_imports(*prefixes):
    """Undo what pythonfmu's import-based build leaves behind: ``sys.path`` entries, the modules whose
    names start with ``prefixes`` (the bundle and the entry script), bytecode files."""
    path, dont_write = list(sys.path), sys.dont_write_bytecode
    sys.dont_write_bytecode = True
    try:
        yield
    finally:
        sys.path[:] = path
        for name in [m for m in sys.modules if m.startswith(prefixes)]:
            del sys.modules[name]
        sys.dont_write_bytecode = dont_write


def load_slave_class(script):
    """The slave class (a :class:`~.slave.CoreSlave` or, FMI 3.0, :class:`~.slave3.CoreSlave3` subclass) an
    entry script defines (imported under a private module name)."""
    script = Path(script)
    name = f"_fracimp_entry_{script.stem}"
    spec = importlib.util.spec_from_file_location(name, script)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    finally:
        del sys.modules[name]
    found = [c for c in vars(module).values()
             if inspect.isclass(c) and issubclass(c, CoreAdapter) and c.__module__ == name]
    if len(found) != 1:
        raise RuntimeError(f"{script} must define exactly one CoreSlave subclass, found {len(found)}")
    return found[0]


def _default_core(slave):
    """The core with the slave's start values, or None for a plant; and the keys of the fits it used (fits
    happen here, at build time)."""
    from ..fractional import cache

    names = [s.name for s in slave.variables()]
    if "filter_coefficients" not in names:
        return None, []
    with cache.recording() as keys:
        core = slave.core(**{p.name: p.default for p in slave.core.PARAMETERS})
    return core, keys


def _baked_fits(keys):
    """The fits to bake into the bundle (``{path in the package: bytes}``): every fit the core used that is
    not in the shipped table, so an instance with the FMU's start values never fits."""
    from ..fractional import cache

    table = cache.baked_table(keys)
    if table is None:
        return {}
    return {str(cache.BAKED_PATH.relative_to(PACKAGE_DIR)): (json.dumps(table, indent=1) + "\n").encode()}


def _baked_script(script, slave, starts, tmp):
    """A copy of the entry script whose slave's core has the start values ``starts`` (:mod:`.baked`)."""
    source = Path(script).read_text()
    source += ("\n\n# Start values baked in by `fracimp build --set`.\n"
               "from fracimp_fmu.fmi.baked import with_starts  # noqa: E402\n\n"
               f"{slave.__name__}.core = with_starts({slave.__name__}.core, {starts!r})\n")
    baked = Path(tmp) / "entry" / Path(script).name
    baked.parent.mkdir(parents=True, exist_ok=True)
    baked.write_text(source)
    return baked


def bundled(script, starts, tmp, runtime=None):
    """The slave class of an entry script (with the start values ``starts`` baked in, in ``tmp``), its
    bundle (:func:`.bundle.make_bundle`; ``runtime``: the pythonfmu runtime files it carries) and the JSON
    of the filter coefficients its default core uses (None for a plant); warns (:class:`RuntimeImportWarning`)
    if the FMU needs more than numpy when it loads."""
    if starts:
        script = _baked_script(script, load_slave_class(script), starts, tmp)
    slave = load_slave_class(script)
    model = slave.__name__
    core, keys = _default_core(slave)
    coefficients = None if core is None else filters_json(core)
    bundle = make_bundle(script, model, Path(tmp) / "src", extra_files=_baked_fits(keys), runtime=runtime)
    if bundle.import_time:
        needs = "; ".join(f"{k} (imported by {', '.join(v)})" for k, v in bundle.import_time.items())
        warnings.warn(f"{model}.fmu will not run with numpy only: it needs {needs} when it loads; "
                      f"import these inside the functions that need them", RuntimeImportWarning,
                      stacklevel=3)
    return slave, bundle, coefficients


def vendor_facts(bundle):
    """The build facts the modelDescription records (``Build`` of the fracimp-fmu annotation)."""
    return {"package": bundle.name, "entryModule": bundle.script_module, "sha256": bundle.digest,
            "fracimpVersion": __version__, "importTimeNeeds": " ".join(["numpy", *bundle.import_time]),
            "onDemandNeeds": " ".join(bundle.on_demand)}


def write_fmu(final, write):
    """``write(path)`` into ``<final>.part``, then renamed to ``final``: no half-written FMU is left."""
    partial = final.with_suffix(".fmu.part")
    try:
        write(partial)
        os.replace(partial, final)
    finally:
        partial.unlink(missing_ok=True)
    return final


def build_fmu(script, out_dir=DEFAULT_OUT, starts=None):
    """Build one FMU from an entry script into ``out_dir``; returns the path of ``<Model>.fmu``.

    ``starts`` (``{parameter: value}``, checked by :func:`.overrides.parse_overrides`) become the start
    values of the FMU's parameters, and every fit they need is baked into the FMU.
    """
    from pythonfmu import FmuBuilder

    script = Path(script).resolve()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"fracimp_build_{script.stem}_") as tmp:
        slave, bundle, coefficients = bundled(script, starts, tmp)
        with _isolated_imports(bundle.name, bundle.script_module):
            raw = FmuBuilder.build_FMU(bundle.script, dest=Path(tmp) / "raw", project_files=[bundle.package_dir],
                                       **_PYTHONFMU_OPTIONS)
        return write_fmu(out_dir / f"{slave.__name__}.fmu", lambda part: _rewrite_archive(
            raw, part, slave, bundle.guid, vendor_facts(bundle), bundle.name, coefficients, starts or {}))


def _rewrite_archive(raw, dest, slave, guid, vendor, package, coefficients, starts):
    with zipfile.ZipFile(raw) as src, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if item.filename.startswith("resources/pythonfmu/"):
                continue  # moved into the bundle: see below
            if item.filename.startswith("binaries/") and not item.filename.startswith(f"binaries/{PLATFORM}/"):
                continue  # pythonfmu's other platforms' binaries: untested, without the loader (README)
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = complete_model_description(data, slave, guid, vendor)
            for name, blob in binary_entries(item.filename, data):  # the native loader (.loader)
                dst.writestr(name, blob)
        write_resources(dst, package, "pythonfmu", pythonfmu_runtime_files(), coefficients, starts)


def write_resources(dst, package, distribution, runtime_files, coefficients, starts):
    """Into the archive ``dst``: the runtime part of pythonfmu (``distribution``: its ``runtime_files``, its
    licence, an ``__init__`` of our own) as ``resources/<package>/_<distribution>/`` (moved inside the bundle,
    so that no FMU provides or uses a process-wide module), and the filter coefficients the start values use
    (``coefficients``: JSON text or None; ``starts``: the baked start values)."""
    runtime = f"resources/{package}/_{distribution}/"
    dst.writestr(runtime + "__init__.py",
                 f'"""The runtime part of {distribution} (MIT licence), bundled so that this FMU shares no '
                 f'module."""\n')
    for f in runtime_files:
        dst.write(f, runtime + f.name)
    licence = _pythonfmu_licence(distribution)
    if licence:
        dst.writestr(runtime + "LICENSE", licence)
    if coefficients is not None:
        dst.writestr(f"resources/{package}.coefficients.json",
                     json.dumps({"parameters": starts or "defaults", "filters": json.loads(coefficients)}, indent=1))


def _pythonfmu_licence(distribution):
    from importlib import metadata

    try:
        files = metadata.files(distribution) or []
    except metadata.PackageNotFoundError:
        return None
    for f in files:
        if f.name.upper().startswith(("LICENSE", "LICENCE")):
            return f.read_text()
    return None


def build_fmus(out_dir=DEFAULT_OUT, names=FMU_NAMES, scripts_dir=SCRIPTS_DIR, progress=None, starts=None,
               fmi_version=2):
    """Build the named FMUs from ``scripts_dir/<name>.py``; returns their paths.

    ``progress`` (callable taking a line of text) reports each FMU and its build time; ``starts``
    (``{model: {parameter: value}}``, :func:`.overrides.parse_overrides`) are baked start values;
    ``fmi_version`` 3: the FMI 3.0 FMUs (:mod:`.build3`), their cross-check files in the FMI 3.0 layout.
    """
    from .build3 import build_fmu3

    build = build_fmu3 if fmi_version == 3 else build_fmu
    starts = starts or {}
    paths = []
    for name in names:
        script = Path(scripts_dir) / f"{name}.py"
        if not script.is_file():
            raise FileNotFoundError(f"no entry script {script} (the FMU entry scripts live in fmus/)")
        t = time.perf_counter()
        paths.append(build(script, out_dir, starts.get(name)))
        if progress:
            baked = ", ".join(f"{k}={v!r}" for k, v in starts.get(name, {}).items())
            progress(f"built {paths[-1]} in {time.perf_counter() - t:.1f} s" + (f" (baked: {baked})" if baked else ""))
    # FMI Cross-Check artefacts (reference results of the library cores): see .crosscheck
    from .crosscheck import write_crosscheck

    for folder in write_crosscheck(paths, out_dir, scripts_dir, starts=starts, fmi_version=fmi_version):
        if progress:
            progress(f"wrote cross-check files {folder}")
    return paths


def add_arguments(parser):
    """Options of ``fracimp build`` (also ``python -m fracimp_fmu.fmi.build``)."""
    parser.add_argument("--out", default=str(DEFAULT_OUT), metavar="DIR",
                        help=f"where to write the FMUs (default: {DEFAULT_OUT})")
    parser.add_argument("--set", action="append", default=[], metavar="MODEL.NAME=VALUE", dest="set",
                        help="start value of a parameter, baked into the FMU with every fit it needs, so the "
                             "FMU starts without fitting (repeatable; e.g. --set FractionalImpedance.r=0.8)")
    parser.add_argument("--standalone", action="store_true",
                        help="build the FMUs as generated C (no Python inside; see README: Standalone FMUs)")
    parser.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, dest="fmi_version",
                        help="FMI version of the FMUs (default 2; 3: FMI 3.0 Co-Simulation, built with pythonfmu3 "
                             "or with --standalone as C; see README: FMI 3.0 FMUs)")
    parser.add_argument("--clocks", action="store_true",
                        help="with --standalone --fmi-version 3: the controllers declare their input and output "
                             "rates as clocks and have Event Mode (they still tick by themselves in importers "
                             "that do not use Event Mode)")
    parser.add_argument("names", nargs="*", default=list(FMU_NAMES), metavar="FMU",
                        help=f"which FMUs (default: all of {', '.join(FMU_NAMES)})")


def run(args):
    """Build the FMUs ``args`` asks for, one line per FMU; raises ValueError for an unknown name or a bad
    ``--set``."""
    from .overrides import parse_overrides

    standalone, version = args.standalone, args.fmi_version
    if args.clocks and version == 3 and not standalone:
        raise ValueError("--clocks needs --standalone: the FMI 3.0 pythonfmu FMUs are built with pythonfmu3 0.3.4, "
                         "which implements no clocks (fracimp build --standalone --fmi-version 3 --clocks)")
    if args.clocks and not (standalone and version == 3):
        raise ValueError("--clocks needs --standalone --fmi-version 3 (FMI 2.0 has no clocks)")
    unknown = sorted(set(args.names) - set(FMU_NAMES))
    if unknown:
        raise ValueError(f"unknown FMU {', '.join(unknown)}: choose from {', '.join(FMU_NAMES)}")
    starts = parse_overrides(args.set)  # checked (and fitted) before any FMU is built
    not_built = sorted(set(starts) - set(args.names))
    if not_built:
        raise ValueError(f"--set {not_built[0]}.*: {not_built[0]} is not among the FMUs to build "
                         f"({', '.join(args.names)})")
    if standalone:
        from .standalone import build_standalone

        build_standalone(args.out, args.names, starts, progress=print, fmi_version=version, clocks=args.clocks)
        return 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeImportWarning)
        build_fmus(args.out, names=args.names, progress=print, starts=starts, fmi_version=version)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(prog="python -m fracimp_fmu.fmi.build", description=__doc__.splitlines()[0])
    add_arguments(parser)
    try:
        sys.exit(run(parser.parse_args()))
    except ValueError as e:
        sys.exit(f"error: {e}")
