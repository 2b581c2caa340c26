"""What an FMU carries of ``fracimp_fmu``: the import closure of its entry script, under a unique name.

One interpreter and one ``sys.modules`` serve every pythonfmu FMU of a process (DESIGN.md §7), so each
FMU gets its own copy of the modules it needs, renamed ``fracimp_fmu_<Model>_<hash>`` (the package uses
only relative imports, so the copy works under any name), its own entry-script module name
``<Model>_<hash>``, and its own copy of pythonfmu's runtime (``<bundle>/_pythonfmu``). The hash covers
everything bundled, so two different FMUs never share code or module-level state. The closure also says
which bundled modules need more than numpy, pythonfmu and the standard library, at import time (the FMU
then does not run with numpy only: the build warns) or only inside a function (e.g. scipy for a new fit).
"""

import ast
import hashlib
import re
import shutil
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Bundle", "BundleError", "Closure", "import_closure", "make_bundle", "pythonfmu_runtime_files"]

PACKAGE = "fracimp_fmu"
PACKAGE_DIR = Path(__file__).resolve().parents[1]
# Importable at FMU run time besides the standard library.
RUNTIME_ALLOWED = {"numpy", "pythonfmu", "pythonfmu3"}
_PYTHONFMU_RUNTIME = ("_version.py", "default_experiment.py", "enums.py", "fmi2slave.py", "logmsg.py",
                      "variables.py")


class BundleError(RuntimeError):
    """The entry script or the package cannot be bundled as they are."""


@dataclass(frozen=True)
class Bundle:
    """A bundled package written to disk: its unique name, the generated entry script, the files."""

    name: str
    script_module: str
    script: Path
    package_dir: Path
    files: tuple
    digest: str
    import_time: dict
    on_demand: dict

    @property
    def guid(self):
        """The FMU's GUID: derived from the digest, so the same bundle always gets the same one."""
        return "{" + str(uuid.UUID(hex=self.digest[:32])) + "}"


def _module_file(parts):
    """Path of module ``fracimp_fmu.<parts>`` in the source tree (``__init__.py`` for a package) or None."""
    base = PACKAGE_DIR.joinpath(*parts)
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    return None


def _resolve(path, node):
    """Module parts (below the package) an ``ImportFrom`` node of a package file refers to, or None."""
    here = list(path.relative_to(PACKAGE_DIR).parts[:-1])  # the package the file belongs to
    if node.level == 0:
        if node.module and (node.module == PACKAGE or node.module.startswith(PACKAGE + ".")):
            raise BundleError(f"{path}:{node.lineno}: absolute import of {node.module}; the package must use "
                              f"relative imports so that a renamed copy works inside an FMU")
        return None
    if node.level - 1 > len(here):
        return None
    base = here[: len(here) - (node.level - 1)]
    return base + (node.module.split(".") if node.module else [])


def _top_level_imports(tree):
    """Import nodes executed at import time (module level, incl. if/with blocks and try bodies)."""
    found = []

    def visit(body):
        for node in body:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                found.append(node)
            elif isinstance(node, ast.Try):
                visit(node.body)  # the handlers are fallbacks: an ImportError there is intended
                visit(node.orelse)
                visit(node.finalbody)
            elif isinstance(node, (ast.If, ast.With)):
                visit(node.body)
                visit(getattr(node, "orelse", []))

    visit(tree.body)
    return found


def _external(node):
    if isinstance(node, ast.Import):
        return {alias.name.split(".")[0] for alias in node.names}
    return {node.module.split(".")[0]} if node.level == 0 and node.module else set()


def _allowed(name):
    return name in RUNTIME_ALLOWED or name in sys.stdlib_module_names or name == "__future__"


@dataclass(frozen=True)
class Closure:
    """What an entry script needs of the package.

    ``files``: every module reachable by imports, also those inside functions (they may run);
    ``import_time``: ``{external name: [files]}`` of the modules imported when the FMU loads, beyond
    numpy, pythonfmu and the standard library (must be empty for an FMU that runs with numpy only);
    ``on_demand``: the same for imports inside functions (e.g. scipy for a new fit).
    """

    files: tuple
    import_time: dict
    on_demand: dict


def import_closure(entry_tree):
    """The :class:`Closure` of an entry script (package ``__init__`` files included).

    Only ``from fracimp_fmu[.x] import ...`` is allowed in the entry script.
    """
    roots = []
    for node in ast.walk(entry_tree):
        if isinstance(node, ast.Import) and any(a.name.split(".")[0] == PACKAGE for a in node.names):
            raise BundleError(f"entry script line {node.lineno}: use 'from {PACKAGE}... import ...'")
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                and node.module.split(".")[0] == PACKAGE:
            parts = node.module.split(".")[1:]
            roots += [parts] + [parts + [a.name] for a in node.names]
    eager = _walk(roots, eager=True)
    every = _walk(roots, eager=False)

    def externals(files, eager_only):
        out = {}
        for path in files:
            tree = ast.parse(path.read_text(), str(path))
            nodes = _top_level_imports(tree) if eager_only else [
                n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]
            for node in nodes:
                for name in _external(node):
                    if not _allowed(name):
                        out.setdefault(name, set()).add(str(path.relative_to(PACKAGE_DIR.parent)))
        return {k: sorted(v) for k, v in sorted(out.items())}

    import_time = externals(eager, True)
    on_demand = {k: v for k, v in externals(every, False).items() if k not in import_time}
    return Closure(tuple(sorted(every)), import_time, on_demand)


def _walk(roots, eager):
    """Package files reached from ``roots`` (module parts); ``eager``: module-level imports only."""
    todo = [list(r) for r in roots]
    files = set()
    while todo:
        parts = todo.pop()
        for depth in range(len(parts) + 1):  # every package on the way is imported too
            path = _module_file(parts[:depth])
            if path is None:
                if depth < len(parts):
                    break
                continue
            if path in files:
                continue
            files.add(path)
            tree = ast.parse(path.read_text(), str(path))
            nodes = _top_level_imports(tree) if eager else list(ast.walk(tree))
            for node in nodes:
                if isinstance(node, ast.ImportFrom):
                    target = _resolve(path, node)
                    if target is not None:
                        todo.append(target)
                        todo.extend(target + [a.name] for a in node.names)
    return sorted(files)


def _data_files(py_files):
    """Non-Python files next to the bundled modules (and in their plain data sub-folders)."""
    out = set()
    for d in {f.parent for f in py_files}:
        for f in d.rglob("*"):
            rel_dirs = f.relative_to(d).parts[:-1]
            if not f.is_file() or f.suffix in (".py", ".pyc") or "__pycache__" in f.parts:
                continue
            if any((d.joinpath(*rel_dirs[: i + 1]) / "__init__.py").exists() for i in range(len(rel_dirs))):
                continue  # belongs to a sub-package, bundled only if that package is
            out.add(f)
    return sorted(out)


def pythonfmu_runtime_files():
    """The pure-Python runtime files of the installed pythonfmu (what an FMU needs of it)."""
    import pythonfmu

    here = Path(pythonfmu.__file__).parent
    return [here / name for name in _PYTHONFMU_RUNTIME]


def _rewrite_entry(source, bundle_name):
    out = re.sub(rf"^(\s*from\s+){PACKAGE}(?=[.\s])", rf"\g<1>{bundle_name}", source, flags=re.M)
    # first of all (after the docstring): the bundle held in memory, so that a later import inside a function
    # works after the host deleted the folder (fracimp_fmu/fmi/memory.py)
    lines = out.splitlines(keepends=True)
    body = ast.parse(out).body
    at = body[0].end_lineno if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
        else 0
    hold = (f"from {bundle_name}.fmi.memory import hold as _hold_in_memory\n\n"
            f"_hold_in_memory({bundle_name!r})\n")
    out = "".join(lines[:at]) + ("\n" if at else "") + hold + "".join(lines[at:])
    tree = ast.parse(out)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == PACKAGE:
            raise BundleError(f"entry script line {node.lineno}: could not rename the import of {node.module}")
    return out


def make_bundle(script, model, work_dir, extra_files=None, runtime=None):
    """Write the bundled package and the renamed entry script for ``model`` into ``work_dir``.

    ``extra_files`` (``{path relative to the package: bytes}``) are written into the bundle after the
    package files (they replace a file of the same name) and enter the hash; ``runtime``: the pythonfmu
    runtime files the FMU carries (they enter the hash; default :func:`pythonfmu_runtime_files`).
    """
    extra_files = dict(extra_files or {})
    script = Path(script)
    source = script.read_text()
    closure = import_closure(ast.parse(source, str(script)))
    files = sorted({*closure.files, PACKAGE_DIR / "fmi" / "memory.py"})
    data = _data_files(files)
    runtime = pythonfmu_runtime_files() if runtime is None else runtime
    h = hashlib.sha256()
    h.update(model.encode() + b"\0" + source.encode() + b"\0")
    contents = {str(f.relative_to(PACKAGE_DIR)): f.read_bytes() for f in [*files, *data]}
    contents.update(extra_files)
    for rel, blob in sorted(contents.items()):
        h.update(rel.encode() + b"\0" + blob + b"\0")
    for f in runtime:
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    digest = h.hexdigest()
    name = f"{PACKAGE}_{model}_{digest[:12]}"
    work_dir = Path(work_dir)
    pkg = work_dir / name
    if pkg.exists():
        shutil.rmtree(pkg)
    for rel, blob in contents.items():
        dest = pkg / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_bytes(blob)
    bundle = Bundle(name, f"{model}_{digest[:12]}", work_dir / f"{model}_{digest[:12]}.py", pkg,
                    tuple(sorted(contents)), digest, closure.import_time, closure.on_demand)
    (pkg / "GUID").write_text(bundle.guid + "\n")  # the loader checks fmi2Instantiate's GUID against it
    bundle.script.write_text(_rewrite_entry(source, name))
    return bundle
