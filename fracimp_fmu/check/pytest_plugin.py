"""pytest entry point of ``fracimp check``: the ``fmu_check`` fixture.

Enable it in a test suite with ``pytest_plugins = ["fracimp_fmu.check.pytest_plugin"]`` in
``conftest.py`` (or ``pytest -p fracimp_fmu.check.pytest_plugin``), then::

    def test_my_fmu_is_compliant(fmu_check):
        fmu_check("build/MyModel.fmu")                     # fails the test with the table of findings

The fixture is :func:`fracimp_fmu.check.assert_fmu_passes`; it returns the report.
"""

import pytest

from . import assert_fmu_passes


@pytest.fixture(scope="session")
def fmu_check():
    """:func:`fracimp_fmu.check.assert_fmu_passes`: check an FMU, fail with its findings."""
    return assert_fmu_passes
