"""Helpers shared by the calibration readers: building validated cameras and rigid transforms."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from skintrack.camera.camera import Camera
from skintrack.errors import InputError

log = logging.getLogger(__name__)

#: Rotations read from files deviating from orthonormal by less than this are re-orthonormalised.
REORTHONORMALISE_ATOL = 1e-3


def rigid_from_rt(R: np.ndarray, T: np.ndarray, what: str, path: Path) -> np.ndarray:
    """(4, 4) cam_from_world from R (3, 3) and T (3,) read from `path`.

    A rotation that is orthonormal only to file precision (< REORTHONORMALISE_ATOL) is projected to
    the nearest rotation; anything else raises InputError naming `what`.
    """
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    T = np.asarray(T, dtype=np.float64).reshape(3)
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(T))):
        raise InputError(f"{what}: rotation or translation has non-finite entries", path)
    if not np.allclose(R @ R.T, np.eye(3), atol=REORTHONORMALISE_ATOL) or np.linalg.det(R) <= 0:
        raise InputError(f"{what}: rotation is not orthonormal with determinant +1", path)
    U, _, Vt = np.linalg.svd(R)
    R_clean = U @ Vt
    if np.max(np.abs(R_clean - R)) > 1e-12:
        log.debug("%s: %s rotation re-orthonormalised (max change %.2e)", path, what, np.max(np.abs(R_clean - R)))
    M = np.eye(4)
    M[:3, :3] = R_clean
    M[:3, 3] = T
    return M


def make_camera(path: Path, name: str, width, height, K, dist, cam_from_world) -> Camera:
    """A `Camera`, with any ValueError from its validation turned into an InputError naming `path`."""
    try:
        return Camera(str(name), int(width), int(height), np.asarray(K, dtype=np.float64),
                      np.asarray(dist, dtype=np.float64).reshape(-1), cam_from_world)
    except (ValueError, TypeError, OverflowError) as e:  # OverflowError: int() of an infinite size
        raise InputError(str(e), path) from None


def check_unique_names(cameras, path: Path) -> None:
    """Raise InputError if two cameras share a name."""
    names = [c.name for c in cameras]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"duplicate camera names: {', '.join(dup)}", path)
    if not names:
        raise InputError("no cameras", path)
