"""The versions line names what is really installed."""

import platform

import numpy as np

from skintrack.versions import installed_versions, versions_line


def test_versions_line_names_the_installed_builds():
    line = versions_line()
    assert line.startswith(f"Python {platform.python_version()}; ")
    assert f"numpy {np.__version__}" in line
    assert "not-a-distribution" not in installed_versions(("numpy", "not-a-distribution"))
