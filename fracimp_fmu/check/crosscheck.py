"""Compare an FMU's simulation with reference results in the FMI Cross-Check layout.

A reference for model ``M`` is ``M_ref.csv`` (time and the reference outputs), ``M_ref.opt`` (``StartTime``,
``StopTime``, ``StepSize``, ``RelTol``) and optionally ``M_in.csv`` (input signals), anywhere below the
``--reference`` folder (e.g. the cross-check tree ``fmus/2.0/cs/<platform>/<tool>/<version>/M/``, for an
FMI 3.0 FMU ``fmus/3.0/cs/<platform tuple>/...``, preferred to another version's files of the same model). The
FMU is simulated with fmpy in a child process (:mod:`.dynamic`, kind ``simulate``) at ``StepSize`` and
every reference output is judged as :func:`fmpy.util.validate_result` does: the result must stay inside a
band around the reference (:func:`fmpy.util.validate_signal`: 10 % of the signal's range, 20 samples wide).
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .findings import Finding

__all__ = ["Reference", "find_reference", "compare"]


@dataclass
class Reference:
    """The cross-check files of one model."""

    name: str
    ref_csv: Path
    ref_opt: Path
    in_csv: Path | None = None

    def options(self):
        from fmpy.util import read_ref_opt_file

        return read_ref_opt_file(str(self.ref_opt))

    def reference(self):
        from fmpy.util import read_csv

        return read_csv(str(self.ref_csv))

    def simulation(self):
        """The arguments of the child's ``simulate`` case (JSON-able)."""
        from fmpy.util import read_csv

        opts = self.options()
        ref = self.reference()
        spec = {"start_time": opts["StartTime"], "stop_time": opts["StopTime"], "step_size": opts["StepSize"],
                "outputs": list(ref.dtype.names[1:]), "input": None}
        if self.in_csv is not None:
            table = read_csv(str(self.in_csv))
            names = list(table.dtype.names[1:])
            spec["input"] = {"names": names, "rows": [[float(r[0]), *map(float, list(r)[1:])] for r in table]}
        return spec


def find_reference(directory, model, fmi_version=None):
    """The :class:`Reference` of ``model`` below ``directory``, or None.

    Prefers ``<directory>/.../<model>/<model>_ref.csv`` (the cross-check layout) over a loose file, and
    with ``fmi_version`` (``"2.0"``, ``"3.0"``) one below ``fmus/<fmi_version>/`` over another version's.
    """
    def rank(p):
        parts = p.relative_to(directory).parts
        other = fmi_version is not None and "fmus" in parts and fmi_version not in parts
        return p.parent.name != model, other, str(p)

    found = sorted(Path(directory).rglob(f"{model}_ref.csv"), key=rank)
    for ref_csv in found:
        opt = ref_csv.with_name(f"{model}_ref.opt")
        if opt.is_file():
            inp = ref_csv.with_name(f"{model}_in.csv")
            return Reference(model, ref_csv, opt, inp if inp.is_file() else None)
    return None


def compare(data, reference, stop_time=None):
    """Findings for a simulated result ``data`` (``{name: list}`` incl. ``time``) against ``reference``.

    Parameters
    ----------
    data : dict
        The simulation result by column, ``time`` first.
    reference : numpy structured array
        As :func:`fmpy.util.read_csv` returns it (``time`` first).
    stop_time : float, optional
        The run must reach it.
    """
    from fmpy.util import validate_signal

    t = np.asarray(data["time"], dtype=float)
    t_ref = np.array(reference[reference.dtype.names[0]], dtype=float)
    findings = []
    if t.size < 2 or (stop_time is not None and t[-1] < stop_time - 1e-9 * max(1.0, abs(stop_time))):
        return [Finding("crosscheck", "time", "fail", f"the run has {t.size} samples and ends at "
                        f"{t[-1] if t.size else float('nan'):g} s, short of StopTime {stop_time:g} s")]
    for name in reference.dtype.names[1:]:
        if name not in data:
            findings.append(Finding("crosscheck", name, "fail", "the FMU has no such variable (in the reference)"))
            continue
        y = np.asarray(data[name], dtype=float)
        y_ref = np.array(reference[name], dtype=float)
        _, _, _, out = validate_signal(t=t, y=y, t_ref=t_ref.copy(), y_ref=y_ref)
        at = np.interp(t, t_ref, y_ref)
        scale = max(float(np.max(np.abs(y_ref))), 1e-300)
        dev = float(np.max(np.abs(y - at)) / scale)
        k = int(np.argmax(np.abs(y - at)))
        if np.any(out):
            i = int(np.argmax(out))
            findings.append(Finding("crosscheck", name, "fail", f"{int(np.sum(out))} of {out.size} samples "
                                    f"outside the tolerance band (first at t = {t[i]:g} s: {y[i]!r} vs "
                                    f"reference {at[i]!r}); largest deviation {dev:.3g} of max |ref| at "
                                    f"t = {t[k]:g} s"))
        else:
            findings.append(Finding("crosscheck", name, "pass", f"{out.size} samples inside the tolerance band; "
                                    f"largest deviation {dev:.3g} of max |ref|"))
    return findings
