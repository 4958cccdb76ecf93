"""The versions of Python and of skintrack's dependencies that are installed: one line for `--version`,
bug reports and the test run's log, so that a result can be tied to the library builds that gave it."""

from __future__ import annotations

import platform
from importlib import metadata

#: Distributions named in the line, in this order: the core dependencies, then the test and optional ones.
DISTRIBUTIONS: tuple[str, ...] = (
    "numpy", "scipy", "opencv-python-headless", "numba", "llvmlite", "pygltflib", "av", "PyYAML", "tqdm",
    "tomli-w", "matplotlib", "Jinja2", "ai-edge-litert", "c3d", "dask", "distributed", "rerun-sdk", "pytest",
    "hypothesis", "bvh", "moderngl",
)


def installed_versions(names: tuple[str, ...] = DISTRIBUTIONS) -> dict[str, str]:
    """{distribution: version} of those of `names` that are installed (absent ones are left out)."""
    found = {}
    for name in names:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return found


def versions_line() -> str:
    """'Python 3.11.7; numpy 2.4.6, scipy 1.17.1, ...' for the installed distributions."""
    packages = ", ".join(f"{name} {version}" for name, version in installed_versions().items())
    return f"Python {platform.python_version()}; {packages}"
