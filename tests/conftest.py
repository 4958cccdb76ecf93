"""Shared test fixtures: the shared data folder (skipped cleanly when absent) and seeded generators."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

#: ../shared/data relative to the repository root (CI lays shared/ beside the clone).
SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def shared_path(*parts: str) -> Path:
    """Path under ../shared/data, or skip the test saying why when it is absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"shared data not available: {p} is missing")
    return p


def pytest_terminal_summary(terminalreporter) -> None:
    """Name the library versions the suite ran with (CI's log shows what pip resolved that day)."""
    from skintrack.versions import versions_line

    terminalreporter.write_line(f"versions: {versions_line()}")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
