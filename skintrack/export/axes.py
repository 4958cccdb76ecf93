"""The output frame of the exports: the take's world frame turned so that +Y is up.

Animation tools (Blender's BVH and glTF importers, MotionBuilder) and OpenSim expect +Y up. The
take's world frame (see `skintrack.conventions`) is +Z up for the sample takes and for every
calibration skintrack writes, so the exports write ``yup_from_world @ X_world``: x stays x, the
world's up axis becomes +Y. Blender, importing with its defaults (Y up), turns it back, so the
capture lands in Blender's scene exactly where it was in the studio (floor on z = 0).
"""

from __future__ import annotations

import numpy as np

from skintrack.errors import InputError

#: Rotation taking the world to the Y-up output frame, by the world's up axis.
_YUP_FROM_WORLD = {
    "z": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    "y": np.eye(3),
    "-y": np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]),
}

UP_AXES = tuple(_YUP_FROM_WORLD)


def yup_from_world(up: str = "z") -> np.ndarray:
    """(4, 4) float64 rigid transform from the world frame (whose up axis is `up`) to the output frame."""
    if up not in _YUP_FROM_WORLD:
        raise InputError(f"world up axis must be one of {', '.join(UP_AXES)}, got {up!r}")
    T = np.eye(4)
    T[:3, :3] = _YUP_FROM_WORLD[up]
    return T
