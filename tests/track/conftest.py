"""Fixtures for the tracking tests: the built-in subject standing in a small 4-camera rig."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session")
def builtin_model():
    from skintrack.model.load import load_model

    return load_model("builtin")


@pytest.fixture(scope="session")
def world_from_model():
    """Model +Y up -> world +Z up, feet near the floor, at the room centre."""
    W = np.eye(4)
    W[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    W[2, 3] = 0.9
    return W


@pytest.fixture(scope="session")
def cameras():
    from skintrack.synth.rigs import paper_rig

    return tuple(c.scaled(0.5) for c in paper_rig())


def is_rotation_dof(model) -> np.ndarray:
    return np.array([d.kind == "rot" for d in model.dofs])
