"""Reading ground truth: the synthetic generator's GT.npz or the shared sample takes' <take>_gt.npz.

Required: bone_names (G,), bone_heads_world (F, G, 3) metres. Optional: theta (F, D') with
dof_names (D',) (the synthetic generator's), fps.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.documents import open_npz
from skintrack.errors import InputError, require_file


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Ground-truth joints (and pose, when known).

    Attributes:
        bone_names: (G,) names.
        bone_heads_world: (F, G, 3) float64 world frame, metres.
        theta: (F, D') float64 or None.
        dof_names: (D',) names of theta's columns (empty without theta).
        fps: frame rate, or None.
        path: the file read.
    """

    bone_names: tuple[str, ...]
    bone_heads_world: np.ndarray
    theta: np.ndarray | None
    dof_names: tuple[str, ...]
    fps: float | None
    path: Path

    @property
    def n_frames(self) -> int:
        return int(self.bone_heads_world.shape[0])


def read_ground_truth(path: str | Path) -> GroundTruth:
    """Read and validate a ground-truth .npz (InputError on missing arrays or bad shapes)."""
    path = require_file(path, "ground-truth file")
    with open_npz(path, "ground-truth file") as z:
        for key in ("bone_names", "bone_heads_world"):
            if key not in z.files:
                raise InputError(f"missing array {key!r}", path)
        names = tuple(str(n) for n in z["bone_names"])
        heads = np.asarray(z["bone_heads_world"], dtype=np.float64)
        if heads.ndim != 3 or heads.shape[1:] != (len(names), 3):
            raise InputError(f"bone_heads_world must be (F, {len(names)}, 3), got {heads.shape}", path)
        if not np.all(np.isfinite(heads)):
            raise InputError("bone_heads_world has non-finite values", path)
        theta, dof_names = None, ()
        if "theta" in z.files and "dof_names" in z.files:
            theta = np.asarray(z["theta"], dtype=np.float64)
            dof_names = tuple(str(n) for n in z["dof_names"])
            if theta.shape != (heads.shape[0], len(dof_names)):
                raise InputError(f"theta must be ({heads.shape[0]}, {len(dof_names)}), got {theta.shape}", path)
        fps = float(np.asarray(z["fps"]).reshape(-1)[0]) if "fps" in z.files else None
    return GroundTruth(names, heads, theta, dof_names, fps, path)
