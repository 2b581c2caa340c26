"""Child-process side of the FMU tests: the library's FMI host, :mod:`fracimp_fmu.check.host`.

Every test that loads one of our FMUs runs a script of this folder in a subprocess (tests/conftest.py,
``run_case``) and judges its tagged JSON result line, not its exit code (pythonfmu 0.7.0 can abort at
process exit after correct output, DESIGN.md §7). The host lives once, in the library; it is loaded here
by path, not imported as ``fracimp_fmu.check.host``, because ``case_numpy_only.py`` runs in a child that
must not import the package (the host itself needs only the standard library and fmpy).
"""

import importlib.util
from pathlib import Path

_HOST = Path(__file__).resolve().parents[2] / "fracimp_fmu" / "check" / "host.py"
_spec = importlib.util.spec_from_file_location("_fracimp_test_host", _HOST)
_host = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_host)

RESULT_TAG, STATUS = _host.RESULT_TAG, _host.STATUS
Instance, Log, args, emit, load = _host.Instance, _host.Log, _host.args, _host.emit, _host.load
