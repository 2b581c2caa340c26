"""FMI Cross-Check artefacts for our FMUs: reference results computed by the library cores, not the FMUs.

For each FMU the build writes, in the layout of the FMI Cross-Check repository
(``<out>/cross-check/fmus/2.0/cs/<platform>/fracimp-fmu/<version>/<Model>/``; for the FMI 3.0 builds
``fmus/3.0/cs/<platform tuple>/...``, the same files):

* ``<Model>.fmu`` (a copy), ``<Model>_in.csv`` (the input signals: smooth sums of sines, sampled on the
  communication grid, so that any importer's linear interpolation hands the FMU exactly these values at
  the communication points), ``<Model>_ref.csv`` (``time`` and every Real output), ``<Model>_ref.opt``
  (``StartTime``, ``StopTime``, ``StepSize``, ``RelTol``) and ``ReadMe.txt``.

The reference outputs come from the core of ``fracimp_fmu.control`` with the FMU's start values, stepped
over the same communication points with the same input samples (DESIGN.md §5: a controller's outputs
after ``doStep(t, h)`` are those of its last internal tick). ``fracimp check --reference <out>/cross-check``
and other tools (``fmpy.cross_check``) then compare the FMU with them.
"""

import math
import shutil
from pathlib import Path

import numpy as np

from .. import __version__
from ..control.core import MultirateCore
from .build import load_slave_class

__all__ = ["STOP_TIME", "reference_run", "write_crosscheck"]

STOP_TIME = 0.2  # [s]
REL_TOL = 1e-4
_AMPLITUDE = {"m": 2e-3, "m/s": 0.05, "N": 1.0}  # by unit, else 1.0
_FREQUENCIES = (3.0, 11.0, 29.0)  # [Hz]


def _signal(j, unit, t):
    amp = _AMPLITUDE.get(unit, 1.0)
    return amp * sum(np.sin(2 * math.pi * f * t + j + k) for k, f in enumerate(_FREQUENCIES)) / len(_FREQUENCIES)


def reference_run(slave, stop_time=STOP_TIME):
    """The cross-check run of an FMU's slave class by its core: ``(inputs, reference, step)``.

    ``inputs`` and ``reference`` are numpy structured arrays with a ``time`` column (as
    :func:`fmpy.util.read_csv` returns them), ``step`` is the communication step [s]
    (the FMU's ``DefaultExperiment`` step).
    """
    core_cls = slave.core
    step = slave.default_step()
    n = int(round(stop_time / step))
    t = np.arange(n + 1) * step
    in_names = [p.name for p in core_cls.INPUTS]
    u = np.stack([_signal(j, p.unit, t) for j, p in enumerate(core_cls.INPUTS)], axis=1) if in_names else \
        np.zeros((n + 1, 0))
    multirate = isinstance(core_cls, type) and issubclass(core_cls, MultirateCore)
    start = {p.name: p.default for p in core_cls.PARAMETERS}  # the FMU's start values (baked ones too)
    core = core_cls(**start, t0=0.0) if multirate else core_cls(**start)
    out_names = [p.name for p in core_cls.OUTPUTS]
    rows = [core.output_values()]
    for k in range(n):
        if multirate:
            core.step(t[k], step, u[k])
        else:
            core.step(step, *u[k])
        rows.append(core.output_values())
    inputs = np.array([tuple(r) for r in np.column_stack([t, u])],
                      dtype=[("time", float)] + [(name, float) for name in in_names])
    reference = np.array([(tk, *r) for tk, r in zip(t, rows)],
                         dtype=[("time", float)] + [(name, float) for name in out_names])
    return inputs, reference, step


def _write_csv(path, table):
    names = table.dtype.names
    with open(path, "w") as f:
        f.write(",".join(f'"{n}"' for n in names) + "\n")
        for row in table:
            f.write(",".join(repr(float(v)) for v in row) + "\n")


def write_crosscheck(fmus, out_dir, scripts_dir=None, platform=None, starts=None, fmi_version=2):
    """Write the cross-check folders of the built ``fmus`` (paths of ``<Model>.fmu``) under
    ``out_dir/cross-check``; returns the model folders.

    ``scripts_dir`` holds the entry scripts ``<Model>.py`` (default: the package's ``fmus/``); ``starts``
    (``{model: {parameter: value}}``) are the start values baked into the FMUs (``fracimp build --set``);
    ``fmi_version`` (2 or 3) the FMUs' FMI version, which picks the layout's version folder and the
    ``platform`` folder (default: the binaries' folder, ``standalone.PLATFORM``).
    """
    from .standalone import PLATFORM

    if fmi_version not in PLATFORM:
        raise ValueError(f"fmi_version = {fmi_version!r}: choose 2 or 3")
    from .baked import with_starts

    from .build import SCRIPTS_DIR

    scripts_dir = Path(scripts_dir or SCRIPTS_DIR)
    base = (Path(out_dir) / "cross-check" / "fmus" / f"{fmi_version}.0" / "cs" / (platform or PLATFORM[fmi_version])
            / "fracimp-fmu" / __version__)
    folders = []
    for fmu in map(Path, fmus):
        model = fmu.stem
        slave = load_slave_class(scripts_dir / f"{model}.py")
        if (starts or {}).get(model):
            slave.core = with_starts(slave.core, starts[model])
        inputs, reference, step = reference_run(slave)
        folder = base / model
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(fmu, folder / fmu.name)
        if len(inputs.dtype.names) > 1:
            _write_csv(folder / f"{model}_in.csv", inputs)
        _write_csv(folder / f"{model}_ref.csv", reference)
        (folder / f"{model}_ref.opt").write_text(f"StartTime, 0.0\nStopTime, {STOP_TIME!r}\nStepSize, {step!r}\n"
                                                 f"RelTol, {REL_TOL!r}\n")
        (folder / "ReadMe.txt").write_text(
            f"{model} {__version__} (fracimp-fmu). Reference results computed by the library core "
            f"(fracimp_fmu.control) with the FMU's start values, stepped at StepSize = {step!r} s with the "
            f"inputs of {model}_in.csv at each communication point. Outputs after a step are those of the "
            f"FMU's last internal tick (no direct feedthrough)"
            + (" in Co-Simulation without Event Mode (eventModeUsed = false: an FMU with clocks ticks them "
               "itself)" if fmi_version == 3 else "") + ".\n")
        folders.append(folder)
    return folders
