"""The native loader of an FMU (``loader.c``): compiled at build time, it becomes the FMU's binary.

pythonfmu 0.7.0's binary does not link libpython, so a host that is not a Python program cannot load a
pythonfmu FMU (DESIGN.md §7). The build keeps pythonfmu's binary as
``binaries/linux64/<modelIdentifier>.pythonfmu.so`` and puts the loader in its place
(``<modelIdentifier>.so``): in a host without Python it loads the Python runtime recorded here (the
interpreter that runs the build: its libpython, home, and the ``sys.path`` entry holding numpy), then hands
every fmi2 call to pythonfmu's binary; it also returns ``fmi2Error`` from every call during which the FMU
logged an error (pythonfmu cannot), keeps one Python thread state per host thread, guards
instances after ``fmi2Fatal``, avoids pythonfmu's exit-time use-after-free, leaves the host's signal
handlers alone and loads pythonfmu's binary so that it cannot bind to another FMU's. See ``loader.c``.

It also calls a :class:`~.slave.CoreSlave`'s ``do_step``, ``set_real`` and ``get_real`` itself (its fast path,
found through :mod:`.fastpath`, whose source the build compiles into the loader), which saves pythonfmu's
per-call overhead (about 1.1-1.5 us per call).

On the host the recorded values can be overridden with ``FRACIMP_PYTHON_LIBRARY`` (libpython),
``FRACIMP_PYTHON_HOME`` (else ``PYTHONHOME`` if set) and ``FRACIMP_PYTHON_PATH`` (``:``-separated);
``FRACIMP_LOADER_FASTPATH=0`` turns the fast path off (every call then goes through pythonfmu).

The FMI 3.0 pythonfmu FMUs (``fracimp build --fmi-version 3``) get ``loader3.c`` the same way, in front of
pythonfmu3's binary (``binaries/x86_64-linux/<modelIdentifier>.pythonfmu3.so``); both share the runtime
loading, thread states and claims of ``loader_python.h``.

The C compiler is ``$CC`` if set (only that one), else ``gcc`` or ``cc``. Without one the FMU keeps
pythonfmu's plain binary and the build warns (:class:`LoaderWarning`) with what is lost.
"""

import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import warnings
from pathlib import Path

__all__ = ["LoaderWarning", "PLATFORM", "PLATFORM3", "WRAPPER_SUFFIX", "WRAPPER_SUFFIX3", "binary_entries",
           "compile_loader", "python_runtime"]

SOURCE = Path(__file__).with_name("loader.c")
SOURCE3 = Path(__file__).with_name("loader3.c")
SHARED = Path(__file__).with_name("loader_python.h")
FASTPATH = Path(__file__).with_name("fastpath.py")
PLATFORM = "linux64"
WRAPPER_SUFFIX = ".pythonfmu.so"
PLATFORM3 = "x86_64-linux"  # FMI 3.0's platform tuple
WRAPPER_SUFFIX3 = ".pythonfmu3.so"
# per FMI version: the binaries' folder, the suffix of pythonfmu's binary beside the loader, the loader's source
_LAYOUT = {2: (PLATFORM, WRAPPER_SUFFIX, SOURCE), 3: (PLATFORM3, WRAPPER_SUFFIX3, SOURCE3)}
LOST = ("hosts without Python (a C/C++ master, the FMU Compliance Checker, OMSimulator's command line) need "
        "LD_PRELOAD of libpython, PYTHONHOME and PYTHONPATH set by hand; errors are only logged (fmi2OK from "
        "setters, fmi2Discard from refused steps, no message with logging off); and there is no guard after "
        "fmi2Fatal, "
        "no fix of pythonfmu's exit-time use-after-free, no thread-state caching (pythonfmu makes and deletes a "
        "Python thread state on every call from a non-Python thread: 2-3x the cost per step measured here), "
        "and pythonfmu takes the host's SIGINT/SIGPIPE handlers")
_compiled = {}


class LoaderWarning(UserWarning):
    """The FMUs get pythonfmu's plain binary (no C compiler), or the loader's Python runtime is unusable."""


def python_runtime():
    """What the loader records of the Python that runs the build: ``{library, soname, home, program,
    path, version}`` (``path``: the ``sys.path`` entries holding numpy, ``os.pathsep``-separated)."""
    import numpy

    cfg = sysconfig.get_config_var
    soname, ldlib = cfg("INSTSONAME") or "", cfg("LDLIBRARY") or ""
    dirs = [d for d in (cfg("LIBDIR"), os.path.join(cfg("LIBDIR") or "", cfg("MULTIARCH") or ""), cfg("LIBPL")) if d]
    names = [n for n in (soname, ldlib) if n.endswith(".so") or ".so." in n]
    found = [os.path.join(d, n) for d in dirs for n in names if os.path.isfile(os.path.join(d, n))]
    library = os.path.realpath(found[0]) if found else (os.path.join(dirs[0], names[0]) if dirs and names else "")
    numpy_dir = os.path.dirname(os.path.dirname(os.path.abspath(numpy.__file__)))
    return {"library": library, "soname": soname if ".so" in soname else "", "home": sys.base_prefix,
            "program": sys.executable or "", "path": numpy_dir, "version": cfg("VERSION") or ""}


def _c_string(text):
    """A C string literal of ``text`` (UTF-8; every byte outside plain printable ASCII as an octal escape)."""
    out = []
    for b in text.encode("utf-8", "surrogateescape"):
        c = chr(b)
        out.append(c if 32 <= b < 127 and c not in '"\\?' else f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def _config_header(runtime):
    lines = ["/* written by fracimp_fmu.fmi.loader: the Python runtime recorded at FMU build time, and fastpath.py */"]
    for key in ("library", "soname", "home", "program", "path", "version"):
        lines.append(f"#define FRACIMP_PYTHON_{key.upper()} {_c_string(runtime[key])}")
    lines.append(f"#define FRACIMP_FASTPATH_SOURCE {_c_string(FASTPATH.read_text())}")
    return "\n".join(lines) + "\n"


def _compiler():
    if "CC" in os.environ:
        return shutil.which(os.environ["CC"]), os.environ["CC"]
    return shutil.which("gcc") or shutil.which("cc"), "gcc"


def compile_loader(fmi_version=2):
    """The loader binary for this machine's Python (bytes), or None without a usable C compiler (with a
    :class:`LoaderWarning` saying what the FMUs lose). Compiled once per process and configuration."""
    if not sys.platform.startswith("linux"):
        return None
    source = _LAYOUT[fmi_version][2]
    cc, asked = _compiler()
    runtime = python_runtime()
    header = _config_header(runtime)
    key = hashlib.sha256(f"{cc}\0{header}".encode() + source.read_bytes() + SHARED.read_bytes()).hexdigest()
    if key in _compiled:
        return _compiled[key]
    blob = None
    if cc is None:
        warnings.warn(f"no C compiler ({asked} not found): the FMUs get pythonfmu's plain binary; {LOST}",
                      LoaderWarning, stacklevel=3)
    else:
        with tempfile.TemporaryDirectory(prefix="fracimp_loader_") as tmp:
            tmp = Path(tmp)
            (tmp / "fracimp_loader_config.h").write_text(header)
            out = tmp / "loader.so"
            cmd = [cc, "-O2", "-Wall", "-fPIC", "-shared", "-fvisibility=hidden", "-Wl,-Bsymbolic",
                   f"-I{tmp}", str(source), "-o", str(out), "-ldl", "-lpthread"]
            done = subprocess.run(cmd, capture_output=True, text=True)
            if done.returncode == 0:
                blob = out.read_bytes()
            else:
                warnings.warn(f"compiling the FMU loader with {cc} failed ({done.stderr.strip()[-600:]}): the FMUs "
                              f"get pythonfmu's plain binary; {LOST}", LoaderWarning, stacklevel=3)
    if blob is not None and not os.path.isfile(runtime["library"]):
        warnings.warn(f"this Python has no shared libpython ({runtime['library'] or 'none found'}): the FMUs "
                      f"run in Python hosts; a host without Python needs FRACIMP_PYTHON_LIBRARY", LoaderWarning,
                      stacklevel=3)
    _compiled[key] = blob
    return blob


def binary_entries(filename, data, fmi_version=2):
    """The archive entries for the archive member ``filename`` (contents ``data``) of a pythonfmu FMU:
    pythonfmu's Linux binary ``binaries/linux64/<id>.so`` becomes ``<id>.pythonfmu.so`` next to the
    loader as ``<id>.so`` (``fmi_version`` 3: pythonfmu3's ``binaries/x86_64-linux/<id>.so`` becomes
    ``<id>.pythonfmu3.so``); every other member (and every member without a compiler) is kept as it is."""
    platform, suffix, _ = _LAYOUT[fmi_version]
    parts = filename.split("/")
    if len(parts) != 3 or parts[:2] != ["binaries", platform] or not parts[2].endswith(".so") \
            or parts[2].endswith(suffix):
        return [(filename, data)]
    loader = compile_loader(fmi_version)
    if loader is None:
        return [(filename, data)]
    return [(filename[: -len(".so")] + suffix, data), (filename, loader)]
