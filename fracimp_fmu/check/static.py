"""Static checks of an FMU file (nothing is loaded): validators, units, model structure, binary, GUID.

Rules (each finding names the variable or element):

* ``static.archive``: the zip archive is safe to unpack (:func:`fracimp_fmu.archive.problems`: no
  absolute or ``..`` paths, no symbolic links, no duplicate names, no member too large or inflating too
  much); nothing else is looked at in an archive that fails it;
* ``static.model-description``: the file is a zip with a readable FMI 2.0 co-simulation modelDescription
  (an FMI 3.0 Co-Simulation FMU gets the rules of :mod:`.fmi3` after the archive rule),
  of at most ``max_model_description`` bytes (parsed only then);
* ``static.fmpy-validate``: :func:`fmpy.validation.validate_fmu` (XML schema, names, ModelStructure,
  start values, causality/variability, units), one finding per problem;
* ``static.fmi2-schema``, ``static.fmi2-semantics``: the XSD and semantic checkers of
  fmu-manipulation-toolbox (``fmutool -check``), where installed;
* ``static.units``: every unit a Real uses is declared in ``UnitDefinitions``; a unit whose name is a
  product of SI units declares the matching ``BaseUnit`` exponents; a Real without a unit is a warning;
* ``static.model-structure``: ``Outputs`` lists exactly the outputs; ``InitialUnknowns`` lists every output
  and calculated parameter whose ``initial`` is ``approx`` or ``calculated``; dependencies are declared;
* ``static.binary``: a co-simulation binary for this platform is in the archive;
* ``static.guid``: GUID-shaped strings embedded in the binary include the modelDescription's GUID (a
  binary that embeds no GUID is not checked this way; ``fmi2Instantiate`` is, in :mod:`.dynamic`).
"""

import logging
import re
import threading
import xml.etree.ElementTree as ET
import zipfile

from ..archive import MAX_MODEL_DESCRIPTION
from .findings import Finding

__all__ = ["MAX_MODEL_DESCRIPTION", "check_static", "allowed_range", "initial_of"]

_ARCHIVE_SECTIONS = "FMI 2.0.4 §2.3, FMI 3.0 §2.5"
"""What an unsafe archive's findings cite: the archive is refused before its FMI version is read."""

"""Default limit of ``modelDescription.xml`` [bytes] (parsing costs about 0.2 s and 5 bytes of memory per
byte: a 300 MB file would cost a minute and 1.6 GB before any check ran)."""

_GUID = re.compile(rb"\{?[0-9A-Fa-f]{8}-[0-9A-Fa-f]{4}-[0-9A-Fa-f]{4}-[0-9A-Fa-f]{4}-[0-9A-Fa-f]{12}\}?")
_FMUTOOL_LOCK = threading.Lock()  # its checkers log through one process-wide logger


def initial_of(causality, variability, initial):
    """The effective ``initial`` of an FMI 2.0 variable (the standard's defaults when absent)."""
    if initial:
        return initial
    if causality in ("output", "local"):
        return "exact" if variability == "constant" else "calculated"
    if causality == "calculatedParameter":
        return "calculated"
    if causality in ("parameter", "input") or variability == "constant":
        return "exact"
    return ""


def check_static(path, platform_dir=None, max_model_description=MAX_MODEL_DESCRIPTION, limits=None):
    """Run the static rules on the FMU file ``path``; returns ``(findings, root)``.

    ``platform_dir`` is the ``binaries/`` folder to look in (default: fmpy's name of this platform);
    ``max_model_description`` the largest ``modelDescription.xml`` parsed [bytes]; ``limits`` the archive
    limits (:data:`fracimp_fmu.archive.LIMITS`, by name).

    ``root`` is the parsed ``modelDescription.xml`` (an ``ElementTree`` element), or ``None`` when the
    file is not an FMI 2.0 co-simulation FMU (the dynamic checks cannot run then).
    """
    from fmpy import platform, sharedLibraryExtension

    platform_dir = platform_dir or platform
    findings = []

    def add(rule, subject, outcome, message):
        findings.append(Finding(f"static.{rule}", subject, outcome, message))

    from ..archive import model_description_too_large, problems

    try:
        with zipfile.ZipFile(path) as z:
            unsafe = problems(z, **(limits or {}))
            for e in unsafe:  # the FMI version is not read from an unsafe archive: both standards' section
                findings.append(Finding("static.archive", e.member or "archive", "fail",
                                        f"{e}: refused, nothing unpacked", 0.0, _ARCHIVE_SECTIONS))
            if unsafe:
                return findings, None
            names = set(z.namelist())
            z.getinfo("modelDescription.xml")  # a missing one: KeyError, reported below as unreadable
            too_large = model_description_too_large(z, max_model_description)
            if too_large:
                add("model-description", "modelDescription.xml", "fail",
                    f"{too_large} (--max-model-description): not parsed")
                return findings, None
            with z.open("modelDescription.xml") as f:
                xml = f.read(max_model_description + 1)
            if len(xml) > max_model_description:  # a header that understates the size
                add("model-description", "modelDescription.xml", "fail",
                    f"modelDescription.xml unpacks to more than the limit of {max_model_description} bytes "
                    f"(--max-model-description): not parsed")
                return findings, None
            root = ET.fromstring(xml)
            cs = root.find("CoSimulation")
            lib_name = (f"binaries/{platform_dir}/{cs.get('modelIdentifier')}{sharedLibraryExtension}"
                        if cs is not None else None)
            binary = z.read(lib_name) if lib_name in names else None
    except (OSError, zipfile.BadZipFile, KeyError, ET.ParseError) as e:
        add("model-description", "modelDescription.xml", "fail", f"cannot read the FMU: {type(e).__name__}: {e}")
        return findings, None
    version = root.get("fmiVersion")
    if (version or "").startswith("3.") and cs is not None:
        from .fmi3 import SECTIONS3, check_static3

        def add3(rule, subject, outcome, message):
            findings.append(Finding(f"static.{rule}", subject, outcome, message, 0.0, SECTIONS3[f"static.{rule}"]))

        findings.append(Finding("static.archive", "archive", "pass", f"{len(names)} members, none unsafe to "
                                f"unpack", 0.0, SECTIONS3["static.binary"]))
        check_static3(path, root, names, add3)
        return findings, root
    if version != "2.0" or cs is None:
        findings.append(Finding("static.model-description", "modelDescription.xml", "fail",
                                f"fmiVersion = {version!r}, CoSimulation element "
                                f"{'present' if cs is not None else 'missing'}: only FMI 2.0 and 3.0 co-simulation "
                                f"FMUs are checked", 0.0,
                                "FMI 3.0 §2.4.1, §4" if (version or "").startswith("3.") else ""))
        return findings, None
    add("archive", "archive", "pass", f"{len(names)} members, none unsafe to unpack")
    add("model-description", "modelDescription.xml", "pass",
        f"FMI 2.0 co-simulation FMU {root.get('modelName')!r}, modelIdentifier {cs.get('modelIdentifier')!r}")

    _fmpy_validate(path, add)
    _fmutool(path, add)
    _units(root, add)
    _structure(root, add)
    if binary is None:
        add("binary", lib_name, "fail", f"the archive has no {lib_name} (binaries: "
            f"{', '.join(sorted(n for n in names if n.startswith('binaries/'))) or 'none'})")
    else:
        add("binary", lib_name, "pass", f"{len(binary)} bytes")
        _guid(root.get("guid"), binary, lib_name, add)
    return findings, root


def _fmpy_validate(path, add):
    from fmpy.validation import validate_fmu

    try:
        problems = validate_fmu(str(path))
    except Exception as e:  # fmpy itself failed on this file
        add("fmpy-validate", "modelDescription.xml", "fail", f"fmpy.validation.validate_fmu raised "
            f"{type(e).__name__}: {e}")
        return
    for p in problems:
        add("fmpy-validate", "modelDescription.xml", "fail", p)
    if not problems:
        add("fmpy-validate", "modelDescription.xml", "pass", "fmpy.validation.validate_fmu found no problem")


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(logging.ERROR)
        self.messages = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def _fmutool(path, add):
    try:
        from fmu_manipulation_toolbox.checker import OperationGenericCheck, OperationSemanticCheck
        from fmu_manipulation_toolbox.operations import FMU
    except ImportError:
        for rule in ("fmi2-schema", "fmi2-semantics"):
            add(rule, "modelDescription.xml", "skip", "fmu-manipulation-toolbox is not installed")
        return
    logger = logging.getLogger("fmu_manipulation_toolbox")
    with _FMUTOOL_LOCK:
        for rule, checker in (("fmi2-schema", OperationGenericCheck()), ("fmi2-semantics", OperationSemanticCheck())):
            handler = _Collect()
            logger.addHandler(handler)
            try:
                with FMU(str(path)) as fmu:
                    fmu.apply_operation(checker)
            except Exception as e:
                handler.messages.append(f"{type(e).__name__}: {e}")
            finally:
                logger.removeHandler(handler)
            # the closing summary lines repeat the count; keep the specific ones
            specific = [m for m in handler.messages if not m.startswith("This FMU does not validate")
                        and "semantic error(s) against" not in m]
            for m in specific or handler.messages:
                add(rule, "modelDescription.xml", "fail", f"fmu-manipulation-toolbox: {m}")
            if not handler.messages:
                add(rule, "modelDescription.xml", "pass", f"fmu-manipulation-toolbox: {checker!r}: no error")


def _units(root, add):
    from ..fmi.model_description import base_unit

    declared = {u.get("name"): u for u in root.findall("UnitDefinitions/Unit")}
    types = {t.get("name"): t.find("Real") for t in root.findall("TypeDefinitions/SimpleType")}
    failures = 0
    missing = []
    for sv in root.findall("ModelVariables/ScalarVariable"):
        real = sv.find("Real")
        if real is None:
            continue
        declared_type = types.get(real.get("declaredType")) if real.get("declaredType") else None
        unit = real.get("unit") or (declared_type.get("unit") if declared_type is not None else None)
        name = sv.get("name")
        if not unit:
            missing.append(name)
            continue
        if unit not in declared:
            add("units", name, "fail", f"unit {unit!r} is not declared in UnitDefinitions")
            failures += 1
    for name, u in declared.items():
        parsed = base_unit(name)
        if parsed is None:
            continue
        exps, factor = parsed
        bu = u.find("BaseUnit")
        if bu is None:
            if exps:
                add("units", f"unit {name}", "warn", f"no BaseUnit: expected SI exponents {exps}")
            continue
        got = {k: int(v) for k, v in bu.attrib.items() if k not in ("factor", "offset") and int(v)}
        got_factor = float(bu.get("factor", "1"))
        if got != exps or abs(got_factor - factor) > 1e-12 * abs(factor):
            add("units", f"unit {name}", "fail", f"BaseUnit exponents {got} factor {got_factor:g} do not match "
                f"{name!r} = {exps} factor {factor:g}")
            failures += 1
    for name in missing:
        add("units", name, "warn", "Real variable without a unit (not even '1' for a dimensionless quantity)")
    if not failures and not missing:
        add("units", "UnitDefinitions", "pass", f"every Real has a declared unit ({len(declared)} units, "
            f"base units consistent)")


def _structure(root, add):
    variables = root.findall("ModelVariables/ScalarVariable")
    info = {i + 1: (sv.get("name"), sv.get("causality", "local"), sv.get("variability", "continuous"),
                    sv.get("initial")) for i, sv in enumerate(variables)}
    structure = root.find("ModelStructure")
    if structure is None:
        add("model-structure", "ModelStructure", "fail", "no ModelStructure element")
        return
    failures = 0

    def fail(subject, message):
        nonlocal failures
        failures += 1
        add("model-structure", subject, "fail", message)

    outputs = {i for i, (_, c, _, _) in info.items() if c == "output"}
    listed = []
    for u in structure.findall("Outputs/Unknown"):
        i = int(u.get("index", "0"))
        listed.append(i)
        name = info.get(i, (f"index {i}",))[0]
        if i not in outputs:
            fail(name, f"Outputs lists index {i}, which is not an output")
        elif u.get("dependencies") is None:
            add("model-structure", name, "warn", "output declares no dependencies (it then depends on every "
                "input: a master must treat it as direct feedthrough)")
        for d in (u.get("dependencies") or "").split():
            if int(d) not in info:
                fail(name, f"dependency {d} is not a variable index")
    for i in sorted(outputs - set(listed)):
        fail(info[i][0], "output missing from ModelStructure/Outputs")
    required = {i for i, (_, c, v, ini) in info.items() if c in ("output", "calculatedParameter")
                and initial_of(c, v, ini) in ("approx", "calculated")}
    node = structure.find("InitialUnknowns")
    have = {int(u.get("index", "0")) for u in node.findall("Unknown")} if node is not None else set()
    if required and node is None:
        fail("InitialUnknowns", f"no InitialUnknowns element; it must list the variables with initial "
             f"calculated/approx: {', '.join(info[i][0] for i in sorted(required))}")
    else:
        for i in sorted(required - have):
            fail(info[i][0], "initial calculated/approx but missing from ModelStructure/InitialUnknowns")
    if not failures:
        add("model-structure", "ModelStructure", "pass", f"{len(listed)} outputs, {len(have)} initial unknowns")


def _guid(guid, binary, lib_name, add):
    found = sorted({m.decode().strip("{}").lower() for m in _GUID.findall(binary)})
    want = (guid or "").strip("{}").lower()
    if not found:
        add("guid", "guid", "skip", f"{lib_name} embeds no GUID string (fmi2Instantiate is checked dynamically)")
    elif want in found:
        add("guid", "guid", "pass", f"{lib_name} embeds the modelDescription's GUID {guid}")
    else:
        add("guid", "guid", "fail", f"modelDescription.xml has GUID {guid}, but {lib_name} embeds "
            f"{', '.join('{' + g + '}' for g in found)}: the XML and the binary do not belong together")


_NUMBER = r"[-+]?(?:inf|\d+(?:\.\d*)?(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?)"


def allowed_range(typed_attrib, description=""):
    """Bounds of a parameter: ``(lo, lo_closed, hi, hi_closed)``, ``None`` (and not closed) for a side
    that is unknown or infinite.

    From the FMI ``min``/``max`` attributes (closed), else from our own convention, an ``allowed: ...``
    note at the end of the description (``(0, inf)``, ``[0, 2)``, ``>= 1``; a side that is not a number,
    like ``f_high``, is unknown). Returns ``None`` when neither says anything.
    """
    lo = typed_attrib.get("min")
    hi = typed_attrib.get("max")
    if lo is not None or hi is not None:
        return (float(lo) if lo is not None else None, True, float(hi) if hi is not None else None, True)
    m = re.search(r"allowed:\s*(.+)$", description or "")
    if not m:
        return None
    text = m.group(1).strip()
    if text.lower() == "finite":
        return (None, False, None, False)
    m = re.fullmatch(r">=\s*(" + _NUMBER + r")", text)
    if m:
        return (float(m.group(1)), True, None, False)
    m = re.fullmatch(r"([\[(])\s*([^,]+?)\s*,\s*(.+?)\s*([\])])", text)
    if not m:
        return None

    def number(s):
        return float(s) if re.fullmatch(_NUMBER, s) else None

    lo, hi = number(m.group(2)), number(m.group(3))
    lo = None if lo == float("-inf") else lo
    hi = None if hi == float("inf") else hi
    return (lo, lo is not None and m.group(1) == "[", hi, hi is not None and m.group(4) == "]")
