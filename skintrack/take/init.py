"""`init.json`: where the subject stands at frame 0 of a take.

    {"world_from_model": {"rotation": [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]],
                          "translation": [x, y, z]},
     "pose": "rest"}

The rotation is row-major (a list of rows), the translation in metres; together they place the model
frame (see `skintrack.conventions`) in the take's world frame, with the subject in the model's rest
pose at frame 0. Other keys (e.g. "note") are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.documents import load_json
from skintrack.errors import InputError, require_file
from skintrack.io_utils import write_json_atomic

#: Tolerance on |R R^T - I| and |det R - 1| for the rotation read from init.json.
ROTATION_TOL = 1e-6
#: Poses init.json may name.
POSES = ("rest",)


@dataclass(frozen=True, eq=False)
class Placement:
    """The subject's placement at frame 0.

    Attributes:
        world_from_model: (4, 4) float64 rigid transform, metres.
        pose: the model pose at frame 0 ("rest").
    """

    world_from_model: np.ndarray
    pose: str = "rest"


def read_init(path: str | Path) -> Placement:
    """Read and validate init.json (rotation orthonormal with det +1, finite translation)."""
    path = require_file(path, "init file")
    data = load_json(path, "init file")
    if not isinstance(data, dict) or not isinstance(data.get("world_from_model"), dict):
        raise InputError("missing 'world_from_model' object", path)
    wfm = data["world_from_model"]
    try:
        R = np.asarray(wfm.get("rotation"), dtype=np.float64)
        t = np.asarray(wfm.get("translation"), dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("world_from_model rotation/translation must be numbers", path) from None
    if R.shape != (3, 3):
        raise InputError(f"world_from_model.rotation must be 3x3 (row-major), got shape {list(R.shape)}", path)
    if t.shape != (3,):
        raise InputError(f"world_from_model.translation must have 3 numbers, got shape {list(t.shape)}", path)
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise InputError("world_from_model has non-finite entries", path)
    ortho = float(np.max(np.abs(R @ R.T - np.eye(3))))
    det = float(np.linalg.det(R))
    if ortho > ROTATION_TOL or abs(det - 1.0) > ROTATION_TOL:
        raise InputError(
            f"world_from_model.rotation is not a rotation (|R R^T - I| = {ortho:.2e}, det = {det:.6f})", path
        )
    pose = data.get("pose", "rest")
    if pose not in POSES:
        raise InputError(f"pose must be one of {', '.join(POSES)}, got {pose!r}", path)
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return Placement(M, pose)


def write_init(path: str | Path, placement: Placement | np.ndarray) -> Path:
    """Write init.json (atomically) from a Placement or a (4, 4) float64 world_from_model."""
    if not isinstance(placement, Placement):
        placement = Placement(np.asarray(placement, dtype=np.float64))
    M = np.asarray(placement.world_from_model, dtype=np.float64)
    if M.shape != (4, 4):
        raise ValueError(f"world_from_model must be (4, 4), got {M.shape}")
    write_json_atomic(
        path,
        {
            "world_from_model": {"rotation": M[:3, :3].tolist(), "translation": M[:3, 3].tolist()},
            "pose": placement.pose,
        },
    )
    return Path(path)
