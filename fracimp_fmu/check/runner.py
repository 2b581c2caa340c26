"""Run every check on a list of FMUs: static rules here, dynamic groups in child processes, in parallel.

Per FMU: the static rules (:mod:`.static`); the ``basic`` group (exports, call sequence, feedthrough)
first, because an FMU that cannot be instantiated makes every other dynamic check meaningless; then the
other groups of :func:`.cases.groups` side by side, at most ``workers`` child processes at a time; then
the cross-check comparison (:mod:`.crosscheck`) in this process. The FMU is unpacked with
:func:`fracimp_fmu.archive.extract_fmu`, only after ``static.archive`` passed.

Profiles: by default a case beyond the standard (:data:`.cases.BEYOND`: the FMU need not detect what the
importer must not do) that fails is a warning; ``strict=True`` makes it a failure.
"""

import os
import shutil
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from ..archive import ArchiveError, extract_fmu
from .cases import groups, static_skips
from .crosscheck import compare, find_reference
from .dynamic import run_group
from .findings import Finding, FmuReport
from .static import MAX_MODEL_DESCRIPTION, check_static

__all__ = ["check_fmu", "check_fmus"]


def check_fmus(paths, reference=None, *, workers=None, timeout=180.0, call_timeout=5.0, strict=False,
               max_model_description=MAX_MODEL_DESCRIPTION, progress=None):
    """Check FMI 2.0 and FMI 3.0 co-simulation FMUs; returns one :class:`~.findings.FmuReport` per path, in order.

    Parameters
    ----------
    paths : list of str or Path
        The ``.fmu`` files.
    reference : str or Path, optional
        A folder with reference results in the FMI Cross-Check layout (:mod:`.crosscheck`).
    workers : int, optional
        Child processes at a time (default: the number of CPUs).
    timeout : float
        Seconds one child process may run before it is killed (its case is then a failure).
    call_timeout : float
        Seconds one FMI call may take: a call still running then fails its case as hung, and the check
        goes on with the next case in a new child process.
    strict : bool
        Fail (instead of warn) the cases beyond the standard (:data:`.cases.BEYOND`).
    max_model_description : int
        The largest ``modelDescription.xml`` parsed [bytes]; a larger one fails ``static.model-description``.
    progress : callable, optional
        Called with a line of text as each FMU's stages finish.
    """
    workers = int(workers or os.cpu_count() or 1)
    if workers < 1:
        raise ValueError(f"workers = {workers!r} must be >= 1")
    for name, value in (("timeout", timeout), ("call_timeout", call_timeout),
                        ("max_model_description", max_model_description)):
        if not value > 0:
            raise ValueError(f"{name} = {value!r} must be > 0")
    options = {"timeout": timeout, "call_timeout": call_timeout, "strict": strict,
               "max_model_description": max_model_description}
    say = progress or (lambda line: None)
    lock = threading.Lock()

    def tell(line):
        with lock:
            say(line)

    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="check-group") as pool, \
            ThreadPoolExecutor(max_workers=max(1, len(paths)), thread_name_prefix="check-fmu") as fmus:
        futures = [fmus.submit(_check_one, Path(p), reference, pool, tell, **options) for p in paths]
        return [f.result() for f in futures]


def check_fmu(path, reference=None, **options):
    """Check one FMU; returns its :class:`~.findings.FmuReport` (options as :func:`check_fmus`)."""
    return check_fmus([path], reference, **options)[0]


def _findings(rows, strict):
    out = []
    for case, found, seconds in rows:
        share = seconds / max(1, len(found))
        for f in found:
            outcome, message = f["outcome"], f["message"]
            if outcome == "fail" and case.get("beyond") and not strict:
                outcome, message = "warn", f"{message} (not a failure: {case['beyond']}; fails under --strict)"
            out.append((Finding(f["rule"], f["subject"], outcome, message, share, f.get("section", "")),
                        f.get("data")))
    return out


def _judged(rows, ref):
    """The findings of a group's ``rows`` (:func:`_findings`); the cross-check run's data compared with
    the reference ``ref`` here."""
    out = []
    for f, data in rows:
        if data is None:
            out.append(f)
            continue
        t = time.perf_counter()
        found = compare(data, ref.reference(), ref.options()["StopTime"])
        for g in found:
            g.seconds = f.seconds / max(1, len(found)) + (time.perf_counter() - t) / len(found)
        out += found
    return out


# The static rules run one FMU at a time: fmpy's validator (lxml) parses the FMI schema, and libxml2's
# lazy set-up of its built-in schema types is not thread safe: two first parses at once failed every FMU
# in CI ("Internal error: xmlSchemaPValAttrNodeValue, the given type is not a built-in type").
_STATIC_LOCK = threading.Lock()


def _check_one(path, reference, pool, tell, *, timeout, call_timeout, strict, max_model_description):
    t0 = time.perf_counter()
    report = FmuReport(str(path))
    with _STATIC_LOCK:
        static, root = check_static(path, max_model_description=max_model_description)
    report.findings += static
    if root is None:
        report.seconds = time.perf_counter() - t0
        return report
    report.model = root.get("modelName") or path.stem
    tell(f"{path.name}: static checks done ({len(static)} findings)")
    fmi3 = root.get("fmiVersion", "").startswith("3.")
    ref = None
    if reference is not None:
        ref = find_reference(reference, report.model, "3.0" if fmi3 else "2.0")
        if ref is None:
            report.findings.append(Finding("crosscheck", report.model, "skip",
                                           f"no {report.model}_ref.csv with {report.model}_ref.opt below {reference}"))
    if fmi3:
        _check_fmi3(path, root, ref, report, pool, tell, timeout=timeout, call_timeout=call_timeout, strict=strict)
        report.seconds = time.perf_counter() - t0
        return report
    if any(f.rule == "static.binary" and f.outcome == "fail" for f in static):
        report.findings.append(Finding("dynamic", "binary", "skip", "no binary for this platform: nothing to run"))
        report.seconds = time.perf_counter() - t0
        return report
    unzipdir = Path(tempfile.mkdtemp(prefix=f"fracimp_check_{report.model}_"))
    try:
        try:
            extract_fmu(path, unzipdir)
        except ArchiveError as e:  # a member larger than its header says: found only while unpacking
            report.findings.append(Finding("static.archive", e.member or "archive", "fail", str(e)))
            report.seconds = time.perf_counter() - t0
            return report
        todo = groups(root, ref)
        run = {"timeout": timeout, "call_timeout": call_timeout}
        basic = _findings(run_group(path, unzipdir, todo.pop("basic"), **run), strict)
        report.findings += [f for f, _ in basic]
        tell(f"{path.name}: call sequence done")
        if any(f.subject == "fmi2Instantiate" and f.outcome == "fail" for f, _ in basic):
            for name, cases in todo.items():
                report.findings.append(Finding(f"dynamic.{name}" if name != "crosscheck" else "crosscheck",
                                               "fmi2Instantiate", "skip",
                                               "not run: fmi2Instantiate fails (see dynamic.call-sequence)"))
        else:
            futures = {name: pool.submit(run_group, path, unzipdir, cases, **run)
                       for name, cases in todo.items()}
            for name, fut in futures.items():
                report.findings += _judged(_findings(fut.result(), strict), ref)
                tell(f"{path.name}: {name} done")
            report.findings += [Finding(**s) for s in static_skips(root)]
    finally:
        shutil.rmtree(unzipdir, ignore_errors=True)
    report.seconds = time.perf_counter() - t0
    return report


def _check_fmi3(path, root, ref, report, pool, tell, *, timeout, call_timeout, strict):
    """The dynamic rules of an FMI 3.0 Co-Simulation FMU (:mod:`.fmi3`), when its binary is there: the call
    sequence first, then the groups of :func:`.fmi3.groups3` side by side in ``pool``, as for FMI 2.0."""
    from .fmi3 import check_dynamic3, groups3

    if any(f.rule == "static.binary" and f.outcome == "fail" for f in report.findings):
        report.findings.append(Finding("dynamic", "binary", "skip", "no binary for this platform: nothing to run"))
        return
    unzipdir = Path(tempfile.mkdtemp(prefix=f"fracimp_check_{report.model}_"))
    try:
        try:
            extract_fmu(path, unzipdir)
        except ArchiveError as e:
            report.findings.append(Finding("static.archive", e.member or "archive", "fail", str(e)))
            return
        sequence = check_dynamic3(unzipdir, root, timeout, call_timeout)
        report.findings += sequence
        tell(f"{path.name}: call sequence done")
        todo, skips = groups3(root, ref)
        if any(f.outcome == "fail" and f.subject in ("binary", "fmi3InstantiateCoSimulation", "process", "fmi3DoStep")
               for f in sequence):
            report.findings += [Finding(cases[0]["rule"], "fmi3InstantiateCoSimulation", "skip",
                                        "not run: the call sequence fails (see dynamic.call-sequence)",
                                        section=cases[0].get("section", ""))
                                for name, (_, cases) in todo.items() if name != "exports"]
            todo = {"exports": todo["exports"]}  # needs no instance: what the binary lacks, said
        run = {"timeout": timeout, "call_timeout": call_timeout}
        futures = {name: pool.submit(run_group, path, unzipdir, cases, probe=probe, **run)
                   for name, (probe, cases) in todo.items()}
        for name, fut in futures.items():
            report.findings += _judged(_findings(fut.result(), strict), ref)
            tell(f"{path.name}: {name} done")
        report.findings += [Finding(**s) for s in skips]
    finally:
        shutil.rmtree(unzipdir, ignore_errors=True)
